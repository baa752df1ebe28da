"""Line fitting (paper §3.2.3): BEV masks and vehicle boxes -> straight line landmarks.

``scanline`` = Algorithm 1 exactly; ``oriented`` = the orientation-robust variant; ``parking`` =
longitudinal parking lines; ``boundary`` = stationary-vehicle boundary line; ``fit`` = one frame.
"""

from linemark.fitting.config import FittingConfig
from linemark.fitting.fit import fit_frame
from linemark.fitting.lines import FittedLine, to_detections

__all__ = ["FittingConfig", "FittedLine", "fit_frame", "to_detections"]
