"""The four line-landmark types of the paper (§3.1) and the BEV segmentation classes.

The landmark type and the mask class share ids for the three painted lines so that a mask pixel's
class id is also the landmark type of the line it belongs to. The stationary-vehicle boundary line
is virtual: it has a landmark type but no mask class (it is derived from vehicle boxes).
"""

from __future__ import annotations

from enum import IntEnum


class MaskClass(IntEnum):
    """Pixel classes of the BEV segmentation mask (paper §3.2.3: background + three painted lines)."""

    BACKGROUND = 0
    PARKING = 1
    LANE = 2
    MEDIAN = 3


class LandmarkType(IntEnum):
    """Line-landmark types (paper §3.1). Ids 1..3 equal the matching :class:`MaskClass`."""

    PARKING = 1
    LANE = 2
    MEDIAN = 3
    VEHICLE_BOUNDARY = 4

    @property
    def mask_class(self) -> MaskClass | None:
        """The segmentation class of this landmark, or ``None`` for the virtual boundary line."""
        return _MASK_CLASS_OF[self]          # (a table: the fitting asks per line and frame)

    @property
    def slug(self) -> str:
        return self.name.lower()


_MASK_CLASS_OF = {t: MaskClass(int(t)) if t != LandmarkType.VEHICLE_BOUNDARY else None for t in LandmarkType}

NUM_MASK_CLASSES = len(MaskClass)
PAINTED_TYPES = (LandmarkType.PARKING, LandmarkType.LANE, LandmarkType.MEDIAN)


# The stationary-vehicle boundary line (paper §3.2.3) as one definition shared by the ground truth
# (``linemark.data.labels.vehicle_boundary_lines``, from the true contact points) and the fitting
# (``linemark.fitting.boundary.fit_boundary``, from detected key points): per side, the parked cars whose
# key point (the middle of the footprint edge facing the ego) lies in the BEV, padded along x by
# BOUNDARY_PAD_M (half a car's nose), and within BOUNDARY_MAX_LATERAL_M (and the BEV) to the side; of those
# the closest laterally and all within BOUNDARY_ROW_TOL_M of it; the line through their mean lateral offset,
# parallel to the ego heading, from the first key point - BOUNDARY_PAD_M to the last + BOUNDARY_PAD_M.
BOUNDARY_ROW_TOL_M = 1.0
BOUNDARY_PAD_M = 0.9
BOUNDARY_MAX_LATERAL_M = 12.0
