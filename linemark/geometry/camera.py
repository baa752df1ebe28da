"""Camera models: 3D points in the camera frame <-> image pixels, vectorised over N points.

Camera frame convention (all models): x right, y down, z forward along the optical axis (OpenCV).
Pixels are (u, v) = (column, row) with integer values at pixel centres (OpenCV convention).

Every model has
  * ``project(points_in_cam: (N, 3)) -> pixels (N, 2)`` (NaN where the point is outside the model's
    field of view, e.g. behind a pinhole camera),
  * ``unproject(pixels: (N, 2)) -> unit rays (N, 3)`` in the camera frame (NaN outside the FOV),
  * ``to_dict()`` / :func:`camera_from_dict` for ``rig.json``.

Models:
  * :class:`FisheyeCamera` -- OpenCV fisheye (Kannala-Brandt, k1..k4); numerically identical to
    ``cv2.fisheye.projectPoints`` for z > 0 and extended to incidence angles beyond 90 deg via
    theta = atan2(r, z).
  * :class:`PinholeCamera` -- pinhole with OpenCV radial-tangential distortion (k1, k2, p1, p2, k3).
  * :class:`OcamCamera` -- Scaramuzza OCam: affine (c, d, e), distortion centre, the world2cam
    (inverse) polynomial and optionally the cam2world polynomial.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from linemark.errors import CalibrationError

_NEWTON_ITERS = 30


def _as_points(points: np.ndarray, dim: int, what: str) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{what} must have shape (N, {dim}), got {arr.shape}")
    return arr


def _check_finite(name: str, field_name: str, values: Any) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"camera '{name}': field '{field_name}' contains NaN or inf")
    return arr


@runtime_checkable
class CameraModel(Protocol):
    """What every camera model offers. ``image_size`` is (width, height) in pixels."""

    image_size: tuple[int, int]
    kind: ClassVar[str]

    def project(self, points_in_cam: np.ndarray) -> np.ndarray: ...

    def unproject(self, pixels: np.ndarray) -> np.ndarray: ...

    def to_dict(self) -> dict[str, Any]: ...

    def scaled(self, new_size: tuple[int, int]) -> CameraModel: ...


def in_image(pixels: np.ndarray, image_size: tuple[int, int], margin: float = 0.0) -> np.ndarray:
    """Boolean (N,) mask of finite pixels inside [−0.5, W−0.5) x [−0.5, H−0.5) shrunk by ``margin``."""
    w, h = image_size
    u, v = pixels[:, 0], pixels[:, 1]
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(u)
            & np.isfinite(v)
            & (u >= -0.5 + margin)
            & (u < w - 0.5 - margin)
            & (v >= -0.5 + margin)
            & (v < h - 0.5 - margin)
        )


# --------------------------------------------------------------------------------------------------
# OpenCV fisheye (Kannala-Brandt)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FisheyeCamera:
    """OpenCV fisheye model. theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8).

    ``max_theta_rad`` bounds the field of view (half-angle from the optical axis); by default it is
    the largest theta <= 110 deg for which theta_d(theta) is still increasing, so that the model is
    invertible on the whole FOV.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float]
    image_size: tuple[int, int]
    skew: float = 0.0
    name: str = "camera"
    max_theta_rad: float = field(default=float("nan"))
    kind: ClassVar[str] = "opencv_fisheye"

    def __post_init__(self) -> None:
        _check_finite(self.name, "K", [self.fx, self.fy, self.cx, self.cy, self.skew])
        k = _check_finite(self.name, "D", self.k)
        if k.shape != (4,):
            raise CalibrationError(f"camera '{self.name}': field 'D' must hold 4 values (k1..k4), got {k.size}")
        if self.fx <= 0 or self.fy <= 0:
            raise CalibrationError(f"camera '{self.name}': field 'K' must have positive focal lengths")
        object.__setattr__(self, "k", tuple(float(x) for x in k))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        if not np.isfinite(self.max_theta_rad):
            object.__setattr__(self, "max_theta_rad", self._monotonic_limit(np.deg2rad(110.0)))

    @classmethod
    def from_K_D(cls, K: Any, D: Any, image_size: tuple[int, int], name: str = "camera") -> FisheyeCamera:
        K = _check_finite(name, "K", K)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera '{name}': field 'K' must be 3x3, got shape {K.shape}")
        D = _check_finite(name, "D", D).reshape(-1)
        if D.size != 4:
            raise CalibrationError(f"camera '{name}': field 'D' must hold 4 values (k1..k4), got {D.size}")
        return cls(
            fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
            skew=float(K[0, 1] / K[0, 0]), k=tuple(D.tolist()), image_size=image_size, name=name,
        )

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, self.skew * self.fx, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        return np.array(self.k, dtype=np.float64)

    def _theta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.k
        t2 = theta * theta
        return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def _dtheta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.k
        t2 = theta * theta
        return 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))

    def _monotonic_limit(self, cap: float) -> float:
        thetas = np.linspace(0.0, cap, 2001)
        bad = np.nonzero(self._dtheta_d(thetas) <= 1e-6)[0]
        return float(thetas[bad[0] - 1]) if bad.size else float(cap)

    def project(self, points_in_cam: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points -> (N, 2) pixels; NaN beyond ``max_theta_rad``."""
        p = _as_points(points_in_cam, 3, "points_in_cam")
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        r = np.hypot(x, y)
        theta = np.arctan2(r, z)
        theta_d = self._theta_d(theta)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0 / np.where(z > 0, z, 1.0))
        xd, yd = x * scale, y * scale
        u = self.fx * (xd + self.skew * yd) + self.cx
        v = self.fy * yd + self.cy
        out = np.stack([u, v], axis=1)
        out[(theta > self.max_theta_rad) | ~np.isfinite(theta)] = np.nan
        return out

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit rays; NaN where theta_d exceeds the model's FOV."""
        px = _as_points(pixels, 2, "pixels")
        yd = (px[:, 1] - self.cy) / self.fy
        xd = (px[:, 0] - self.cx) / self.fx - self.skew * yd
        theta_d = np.hypot(xd, yd)
        theta = np.clip(theta_d, 0.0, self.max_theta_rad)
        for _ in range(_NEWTON_ITERS):
            f = self._theta_d(theta) - theta_d
            theta = theta - f / self._dtheta_d(theta)
            theta = np.clip(theta, 0.0, self.max_theta_rad)
        valid = theta_d <= self._theta_d(np.array(self.max_theta_rad)) + 1e-12
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(theta_d > 1e-15, np.sin(theta) / np.where(theta_d > 1e-15, theta_d, 1.0), 1.0)
        rays = np.stack([xd * s, yd * s, np.cos(theta)], axis=1)
        rays[~valid] = np.nan
        return rays

    def to_dict(self) -> dict[str, Any]:
        return {
            "type": self.kind, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "skew": self.skew, "k": list(self.k), "image_size": list(self.image_size),
            "max_theta_rad": self.max_theta_rad,
        }

    def scaled(self, new_size: tuple[int, int]) -> FisheyeCamera:
        """The same lens for an image resized to ``new_size`` (width, height)."""
        sx, sy = new_size[0] / self.image_size[0], new_size[1] / self.image_size[1]
        return FisheyeCamera(
            fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
            k=self.k, image_size=new_size, skew=self.skew,
            name=self.name, max_theta_rad=self.max_theta_rad,
        )


# --------------------------------------------------------------------------------------------------
# Pinhole with radial-tangential distortion
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole camera with OpenCV distortion (k1, k2, p1, p2, k3), as in ``cv2.projectPoints``.

    Points with z <= ``min_z`` (behind the camera) project to NaN. ``max_radius`` bounds the
    normalised undistorted radius (default: where the radial polynomial stops being monotonic, capped
    at the image corners), so that undistortion is well defined on the whole FOV.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]
    image_size: tuple[int, int]
    name: str = "camera"
    min_z: float = 1e-6
    kind: ClassVar[str] = "pinhole_radtan"

    def __post_init__(self) -> None:
        _check_finite(self.name, "K", [self.fx, self.fy, self.cx, self.cy])
        d = _check_finite(self.name, "dist_coeffs", self.dist).reshape(-1)
        if d.size not in (4, 5):
            raise CalibrationError(f"camera '{self.name}': field 'dist_coeffs' must hold 4 or 5 values, got {d.size}")
        if d.size == 4:
            d = np.append(d, 0.0)
        object.__setattr__(self, "dist", tuple(float(x) for x in d))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @classmethod
    def from_K_dist(cls, K: Any, dist: Any, image_size: tuple[int, int], name: str = "camera") -> PinholeCamera:
        K = _check_finite(name, "K", K)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera '{name}': field 'K' must be 3x3, got shape {K.shape}")
        return cls(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
                   dist=tuple(np.asarray(dist, dtype=float).reshape(-1).tolist()), image_size=image_size, name=name)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def _distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return xd, yd

    def project(self, points_in_cam: np.ndarray) -> np.ndarray:
        p = _as_points(points_in_cam, 3, "points_in_cam")
        z = p[:, 2]
        front = z > self.min_z
        zs = np.where(front, z, 1.0)
        xd, yd = self._distort(p[:, 0] / zs, p[:, 1] / zs)
        out = np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1)
        out[~front] = np.nan
        return out

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """Undistort by Newton's method on the 2x2 Jacobian (converges to ~1e-14 on the FOV)."""
        px = _as_points(pixels, 2, "pixels")
        xd = (px[:, 0] - self.cx) / self.fx
        yd = (px[:, 1] - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        k1, k2, p1, p2, k3 = self.dist
        for _ in range(_NEWTON_ITERS):
            fx_, fy_ = self._distort(x, y)
            ex, ey = fx_ - xd, fy_ - yd
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drad = 2 * (k1 + r2 * (2 * k2 + r2 * 3 * k3))  # d(radial)/d(r2) * 2
            j11 = radial + x * x * drad + 2 * p1 * y + 6 * p2 * x
            j12 = x * y * drad + 2 * p1 * x + 2 * p2 * y
            j21 = x * y * drad + 2 * p1 * x + 2 * p2 * y
            j22 = radial + y * y * drad + 6 * p1 * y + 2 * p2 * x
            det = j11 * j22 - j12 * j21
            with np.errstate(invalid="ignore", divide="ignore"):
                x = x - (j22 * ex - j12 * ey) / det
                y = y - (-j21 * ex + j11 * ey) / det
        fx_, fy_ = self._distort(x, y)
        ok = np.hypot(fx_ - xd, fy_ - yd) < 1e-9
        rays = np.stack([x, y, np.ones_like(x)], axis=1)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        rays[~ok] = np.nan
        return rays

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.kind, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "dist": list(self.dist), "image_size": list(self.image_size)}

    def scaled(self, new_size: tuple[int, int]) -> PinholeCamera:
        sx, sy = new_size[0] / self.image_size[0], new_size[1] / self.image_size[1]
        return PinholeCamera(fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                             cy=(self.cy + 0.5) * sy - 0.5, dist=self.dist, image_size=new_size, name=self.name)


# --------------------------------------------------------------------------------------------------
# Scaramuzza OCam
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OcamCamera:
    """Scaramuzza OCam omnidirectional model (as in OCamCalib ``world2cam`` / ``cam2world``).

    With the OpenCV camera frame (z forward), the OCam frame has z_ocam = -z. For a point, the angle
    of elevation is ``theta = atan2(-z, r)`` with r = hypot(x, y), i.e. theta = alpha - pi/2 where
    alpha is the incidence angle from the optical axis; ``rho = sum_i invpol[i] * theta**i`` and
    (x', y') = rho * (x, y) / r; finally u = c x' + d y' + cx, v = e x' + y' + cy.

    ``pol`` (cam2world, z_ocam = sum_i pol[i] rho**i) is optional; when absent, unprojection inverts
    ``invpol`` numerically (Newton), which is exact to ~1e-12 px on the FOV.
    """

    c: float
    d: float
    e: float
    cx: float
    cy: float
    invpol: tuple[float, ...]
    image_size: tuple[int, int]
    pol: tuple[float, ...] = ()
    name: str = "camera"
    max_alpha_rad: float = float("nan")
    kind: ClassVar[str] = "ocam"

    def __post_init__(self) -> None:
        _check_finite(self.name, "cam_K", [self.c, self.d, self.e, self.cx, self.cy])
        inv = _check_finite(self.name, "invpol", self.invpol).reshape(-1)
        if inv.size < 2:
            raise CalibrationError(f"camera '{self.name}': field 'invpol' needs at least 2 coefficients")
        object.__setattr__(self, "invpol", tuple(float(x) for x in inv))
        object.__setattr__(self, "pol", tuple(float(x) for x in _check_finite(self.name, "pol", self.pol).reshape(-1)))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        if abs(self.c - self.d * self.e) < 1e-12:
            raise CalibrationError(f"camera '{self.name}': field 'cam_K' has a singular affine part")
        if not np.isfinite(self.max_alpha_rad):
            object.__setattr__(self, "max_alpha_rad", self._monotonic_limit())

    def _rho(self, theta: np.ndarray) -> np.ndarray:
        return np.polynomial.polynomial.polyval(theta, self.invpol)

    def _drho(self, theta: np.ndarray) -> np.ndarray:
        return np.polynomial.polynomial.polyval(theta, np.polynomial.polynomial.polyder(self.invpol))

    def _monotonic_limit(self) -> float:
        # rho must decrease as theta increases from -pi/2 (optical axis) towards 0 and beyond.
        alphas = np.linspace(0.0, np.deg2rad(120.0), 2401)
        thetas = alphas - np.pi / 2
        rho = self._rho(thetas)
        step = np.diff(rho)
        bad = np.nonzero((step <= 0) | (rho[1:] <= 0))[0]
        # rho should grow with alpha (pixels move outwards); stop where it no longer does
        return float(alphas[bad[0]]) if bad.size else float(alphas[-1])

    def project(self, points_in_cam: np.ndarray) -> np.ndarray:
        p = _as_points(points_in_cam, 3, "points_in_cam")
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        r = np.hypot(x, y)
        theta = np.arctan2(-z, r)
        rho = self._rho(theta)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(r > 1e-12, rho / np.where(r > 1e-12, r, 1.0), 0.0)
        xp, yp = x * s, y * s
        out = np.stack([self.c * xp + self.d * yp + self.cx, self.e * xp + yp + self.cy], axis=1)
        alpha = theta + np.pi / 2
        out[(alpha > self.max_alpha_rad) | ~np.isfinite(alpha)] = np.nan
        return out

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        px = _as_points(pixels, 2, "pixels")
        du, dv = px[:, 0] - self.cx, px[:, 1] - self.cy
        det = self.c - self.d * self.e
        xp = (du - self.d * dv) / det
        yp = (-self.e * du + self.c * dv) / det
        rho = np.hypot(xp, yp)
        if self.pol:
            zo = np.polynomial.polynomial.polyval(rho, self.pol)
            rays = np.stack([xp, yp, -zo], axis=1)
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            alpha = np.arccos(np.clip(rays[:, 2], -1, 1))
            rays[alpha > self.max_alpha_rad] = np.nan
            return rays
        # Newton on rho(theta) = rho, starting from a linear guess between the axis and the FOV edge
        t_lo, t_hi = -np.pi / 2, self.max_alpha_rad - np.pi / 2
        rho_hi = float(self._rho(np.array(t_hi)))
        rho0 = float(self._rho(np.array(t_lo)))
        theta = t_lo + (t_hi - t_lo) * np.clip((rho - rho0) / max(rho_hi - rho0, 1e-9), 0, 1)
        for _ in range(_NEWTON_ITERS):
            f = self._rho(theta) - rho
            with np.errstate(invalid="ignore", divide="ignore"):
                theta = np.clip(theta - f / self._drho(theta), t_lo, t_hi)
        valid = rho <= rho_hi + 1e-9
        alpha = theta + np.pi / 2
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(rho > 1e-12, np.sin(alpha) / np.where(rho > 1e-12, rho, 1.0), 0.0)
        rays = np.stack([xp * s, yp * s, np.cos(alpha)], axis=1)
        rays[~valid] = np.nan
        return rays

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.kind, "c": self.c, "d": self.d, "e": self.e, "cx": self.cx, "cy": self.cy,
                "invpol": list(self.invpol), "pol": list(self.pol), "image_size": list(self.image_size),
                "max_alpha_rad": self.max_alpha_rad}

    def scaled(self, new_size: tuple[int, int]) -> OcamCamera:
        s = new_size[0] / self.image_size[0]
        if abs(new_size[1] / self.image_size[1] - s) > 1e-6:
            raise CalibrationError(f"camera '{self.name}': OCam can only be scaled isotropically")
        return OcamCamera(c=self.c, d=self.d, e=self.e, cx=(self.cx + 0.5) * s - 0.5, cy=(self.cy + 0.5) * s - 0.5,
                          invpol=tuple(a * s for a in self.invpol), image_size=new_size,
                          pol=tuple(a * s ** (1 - i) for i, a in enumerate(self.pol)) if self.pol else (),
                          name=self.name, max_alpha_rad=self.max_alpha_rad)


_MODELS: dict[str, type] = {m.kind: m for m in (FisheyeCamera, PinholeCamera, OcamCamera)}


def camera_from_dict(d: dict[str, Any], name: str = "camera", source: str = "rig.json") -> CameraModel:
    """Inverse of ``to_dict``. Raises :class:`CalibrationError` naming ``source`` and the field."""
    kind = d.get("type")
    if kind not in _MODELS:
        raise CalibrationError(f"{source}: camera '{name}': field 'model.type' is {kind!r}, expected one of {sorted(_MODELS)}")
    try:
        size = d["image_size"]
        if len(size) != 2 or int(size[0]) <= 0 or int(size[1]) <= 0:
            raise CalibrationError(f"{source}: camera '{name}': field 'image_size' must be [width, height] > 0")
        size = (int(size[0]), int(size[1]))
        if kind == "opencv_fisheye":
            return FisheyeCamera(fx=d["fx"], fy=d["fy"], cx=d["cx"], cy=d["cy"], k=tuple(d["k"]), image_size=size,
                                 skew=d.get("skew", 0.0), name=name, max_theta_rad=d.get("max_theta_rad", float("nan")))
        if kind == "pinhole_radtan":
            return PinholeCamera(fx=d["fx"], fy=d["fy"], cx=d["cx"], cy=d["cy"], dist=tuple(d["dist"]),
                                 image_size=size, name=name)
        return OcamCamera(c=d["c"], d=d["d"], e=d["e"], cx=d["cx"], cy=d["cy"], invpol=tuple(d["invpol"]),
                          pol=tuple(d.get("pol", ())), image_size=size, name=name,
                          max_alpha_rad=d.get("max_alpha_rad", float("nan")))
    except KeyError as exc:
        raise CalibrationError(f"{source}: camera '{name}': missing field 'model.{exc.args[0]}'") from None
    except CalibrationError as exc:
        msg = str(exc)
        raise CalibrationError(msg if msg.startswith(source) else f"{source}: {msg}") from None
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{source}: camera '{name}': bad model field ({exc})") from None
