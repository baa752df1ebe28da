"""Ground-plane homography as the paper states it (LineMarkNet §3.2.1, eq. 1-2).

The paper maps a world point (X, Y, Z) to an image point (x, y) with

    x = (G1 X + G2 Y + G3 Z + G4) / (G9 X + G10 Y + G11 Z + 1)
    y = (G5 X + G6 Y + G7 Z + G8) / (G9 X + G10 Y + G11 Z + 1)

and on the ground (Z = 0) this is a plane homography with 8 unknowns. In the usual 3x3 numbering
``H = [[h1, h2, h3], [h4, h5, h6], [h7, h8, 1]]`` (the paper's G1, G2, G4, G5, G6, G8, G9, G10, with
the last entry fixed to 1) each ground<->image pair gives two linear equations

    h1 X + h2 Y + h3 - x h7 X - x h8 Y = x
    h4 X + h5 Y + h6 - y h7 X - y h8 Y = y

Four pairs (no three collinear) determine h1..h8 exactly; for N > 4 pairs we take the linear
least-squares solution of the stacked 2N x 8 system, computed on Hartley-normalised coordinates for
conditioning, and (``refine=True``, the default) polish it by Gauss-Newton on the image-space
reprojection error, which is what ``cv2.findHomography(..., method=0)`` minimises too.
"""

from __future__ import annotations

import numpy as np

from linemark.errors import CalibrationError
from linemark.geometry.camera import FisheyeCamera

_REFINE_ITERS = 10


def _as_pairs(ground_xy: np.ndarray, image_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = np.asarray(ground_xy, dtype=np.float64)
    p = np.asarray(image_xy, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 2 or p.shape != g.shape:
        raise CalibrationError(
            f"homography: point arrays must both have shape (N, 2), got {g.shape} and {p.shape}")
    if g.shape[0] < 4:
        raise CalibrationError(f"homography: needs at least 4 point pairs, got {g.shape[0]}")
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(p))):
        raise CalibrationError("homography: point pairs contain NaN or inf")
    return g, p


def _normaliser(pts: np.ndarray) -> np.ndarray:
    """(3, 3) similarity moving the centroid to 0 and the mean distance to sqrt(2) (Hartley)."""
    c = pts.mean(axis=0)
    d = np.linalg.norm(pts - c, axis=1).mean()
    s = np.sqrt(2.0) / d if d > 0 else 1.0
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def apply_homography(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (N, 2) points through (3, 3) ``H``: returns (N, 2); NaN where the point maps to infinity."""
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3):
        raise CalibrationError(f"homography: H must be 3x3, got shape {H.shape}")
    q = np.asarray(pts, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"pts must have shape (N, 2), got {q.shape}")
    w = q[:, 0] * H[2, 0] + q[:, 1] * H[2, 1] + H[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (q[:, 0] * H[0, 0] + q[:, 1] * H[0, 1] + H[0, 2]) / w
        y = (q[:, 0] * H[1, 0] + q[:, 1] * H[1, 1] + H[1, 2]) / w
    out = np.stack([x, y], axis=1)
    out[np.abs(w) < 1e-300] = np.nan
    return out


def _linear_system(g: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's 2N x 8 system A h = b for h = (h1..h8), h9 = 1."""
    X, Y = g[:, 0], g[:, 1]
    x, y = p[:, 0], p[:, 1]
    n = g.shape[0]
    A = np.zeros((2 * n, 8))
    A[0::2, 0], A[0::2, 1], A[0::2, 2] = X, Y, 1.0
    A[0::2, 6], A[0::2, 7] = -x * X, -x * Y
    A[1::2, 3], A[1::2, 4], A[1::2, 5] = X, Y, 1.0
    A[1::2, 6], A[1::2, 7] = -y * X, -y * Y
    b = np.empty(2 * n)
    b[0::2], b[1::2] = x, y
    return A, b


def _refine(H: np.ndarray, g: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Gauss-Newton on sum ||apply(H, g) - p||^2 over h1..h8 (h9 = 1)."""
    h = (H / H[2, 2]).reshape(-1)[:8].copy()
    X, Y = g[:, 0], g[:, 1]
    for _ in range(_REFINE_ITERS):
        w = h[6] * X + h[7] * Y + 1.0
        xu = h[0] * X + h[1] * Y + h[2]
        yu = h[3] * X + h[4] * Y + h[5]
        rx, ry = xu / w - p[:, 0], yu / w - p[:, 1]
        J = np.zeros((2 * len(X), 8))
        J[0::2, 0], J[0::2, 1], J[0::2, 2] = X / w, Y / w, 1.0 / w
        J[0::2, 6], J[0::2, 7] = -xu * X / w**2, -xu * Y / w**2
        J[1::2, 3], J[1::2, 4], J[1::2, 5] = X / w, Y / w, 1.0 / w
        J[1::2, 6], J[1::2, 7] = -yu * X / w**2, -yu * Y / w**2
        r = np.empty(2 * len(X))
        r[0::2], r[1::2] = rx, ry
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        h += step
        if np.abs(step).max() < 1e-15 * (1 + np.abs(h).max()):
            break
    return np.append(h, 1.0).reshape(3, 3)


def solve_homography(ground_xy: np.ndarray, image_xy: np.ndarray, refine: bool = True) -> np.ndarray:
    """Solve the ground->image homography of paper eq. 1-2 (Z = 0) from N >= 4 point pairs.

    Args:
        ground_xy: (N, 2) ground-plane coordinates (X, Y) (any planar unit: metres, BEV pixels).
        image_xy: (N, 2) matching image pixels (x, y) = (u, v).
        refine: for N > 4, polish the linear least-squares solution by minimising the image-space
            reprojection error (as ``cv2.findHomography(method=0)``). Ignored for N = 4 (exact).

    Returns:
        (3, 3) H with H[2, 2] = 1 such that ``apply_homography(H, ground_xy) ~= image_xy``.

    Raises:
        CalibrationError: wrong shapes, fewer than 4 pairs, NaN/inf, or a degenerate configuration
            (e.g. three of four points collinear).

    >>> g = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    >>> np.allclose(apply_homography(solve_homography(g, 2 * g + 3), g), 2 * g + 3)
    True
    """
    g, p = _as_pairs(ground_xy, image_xy)
    Tg, Tp = _normaliser(g), _normaliser(p)
    gn = apply_homography(Tg, g)
    pn = apply_homography(Tp, p)
    A, b = _linear_system(gn, pn)
    if np.linalg.matrix_rank(A, tol=1e-10 * max(1.0, np.abs(A).max())) < 8:
        raise CalibrationError("homography: point configuration is degenerate (collinear points?)")
    if g.shape[0] == 4:
        h = np.linalg.solve(A, b)
    else:
        h = np.linalg.lstsq(A, b, rcond=None)[0]
    Hn = np.append(h, 1.0).reshape(3, 3)
    H = np.linalg.inv(Tp) @ Hn @ Tg
    if abs(H[2, 2]) < 1e-12 * np.abs(H).max():
        raise CalibrationError("homography: solution has H[2,2] = 0 (ground origin maps to infinity)")
    H = H / H[2, 2]
    if refine and g.shape[0] > 4:
        H = _refine(H, g, p)
    return H


def reprojection_rms(H: np.ndarray, ground_xy: np.ndarray, image_xy: np.ndarray) -> float:
    """RMS image-space distance (px) between ``apply_homography(H, ground_xy)`` and ``image_xy``."""
    g, p = _as_pairs(ground_xy, image_xy)
    d = apply_homography(H, g) - p
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


# --------------------------------------------------------------------------------------------------
# Pose from a ground homography (Zhang 2000): H ~ K [r1 r2 t]
# --------------------------------------------------------------------------------------------------


def pose_from_ground_homography(M: np.ndarray, ground_xy: np.ndarray) -> np.ndarray:
    """Decompose M ~ [r1 r2 t] into the (4, 4) transform T_cam_ground.

    Args:
        M: (3, 3) homography from ground points (X, Y, 1) (metres, Z = 0) to *normalised* camera
            coordinates (x/z, y/z, 1), i.e. ``inv(K) @ H_ground_to_pixels``.
        ground_xy: (N, 2) ground points the camera sees; fixes the sign (they must be in front).

    The scale is the mean of 1/||m1|| and 1/||m2||; the rotation [r1 r2 r1 x r2] is projected onto
    SO(3) by SVD (closest rotation), so a noisy M still gives a rigid pose. Refine it with
    :func:`refine_pose_to_homography`.
    """
    M = np.asarray(M, dtype=np.float64)
    lam = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    A = lam * M
    g = np.asarray(ground_xy, dtype=np.float64)
    depth = (A @ np.c_[g, np.ones(len(g))].T)[2]
    if np.median(depth) < 0:
        A = -A
    r1, r2, t = A[:, 0], A[:, 1], A[:, 2]
    U, _, Vt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], axis=1))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1, 1, -1]) @ Vt
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(rvec)
    if th < 1e-15:
        return np.eye(3)
    k = rvec / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def _ground_residual(T: np.ndarray, M_inv: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Ground-plane distance (ground units) between g and the ground point M^-1 maps the pose's
    projection of g to: (2N,)."""
    pc = g @ T[:3, :2].T + T[:3, 3]
    n = pc / pc[:, 2:3]
    back = n @ M_inv.T
    back = back[:, :2] / back[:, 2:3]
    return (back - g).reshape(-1)



def _levenberg_marquardt(resid, n_params: int, iters: int, step_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimise ``|resid(p)|^2`` from p = 0 with a forward-difference Jacobian (step 1e-7) and
    Marquardt damping. Returns (p (n_params,), residual at p). Used by the small pose/intrinsics fits."""
    p = np.zeros(n_params)
    r = resid(p)
    mu = 1e-3
    for _ in range(iters):
        J = np.empty((r.size, n_params))
        for k in range(n_params):
            dp = np.zeros(n_params)
            dp[k] = 1e-7
            J[:, k] = (resid(p + dp) - r) / 1e-7
        JtJ = J.T @ J
        step = np.linalg.solve(JtJ + mu * np.diag(np.diag(JtJ) + 1e-12), -J.T @ r)
        r_new = resid(p + step)
        if np.all(np.isfinite(r_new)) and r_new @ r_new < r @ r:
            p, r, mu = p + step, r_new, mu * 0.3
            if np.abs(step).max() < step_tol:
                break
        else:
            mu *= 10
            if mu > 1e8:
                break
    return p, r


def refine_pose_to_homography(T_cam_ground: np.ndarray, M: np.ndarray, ground_xy: np.ndarray,
                              iters: int = 50) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt on the 6-DoF pose so that it reproduces the homography ``M`` (ground ->
    normalised camera coordinates) on ``ground_xy`` (N, 2), measured as ground-plane error.

    Returns (refined (4, 4) T_cam_ground, RMS residual in ground units). A homography fitted from a
    few clicked points has 8 DoF, a pose 6: the RMS is what the rigid camera cannot explain.
    """
    g = np.asarray(ground_xy, dtype=np.float64)
    M_inv = np.linalg.inv(np.asarray(M, dtype=np.float64))
    T0 = np.asarray(T_cam_ground, dtype=np.float64)

    def make(p: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = _rodrigues(p[:3]) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + p[3:]
        return T

    p, r = _levenberg_marquardt(lambda q: _ground_residual(make(q), M_inv, g), 6, iters, step_tol=1e-12)
    return make(p), float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2 @ np.ones(2))))


def refine_fisheye_to_pixels(model: FisheyeCamera, T_cam_ego: np.ndarray, ground: np.ndarray, target_px: np.ndarray,
                    iters: int = 30) -> tuple[FisheyeCamera, np.ndarray, float]:
    """Levenberg-Marquardt on (pose, fx, fy, cx, cy) so that ``model`` at ``T_cam_ego`` projects the
    (N, 2) ego ground points onto ``target_px`` (N, 2) raw fisheye pixels. Distortion k1..k4 stays.

    A homography fitted to clicked points carries 8 DoF; a rigid pose with fixed intrinsics only 6,
    and the rest (small focal/aspect errors of the intrinsic calibration) shows up as metres of
    error near the car. Letting the four pinhole intrinsics move absorbs it. Returns (model,
    T_cam_ego, RMS residual in raw pixels)."""
    g3 = np.c_[ground, np.zeros(len(ground))]
    base = np.array([model.fx, model.fy, model.cx, model.cy])
    R0, t0 = T_cam_ego[:3, :3], T_cam_ego[:3, 3]

    def build(p: np.ndarray) -> tuple[FisheyeCamera, np.ndarray]:
        m = FisheyeCamera(fx=base[0] * (1 + p[6]), fy=base[1] * (1 + p[7]), cx=base[2] + p[8], cy=base[3] + p[9],
                          k=model.k, image_size=model.image_size, skew=model.skew, name=model.name,
                          max_theta_rad=model.max_theta_rad)
        return m, _make_T(_rodrigues(p[:3]) @ R0, t0 + p[3:6])

    def resid(p: np.ndarray) -> np.ndarray:
        m, T = build(p)
        return (m.project(g3 @ T[:3, :3].T + T[:3, 3]) - target_px).reshape(-1)

    if not np.all(np.isfinite(resid(np.zeros(10)))):
        return model, T_cam_ego, float("nan")
    p, r = _levenberg_marquardt(resid, 10, iters, step_tol=1e-10)
    m, T = build(p)
    return m, T, float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1))))


def _make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T
