"""The browser-test helpers live in :mod:`linemark_studio.headless` (shared with the benchmark)."""
from __future__ import annotations

import os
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


def Browser():  # noqa: N802 - a factory that skips when chromium is missing (fails under CI)
    if not shutil.which("chromium"):
        msg = "Debian's chromium is not installed (apt-get install chromium)"
        if os.environ.get("LINEMARK_CI"):
            pytest.fail(f"{msg}: CI (LINEMARK_CI set) must run the browser tests, not skip them")
        pytest.skip(msg)
    return _Browser()
