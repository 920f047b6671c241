"""Scripted gizmo drags: real mouse drags on the target gizmo in a (headless) browser page, for tests and
demos of the live view.

The gizmo's arrows are found on screen by projecting the target frame's axes with the browser's camera (as
the server knows it) and looking for the arrow's colour along each projection.
"""
from __future__ import annotations

import io
import time
from typing import Optional

import numpy as np

AXIS_COLORS = {0: (255, 32, 96), 1: (32, 223, 128), 2: (32, 128, 255)}
"""The gizmo's (drei PivotControls) axis colours: x, y, z."""


def camera_of(app, timeout: float = 15.0) -> tuple:
    """(position, look_at, up, vertical fov [rad]) of the first connected browser's camera (a browser counts
    as connected once it has reported its camera)."""
    end = time.monotonic() + timeout
    while True:
        clients = list(app.server.get_clients().values())
        if clients and clients[0].camera.fov > 0:
            break
        if time.monotonic() > end:
            raise RuntimeError("no browser has reported its camera to the viewer")
        time.sleep(0.1)
    cam = clients[0].camera
    return (np.asarray(cam.position, dtype=np.float64), np.asarray(cam.look_at, dtype=np.float64),
            np.asarray(cam.up_direction, dtype=np.float64), float(cam.fov))


def project(p: np.ndarray, camera: tuple, width: int, height: int) -> np.ndarray:
    """Pixel coordinates (x right, y down) of the world point `p`."""
    pos, look, up, fov = camera
    f = look - pos
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(p, dtype=np.float64) - pos
    x, y, z = d @ r, d @ u, d @ f
    t = np.tan(fov / 2)
    return np.array([(x / (z * t * width / height) + 1) / 2 * width, (1 - y / (z * t)) / 2 * height])


def find_arrow(pg, app, axis: int, width: int, height: int) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(grab point, unit screen direction) of the gizmo's `axis` arrow, or None when it is not visible."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(pg.screenshot(type="png"))).convert("RGB")).astype(np.int32)
    cam = camera_of(app)
    Tw = app._world(app.target)
    c0 = project(Tw[:3, 3], cam, width, height)
    end = project(Tw[:3, 3] + app.gizmo.scale * Tw[:3, axis], cam, width, height)
    length = float(np.linalg.norm(end - c0))
    if length < 8:
        return None
    hits = []
    for a in np.linspace(0.45, 1.1, 40):
        x, y = (c0 + a * (end - c0)).round().astype(int)
        if 0 <= x < width and 0 <= y < height:
            patch = img[max(0, y - 2):y + 3, max(0, x - 2):x + 3].reshape(-1, 3)
            if (np.abs(patch - np.array(AXIS_COLORS[axis])).sum(1) < 90).any():
                hits.append(a)
    if not hits:
        return None
    return c0 + float(np.median(hits)) * (end - c0), (end - c0) / length


def drag_axis(pg, app, axis: int, pixels: float, width: int, height: int, steps: int = 10,
              timeout: float = 30.0) -> Optional[dict]:
    """Drag the gizmo's `axis` arrow by `pixels` along its screen direction with the mouse, wait until the
    viewer has solved the final target, and return what changed (None when the arrow is not visible)."""
    found = find_arrow(pg, app, axis, width, height)
    if found is None:
        return None
    grab, d = found
    n0, T0 = app.update_count, app.target.copy()
    a0 = np.asarray(app.last.get("angles")) if app.last else None
    pg.mouse.move(*grab)
    pg.mouse.down()
    for k in range(1, steps + 1):
        pg.mouse.move(*(grab + d * pixels * k / steps))
        time.sleep(0.05)
    pg.mouse.up()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with app._cv:
            done = not app._pending and app.last and np.allclose(app.last["target"], app.target)
        if done and app.update_count > n0:
            break
        time.sleep(0.1)
    last = app.last
    moved = app.target[:3, 3] - T0[:3, 3]
    fk = app.solver.forward(last["q"][None])[0]
    cos = np.clip((np.trace(T0[:3, :3].T @ app.target[:3, :3]) - 1) / 2, -1, 1)
    return dict(axis="xyz"[axis], pixels=pixels, moved=moved, along_axis=float(moved @ T0[:3, axis]),
                rotated_deg=float(np.degrees(np.arccos(cos))), updates=app.update_count - n0,
                solved_final=bool(np.allclose(last["target"], app.target)), converged=last["converged"],
                tip_error=float(np.linalg.norm(fk[:3, 3] - app.target[:3, 3])),
                joint_change=None if a0 is None else float(np.abs(last["angles"] - a0).max()),
                closest=last["closest"])
