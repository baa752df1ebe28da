"""Where LineMark finds shared real data and its cache (no absolute machine paths in the code)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The ``shared/`` folder beside the checkout (override with ``LINEMARK_SHARED``)."""
    env = os.environ.get("LINEMARK_SHARED")
    return Path(env) if env else REPO_ROOT.parent / "shared"


def realdata_dir() -> Path:
    return shared_dir() / "realdata"


def cache_dir() -> Path:
    """Cache for the demo sequence and friends (override with ``LINEMARK_CACHE``)."""
    env = os.environ.get("LINEMARK_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "linemark"
