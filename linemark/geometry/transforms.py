"""Rigid transforms as 4x4 homogeneous matrices, named after their frames.

``T_a_b`` maps points expressed in frame b into frame a: ``points_in_a = apply(T_a_b, points_in_b)``.
So ``T_ego_cam`` is the pose of the camera in the ego frame and ``T_cam_ego = inv(T_ego_cam)``.
"""

from __future__ import annotations

import numpy as np


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(3, 3) rotation and (3,) translation -> (4, 4) transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def apply_T(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (4, 4) ``T`` to (N, 3) points."""
    p = np.asarray(points, dtype=np.float64)
    # einsum, not matmul: (N,3)@(3,3) goes through threaded BLAS, 3-5x slower on a busy 2-core box
    return np.einsum("ij,nj->ni", T[:3, :3], p) + T[:3, 3]


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# Rotation taking OpenCV camera axes (x right, y down, z forward) to a camera looking along ego +x
# with image-right = ego -y and image-down = ego -z:  R_ego_camcv columns are cam axes in ego.
R_EGO_CAMCV_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def look_rotation(yaw_rad: float, pitch_down_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """R_ego_cam for an OpenCV camera whose optical axis has ego yaw ``yaw_rad`` (0 = forward, +pi/2 =
    left) and is tilted down by ``pitch_down_rad``; ``roll_rad`` rolls about the optical axis."""
    return rot_z(yaw_rad) @ rot_y(pitch_down_rad) @ R_EGO_CAMCV_FORWARD @ rot_z(roll_rad)


def se2_to_T(x: float, y: float, yaw: float) -> np.ndarray:
    """Planar pose (metres, radians) -> (4, 4) transform (rotation about z)."""
    return make_T(rot_z(yaw), [x, y, 0.0])


def T_to_se2(T: np.ndarray) -> tuple[float, float, float]:
    return float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0]))
