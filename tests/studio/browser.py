"""The browser-test helpers live in :mod:`linemark_studio.headless` (shared with the benchmark)."""
from __future__ import annotations

import shutil

import pytest

from linemark_studio.headless import Browser as _Browser
from linemark_studio.headless import (
    artifacts_dir,
    bev_screen,
    drag,
    fisheye_screen,
    screen_xy,
    shot,
    wait_camera,
    wait_until,
)

__all__ = ["Browser", "artifacts_dir", "bev_screen", "drag", "fisheye_screen", "screen_xy", "shot", "wait_camera",
           "wait_until"]


def Browser():  # noqa: N802 - a factory that skips when chromium is missing
    if not shutil.which("chromium"):
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    return _Browser()
