"""A headless browser client of the studio, for the browser tests and the benchmark.

Debian's chromium driven by Playwright with ``executable_path`` (never ``playwright install``), a fresh
profile, every request not to 127.0.0.1 aborted; helpers that turn board pixels into page pixels
through the camera the client reports back, and screenshots into an artefacts folder.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from linemark_studio.layout import project_to_screen

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1000, "height": 700}


def artifacts_dir() -> Path:
    """``$LINEMARK_TEST_ARTIFACTS`` or ``tests/studio/artifacts`` of the checkout (gitignored)."""
    from linemark.paths import REPO_ROOT

    d = Path(os.environ.get("LINEMARK_TEST_ARTIFACTS", REPO_ROOT / "tests" / "studio" / "artifacts"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def chromium_path() -> str:
    exe = shutil.which("chromium")
    if not exe:
        raise RuntimeError("Debian's chromium is not installed (apt-get install chromium)")
    return exe


def wait_until(cond, timeout: float = 30.0, what: str = "condition", interval: float = 0.05):
    """Poll ``cond`` until truthy (returned). ``timeout`` is scaled by ``$LINEMARK_TEST_TIMEOUT_SCALE``
    (default 2): the waits return as soon as the condition holds, a loaded CI machine just needs longer."""
    timeout *= float(os.environ.get("LINEMARK_TEST_TIMEOUT_SCALE", "2"))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


class Browser:
    """One headless chromium with a fresh profile; ``page()`` opens a tab on the app."""

    def __init__(self):
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self._profile = tempfile.mkdtemp(prefix="linemark-chromium-")
        self._ctx = self._pw.chromium.launch_persistent_context(
            self._profile, executable_path=chromium_path(), headless=True, args=CHROMIUM_ARGS, viewport=VIEWPORT)
        self._ctx.route("**/*", lambda route: route.continue_() if route.request.url.startswith(
            ("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:")) else route.abort())
        self.console: list[str] = []

    def page(self, app, timeout: float = 180.0):
        """A new tab on ``app``; returns (page, session) once the session drew its first frame."""
        before = set(app.sessions)
        pg = self._ctx.new_page()
        pg.on("console", lambda m: self.console.append(m.text))
        pg.goto(app.url)
        s = wait_until(lambda: next((app.sessions[k] for k in app.sessions if k not in before), None), timeout,
                       "the client session")
        wait_until(lambda: s.drawer.last_bev is not None and s.client.camera.fov, timeout, "the first frame")
        pg.wait_for_selector("canvas", timeout=timeout * 1000)
        dismiss_notifications(pg)
        return pg, s

    def open_url(self, url: str, timeout: float = 180.0):
        """A new tab on a studio served elsewhere (e.g. the ``linemark-studio`` command), once its canvas is up."""
        pg = self._ctx.new_page()
        pg.on("console", lambda m: self.console.append(m.text))
        pg.goto(url)
        pg.wait_for_selector("canvas", timeout=timeout * 1000)
        dismiss_notifications(pg)
        return pg

    def close(self):
        try:
            self._ctx.close()
        finally:
            self._pw.stop()
            shutil.rmtree(self._profile, ignore_errors=True)


def dismiss_notifications(page, wait_s: float = 10.0) -> None:
    """Close viser's 'software WebGL' toast: it covers the top-left of the canvas and swallows pointer events."""
    txt = page.get_by_text("Software WebGL rendering detected").first
    try:
        txt.wait_for(timeout=wait_s * 1000)
        txt.locator("xpath=ancestor::*[.//button][1]").locator("button").first.click(timeout=3000)
        txt.wait_for(state="hidden", timeout=5000)
    except Exception:
        pass


def canvas_box(page) -> dict:
    return page.locator("canvas").first.bounding_box()


def screen_xy(page, session, world_point) -> tuple[float, float]:
    """Page pixel of a scene point, from the camera the client reports back."""
    cam = session.client.camera
    x01, y01 = project_to_screen(world_point, cam.position, cam.look_at, cam.up_direction, float(cam.fov),
                                 float(cam.aspect))
    box = canvas_box(page)
    return box["x"] + x01 * box["width"], box["y"] + y01 * box["height"]


def wait_camera(session, view: str, timeout: float = 20.0) -> None:
    """Until the session is in ``view`` and the client reports the camera the session asked for."""
    def ok():
        t, r = session.camera_target, session.camera_reported
        return (session.state.view == view and t is not None and r is not None and r[0] > t[2]
                and np.allclose(r[1], t[0], atol=1e-2) and np.allclose(r[2], t[1], atol=1e-2))
    wait_until(ok, timeout, f"the camera of view {view!r}")
    time.sleep(0.3)


def bev_screen(page, session, uv) -> tuple[float, float]:
    return screen_xy(page, session, session.layout.bev.pixel_to_world(np.asarray([uv], float))[0])


def fisheye_screen(page, session, cam: str, xy_full) -> tuple[float, float]:
    from linemark.geometry.rig import CameraName

    panel = session.layout.fisheye[CameraName(cam)]
    scale = session.app.source.display_scale()
    return screen_xy(page, session, panel.pixel_to_world(np.asarray([xy_full], float) * scale)[0])


def shot(page, name: str) -> Path:
    """Screenshot (mouse moved off the scene first: viser tints hovered clickable nodes)."""
    page.mouse.move(2, 690)
    time.sleep(0.3)
    p = artifacts_dir() / f"{name}.png"
    page.screenshot(path=str(p))
    return p


def drag(page, a, b, steps: int = 12, dt: float = 0.04) -> None:
    """Press at ``a``, move to ``b`` in ``steps`` (paced: viser throttles drag updates), release."""
    page.mouse.move(*a)
    page.mouse.down()
    time.sleep(dt)
    for k in range(1, steps + 1):
        t = k / steps
        page.mouse.move(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)
        time.sleep(dt)
    page.mouse.up()
