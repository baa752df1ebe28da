"""LineMark: line-landmark detection for valet parking from a surround-view rig of four fisheye cameras.

Implements LineMarkNet (multi-task network on fisheye + BEV inputs), scan-line line fitting, and a
Kalman filtering backend. The library never imports a UI; visualisation lives in sinks.
"""

from linemark.geometry.bev import BevSpec
from linemark.geometry.camera import CameraModel, FisheyeCamera, OcamCamera, PinholeCamera
from linemark.geometry.rig import CAMERA_ORDER, CameraName, Rig, RigCamera
from linemark.landmarks import LandmarkType, MaskClass
from linemark.structures import BevMasks, LineDetections, VehicleBoxes

__version__ = "0.1.0"

__all__ = [
    "BevMasks", "BevSpec", "CAMERA_ORDER", "CameraModel", "CameraName", "FisheyeCamera", "LandmarkType",
    "LineDetections", "MaskClass", "OcamCamera", "PinholeCamera", "Rig", "RigCamera", "VehicleBoxes",
]
