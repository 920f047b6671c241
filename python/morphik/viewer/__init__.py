"""See the solutions: a local 3D viewer in the browser (viser), and screenshots through headless Chromium.

    pip install ".[viewer]"
    morphik view panda --tip panda_hand_tcp                        # open http://127.0.0.1:8080
    morphik view panda --tip panda_hand_tcp --screenshot out.png   # one frame, no display needed

    import morphik, morphik.viewer
    solver = morphik.Solver("panda.urdf", tip="panda_hand_tcp")
    morphik.viewer.view(solver)                                    # serves until Ctrl-C

The viewer's dependencies (viser, playwright) are the optional `viewer` extra; `import morphik` never
imports them, and this module imports them only when a viewer starts.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Optional

import numpy as np

from ..errors import MorphikError, UnknownRobotOrFile, ViewerNotInstalled  # noqa: F401  (re-exported)

__all__ = ["view", "screenshot", "resolve_robot", "require", "ViewerNotInstalled", "UnknownRobotOrFile"]

INSTALL_HINT = 'pip install "morphik[viewer]"  (or, in a checkout: pip install ".[viewer]")'


def _require_viser() -> None:
    try:
        import viser  # noqa: F401
    except ImportError as e:
        raise ViewerNotInstalled(f"the viewer needs viser: {INSTALL_HINT}") from e


def require(screenshot: bool = False) -> None:
    """Fail early, in one line, when the viewer (viser) or, for screenshots, playwright or Chromium is missing."""
    _require_viser()
    if screenshot:
        from . import browser

        browser.find_chromium()
        browser._playwright()


def resolve_robot(robot: str, tip: Optional[str] = None, base: Optional[str] = None) -> tuple[str, str, Optional[str]]:
    """`morphik.robots.real.resolve`, kept here for callers of the viewer (no viewer dependency involved)."""
    from ..robots.real import resolve

    return resolve(robot, tip, base)


def _app(solver, target=None, **kw):
    _require_viser()
    from .app import ViewerApp

    return ViewerApp(solver, target=target, **kw)


def view(solver, target: Optional[np.ndarray] = None, *, ghosts: int = 8, samples: int = 128,
         closest: bool = False, seed: Optional[int] = None, host: str = "127.0.0.1", port: int = 8080,
         urdf: Optional[str] = None, meshes: bool = True, block: bool = True, threshold: float = 0.25):
    """Serve the live viewer for `solver` (a `morphik.Solver`) at http://host:port/ (the next free port when
    `port` is taken). `target`: the first target (4,4) in the chain's base frame (default: the tip pose at
    mid-range joints). `block=False` returns the running `ViewerApp` (call `.stop()`); else serves until
    Ctrl-C."""
    app = _app(solver, target, ghosts=ghosts, samples=samples, closest=closest, seed=seed, host=host, port=port,
               urdf=urdf, meshes=meshes, threshold=threshold)
    if app.port != app.requested_port:
        print(f"morphik view: port {app.requested_port} is in use; serving on {app.port}", file=sys.stderr)
    app.request()
    if not block:
        return app
    print(f"morphik view: open {app.url}  (Ctrl-C to stop)", file=sys.stderr)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return None


def screenshot(solver, path: str, target: Optional[np.ndarray] = None, *, ghosts: int = 8, samples: int = 128,
               seed: Optional[int] = 0, width: int = 1280, height: int = 800, urdf: Optional[str] = None,
               meshes: bool = True, port: int = 8080, timeout: float = 90.0, threshold: float = 0.25) -> dict:
    """Render one frame of the viewer to the PNG `path` in headless Chromium and return the solve summary
    (`ViewerApp.last`). The timings are left out of the panel, so a fixed `seed` gives the same image."""
    from . import browser

    exe = browser.find_chromium()  # fail before starting anything
    browser._playwright()
    app = _app(solver, target, ghosts=ghosts, samples=samples, seed=seed, host="127.0.0.1", port=port, urdf=urdf,
               meshes=meshes, show_timing=False, verbose=False, threshold=threshold)
    try:
        app.request()
        if not app.wait_for_update(1, timeout):
            raise MorphikError(f"the first solve did not finish within {timeout:.0f} s")
        with browser.page(width, height, executable=exe) as pg:
            browser.open_viewer(pg, app.url, app.update_count, timeout)
            browser.capture_stable(pg, path)
        return dict(app.last)
    finally:
        app.stop()
