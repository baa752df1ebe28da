"""The built-in synthetic rig: four 190-degree fisheye cameras on a 4.7 m x 1.9 m car.

Mounting follows common production surround-view rigs: front camera in the grille, rear camera
above the number plate, side cameras under the wing mirrors looking steeply down.
"""

from __future__ import annotations

import numpy as np

from linemark.geometry.camera import FisheyeCamera
from linemark.geometry.rig import CameraName, EgoFootprint, Rig, RigCamera
from linemark.geometry.transforms import look_rotation, make_T

# name: (x, y, z in ego metres, yaw, pitch-down), radians
_MOUNTS: dict[CameraName, tuple[float, float, float, float, float]] = {
    CameraName.FRONT: (2.30, 0.0, 0.65, 0.0, np.deg2rad(28.0)),
    CameraName.REAR: (-2.30, 0.0, 0.90, np.pi, np.deg2rad(32.0)),
    CameraName.LEFT: (0.95, 0.98, 1.00, np.pi / 2, np.deg2rad(62.0)),
    CameraName.RIGHT: (0.95, -0.98, 1.00, -np.pi / 2, np.deg2rad(62.0)),
}

# Kannala-Brandt coefficients of a typical 190-degree automotive fisheye lens at 1280x960.
_FX = 338.0
_K = (0.028, -0.0062, 0.0011, -0.00012)


def synthetic_rig(image_size: tuple[int, int] = (1280, 960)) -> Rig:
    """The synthetic rig at ``image_size`` (width, height); lens scaled with the image width."""
    w, h = image_size
    s = w / 1280.0
    cams = {}
    for name, (x, y, z, yaw, pitch) in _MOUNTS.items():
        model = FisheyeCamera(
            fx=_FX * s, fy=_FX * s, cx=(w - 1) / 2.0 + 3.1 * s, cy=(h - 1) / 2.0 - 2.4 * s,
            k=_K, image_size=(w, h), name=name.value, max_theta_rad=float(np.deg2rad(98.0)),
        )
        cams[name] = RigCamera(name, model, make_T(look_rotation(yaw, pitch), [x, y, z]))
    return Rig(cams, name="linemark-synthetic", footprint=EgoFootprint(4.7, 1.9),
               source={"kind": "synthetic", "note": "built-in synthetic rig"})
