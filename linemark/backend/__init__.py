"""The filtering backend (paper §3.3): association + one Kalman filter per line landmark."""

from linemark.backend.config import BackendConfig
from linemark.backend.tracker import BackendOutput, LineTracker, Track

__all__ = ["BackendConfig", "BackendOutput", "LineTracker", "Track"]
