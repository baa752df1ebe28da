"""Exceptions with one-line messages meant for users: each names the file and the field at fault.

The CLI turns any :class:`LineMarkError` into ``error: <message>`` on stderr and exit code 2.
"""

from __future__ import annotations


class LineMarkError(Exception):
    """Base class of all user-facing errors (bad input, not bugs)."""


class CalibrationError(LineMarkError):
    """A camera or rig calibration is malformed (wrong shape, NaN/inf, missing camera)."""


class ImageError(LineMarkError):
    """An image file is unreadable or has the wrong size for its camera."""


class SequenceError(LineMarkError):
    """A sequence folder is malformed, truncated or holds a different sequence."""


class ModelError(LineMarkError):
    """A model file is missing, corrupt or does not match the rig/BEV."""


class ConfigError(LineMarkError):
    """A configuration value (preset, size, parameter) is invalid."""


class ExecutorError(LineMarkError):
    """A batch executor cannot start or reach its cluster (e.g. an unreachable ``--ray-address``)."""
