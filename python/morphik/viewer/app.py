"""The live viewer: a viser server showing a `morphik.Solver`'s solutions for a target you drag.

Scene: the robot's meshes (or capsules), the best solution solid, up to N distinct other solutions (from
`Solver.sample`, distinct modulo whole turns in every joint: a configuration a turn away draws the same arm)
as translucent ghosts, the target as a transform gizmo. Each gizmo move
queues a re-solve; a worker thread always solves the latest target (drags coalesce). Panel: errors, solve
and sample time, distinct count, sliders for N and the sample count, a "closest to current" toggle
(`solve(closest_to=...)`: the solution follows the previous one), and the joints within 5% of a limit,
whose links are coloured.

Scene-ready signal: after each update is on its way to the browsers, a hidden element
`<span id="morphik-ready" data-update="K">` in the panel carries the update count; the screenshot path waits
for it (the messages arrive in order, so the scene of update K is there when it is).
"""
from __future__ import annotations

import errno
import inspect
import socket
import threading
import time
from typing import Any, Callable, Optional

import numpy as np

from ..solve.select import wrapped_distance
from ..solve.solver import distinct_solutions
from .geometry import RobotGeometry

SOLID = (128, 134, 148)
NEAR_LIMIT = (235, 85, 35)
GHOST_COLORS = np.array([(66, 135, 245), (46, 184, 92), (166, 86, 222), (242, 177, 30), (0, 172, 193),
                         (232, 68, 140), (120, 144, 30), (90, 100, 230), (200, 120, 60), (40, 150, 150)],
                        dtype=np.uint8)
GHOST_OPACITY = 0.35
LIMIT_MARGIN = 0.05
"""A joint within this fraction of its range from a limit is coloured."""


def free_port(host: str, port: int, tries: int = 100) -> int:
    """`port` if it is free on `host`, else the next free one above it. Probed with SO_REUSEADDR, as servers
    bind: a port that only holds closed connections in TIME-WAIT (for a minute after a screenshot) is free."""
    for p in range(port, port + tries):
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, p))
                return p
            except OSError as e:
                if e.errno not in (errno.EADDRINUSE, errno.EACCES):
                    raise
    raise OSError(f"no free port in {port}..{port + tries - 1} on {host}")


def call_seeded(fn: Callable, solver: Any, seed: Optional[int], *args, **kwargs):
    """`fn(*args, seed=seed, **kwargs)` where `fn` takes a seed; else with `solver.options.seed` set for the call."""
    if seed is None:
        return fn(*args, **kwargs)
    try:
        takes_seed = "seed" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        takes_seed = False
    if takes_seed:
        return fn(*args, seed=seed, **kwargs)
    opts = getattr(solver, "options", None)
    if opts is None or not hasattr(opts, "seed"):
        return fn(*args, **kwargs)
    old = opts.seed
    opts.seed = seed
    try:
        return fn(*args, **kwargs)
    finally:
        opts.seed = old


def converged_mask(sample_set) -> np.ndarray:
    """A SampleSet's converged mask (`.converged`, formerly `.in_spec`)."""
    m = getattr(sample_set, "converged", None)
    return np.asarray(m if m is not None else sample_set.in_spec, dtype=bool)


def _se3_matrix(M) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = M.rotation, M.translation
    return T


def _wxyz(R: np.ndarray) -> np.ndarray:
    from .geometry import _quat_wxyz

    return _quat_wxyz(R)


def _rot(wxyz) -> np.ndarray:
    from .geometry import _rot_from_wxyz

    return _rot_from_wxyz(np.asarray(wxyz, dtype=np.float64))


class ViewerApp:
    """A viser server for one solver. `view()` and `screenshot()` in `morphik.viewer` are the entry points.

    Args:
        solver: a `morphik.Solver`.
        target: initial target (4,4) in the chain's base frame (default: the tip pose at mid-range joints).
        urdf: the URDF for the meshes (default: the path the solver was built from, if any).
        ghosts: distinct solutions drawn as ghosts (N); samples: samples per solve and per sample() call.
        closest: start with "closest to current" on.
        seed: sampling seed of every solve (None: a fresh draw each time).
        threshold: the distinct rule's threshold [rad].
        host, port: where to serve (the next free port when `port` is taken).
        meshes: False draws capsules even where the URDF has meshes.
        show_timing: False leaves the timings out of the panel (screenshots: same seed, same image).
        verbose: False silences viser's banner.
    """

    MAX_GHOSTS = 32

    def __init__(self, solver, target: Optional[np.ndarray] = None, urdf: Optional[str] = None, ghosts: int = 8,
                 samples: int = 128, closest: bool = False, seed: Optional[int] = None, threshold: float = 0.25,
                 host: str = "127.0.0.1", port: int = 8080, meshes: bool = True, show_timing: bool = True,
                 verbose: bool = True):
        import pinocchio as pin
        import viser

        self.solver = solver
        self.chain = solver.chain
        self.model = solver.pin_model
        self.seed, self.threshold, self.show_timing, self.verbose = seed, float(threshold), show_timing, verbose
        chain, model = self.chain, self.model
        names = list(chain.joint_names or [])
        self.joint_names = names or [f"j{i}" for i in range(chain.n)]
        self.chain_joint_ids = [model.getJointId(n) for n in names]
        self.continuous = np.array([model.nqs[j] == 2 for j in self.chain_joint_ids], dtype=bool) \
            if names else np.zeros(chain.n, dtype=bool)
        tip = getattr(solver, "tip", None)
        base = getattr(solver, "base", None)
        self.q_ref = np.asarray(chain.to_pinocchio_q(chain.mid)).reshape(-1)
        data = model.createData()
        pin.framesForwardKinematics(model, data, self.q_ref)
        self.T_world_base = _se3_matrix(data.oMf[model.getFrameId(base)]) if base else np.eye(4)
        urdf = urdf if urdf is not None else getattr(solver, "urdf_path", None)
        self.geometry = RobotGeometry(model, urdf, self.chain_joint_ids, model.getFrameId(tip) if tip else 0,
                                      chain.reach, q_ref=self.q_ref, meshes=meshes)
        self.target = np.asarray(target, dtype=np.float64) if target is not None else self.default_target()
        self.q_best: Optional[np.ndarray] = None
        self.last: dict = {}
        self.update_count = 0
        self._cv = threading.Condition()
        self._pending = False
        self._requested = 0  # generation of the latest request; `_served`: of the latest finished solve
        self._served = 0
        self._stop = False

        self.requested_port = int(port)
        self.port = free_port(host, int(port))
        self.host = host
        with self._quiet():
            self.server = viser.ViserServer(host=host, port=self.port, verbose=False)
        self.port = self.server.get_port()
        self._build_scene()
        self._build_gui(ghosts, samples, closest)
        self._worker = threading.Thread(target=self._loop, name="morphik-viewer-solve", daemon=True)
        self._worker.start()

    # frames ------------------------------------------------------------------------------------------
    def default_target(self) -> np.ndarray:
        """The tip pose (base frame) at mid-range joints, unless that is near a singularity (a straight arm):
        then the best-conditioned of 32 fixed random configurations with the tip above the base."""
        c = self.chain
        Q = np.concatenate([c.mid[None], c.random_q(32, np.random.default_rng(0))])
        J = np.array(c.jacobian(Q), dtype=np.float64)
        J[:, :3, :] /= max(c.reach, 1e-9)
        w = np.sqrt(np.clip(np.linalg.det(J @ np.transpose(J, (0, 2, 1))), 0, None))
        T = np.asarray(c.fk(Q))
        w = np.where(T[:, 2, 3] > 0.1 * c.reach, w, 0.0)
        k = 0 if w[0] >= 0.5 * w.max() else int(np.argmax(w))
        return T[k]

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def _world(self, T_base: np.ndarray) -> np.ndarray:
        return self.T_world_base @ T_base

    def _base(self, T_world: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.T_world_base, T_world)

    # scene -------------------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.server
        g = self.geometry
        s.scene.set_up_direction("+z")
        s.gui.configure_theme(show_logo=False, show_share_button=False, control_width="medium")
        # plain lights, no environment map and no shadows: image-based lighting costs seconds per frame in
        # software WebGL (headless Chromium), and the same lights everywhere keep screenshots like the live view
        s.scene.configure_environment_map(hdri=None)
        s.scene.configure_default_lights(enabled=True, cast_shadow=False)
        s.scene.add_light_hemisphere("/lights/fill", sky_color=(255, 255, 255), ground_color=(90, 90, 100),
                                     intensity=1.2)
        reach = self.chain.reach
        b0 = self.T_world_base[:3, 3]
        lo, hi = g.bounds(np.stack([self.q_ref]))
        floor = float(min(b0[2], lo[2]))
        # frame the workspace between the base and the target (the arm, the target and the ghosts stay in view)
        centre = 0.5 * (b0 + np.array([0.0, 0.0, 0.3 * reach])) + 0.5 * self._world(self.target)[:3, 3]
        radius = 0.85 * reach
        fov = np.radians(45.0)
        view_dir = np.array([1.0, 0.8, 0.55])
        view_dir /= np.linalg.norm(view_dir)
        right = np.cross(np.array([0.0, 0.0, 1.0]), view_dir)
        right /= np.linalg.norm(right)
        look = centre + 0.3 * radius * right  # the robot a little left of the middle, clear of the panel
        s.initial_camera.fov = float(fov)
        s.initial_camera.look_at = tuple(look)
        s.initial_camera.position = tuple(look + view_dir * radius / np.tan(fov / 2))
        s.initial_camera.up = (0.0, 0.0, 1.0)
        cell = float(10 ** np.floor(np.log10(max(reach, 1e-3) / 2)))
        s.scene.add_grid("/grid", width=3 * reach, height=3 * reach, cell_size=cell, section_size=5 * cell,
                         position=(b0[0], b0[1], floor), shadow_opacity=0.0)
        Tw = self._world(self.target)
        self.solid, self.ghost_nodes = [], []
        wxyz, pos, sc = g.poses(self.q_ref[None])
        for i, part in enumerate(g.parts):
            self.solid.append(s.scene.add_mesh_simple(
                f"/robot/part{i}", part.vertices, part.faces, color=SOLID, wxyz=wxyz[i, 0], position=pos[i, 0],
                scale=tuple(sc[i, 0]), cast_shadow=False, receive_shadow=False))
        for i, part in enumerate(g.parts):
            if not part.moving:
                self.ghost_nodes.append(None)
                continue
            self.ghost_nodes.append(s.scene.add_batched_meshes_simple(
                f"/ghosts/part{i}", part.vertices, part.faces, batched_wxyzs=wxyz[i], batched_positions=pos[i],
                batched_scales=sc[i], batched_colors=GHOST_COLORS[:1], opacity=GHOST_OPACITY, lod="off",
                cast_shadow=False, receive_shadow=False, visible=False))
        self.gizmo = s.scene.add_transform_controls(
            "/target", scale=0.22 * reach, line_width=3.0, depth_test=False, wxyz=_wxyz(Tw[:3, :3]),
            position=Tw[:3, 3])

        @self.gizmo.on_update
        def _(_event) -> None:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = _rot(self.gizmo.wxyz), np.asarray(self.gizmo.position, dtype=np.float64)
            self.target = self._base(T)
            self.request()

    def _build_gui(self, ghosts: int, samples: int, closest: bool) -> None:
        gui = self.server.gui
        label = f"{self.chain.n}-DoF chain -> {getattr(self.solver, 'tip', '')}"
        gui.add_markdown(f"**morphik** — {label}")
        self.status = gui.add_markdown("solving…")
        self.n_ghosts = gui.add_slider("ghosts (N)", min=0, max=self.MAX_GHOSTS, step=1, initial_value=int(ghosts))
        self.n_samples = gui.add_slider("samples", min=8, max=1024, step=8, initial_value=int(samples))
        self.closest = gui.add_checkbox("closest to current", initial_value=bool(closest))
        reset = gui.add_button("reset target")
        self.ready = gui.add_html('<span id="morphik-ready" data-update="0"></span>')
        for h in (self.n_ghosts, self.n_samples, self.closest):
            h.on_update(lambda _e: self.request())

        @reset.on_click
        def _(_e) -> None:
            self.set_target(self.default_target())

    # solving -----------------------------------------------------------------------------------------
    def set_target(self, T_base: np.ndarray, wait: bool = False, timeout: float = 60.0) -> None:
        """Move the target (and the gizmo) to `T_base` (4,4) in the base frame and re-solve."""
        self.target = np.asarray(T_base, dtype=np.float64)
        Tw = self._world(self.target)
        self.gizmo.wxyz, self.gizmo.position = _wxyz(Tw[:3, :3]), Tw[:3, 3]
        generation = self.request()
        if wait:
            self._wait(lambda: self._served >= generation, timeout)

    def request(self) -> int:
        """Ask the worker for a solve of the current target; returns the request's generation."""
        with self._cv:
            self._requested += 1
            self._pending = True
            self._cv.notify_all()
            return self._requested

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Block until every request so far (GUI callbacks included) has been solved; False on timeout."""
        return self._wait(lambda: self._served >= self._requested, timeout)

    def wait_for_update(self, count: int, timeout: float = 60.0) -> bool:
        """Block until `update_count >= count`; False on timeout."""
        return self._wait(lambda: self.update_count >= count, timeout)

    def _wait(self, done, timeout: float) -> bool:
        end = time.monotonic() + timeout
        with self._cv:
            while not done():
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def _loop(self) -> None:
        import torch

        while True:
            with self._cv:
                while not self._pending and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                self._pending = False
                generation, target = self._requested, self.target  # what this solve answers
            try:
                with torch.inference_mode():
                    self.update(target)
            except Exception as e:  # noqa: BLE001  (keep serving; show the error)
                self.status.content = f"**error:** `{type(e).__name__}: {e}`"
                with self._cv:
                    self.update_count += 1
            with self._cv:
                self._served = generation
                self._cv.notify_all()

    def solve(self, T: np.ndarray) -> dict:
        """Solve one base-frame target: the best solution, the ghosts and what the panel shows."""
        solver, chain = self.solver, self.chain
        S = int(self.n_samples.value)
        closest = self.q_best if (self.closest.value and self.q_best is not None) else None
        t0 = time.perf_counter()
        res = call_seeded(solver.solve, solver, self.seed, T, samples=S, closest_to=closest)
        t_solve = time.perf_counter() - t0
        t0 = time.perf_counter()
        ss = call_seeded(solver.sample, solver, self.seed, T, n=S)
        t_sample = time.perf_counter() - t0
        q_best = np.asarray(res.q)[0]
        a_best = np.asarray(chain.from_pinocchio_q(q_best[None]))[0]
        idx = np.asarray(ss.distinct(self.threshold), dtype=np.int64)
        ok = converged_mask(ss)
        angles = np.asarray(ss.joint_angles)
        # ghosts differ modulo whole turns in every joint: a sample a turn away from another draws the same arm
        turns = np.ones(chain.n, dtype=bool)
        shown = np.flatnonzero(ok)
        shown = shown[distinct_solutions(angles[shown], self.threshold, turns)]
        far = wrapped_distance(angles[shown], a_best, turns).max(axis=1) >= self.threshold
        others = shown[far]
        err = np.asarray(ss.position_error) / 1e-3 + np.asarray(ss.orientation_error) / np.radians(1.0)
        others = others[np.argsort(err[others], kind="stable")]
        span = chain.upper - chain.lower
        frac = (a_best - chain.lower) / np.where(span > 0, span, 1.0)
        near = ((frac < LIMIT_MARGIN) | (frac > 1 - LIMIT_MARGIN)) & ~self.continuous & (span > 0)
        return dict(target=T.copy(), q=q_best, angles=a_best, converged=bool(np.asarray(res.converged)[0]),
                    position_error=float(np.asarray(res.position_error)[0]),
                    orientation_error=float(np.asarray(res.orientation_error)[0]),
                    t_solve=t_solve, t_sample=t_sample, samples=S, n_converged=int(ok.sum()), n_distinct=len(idx),
                    ghost_q=np.asarray(ss.q)[others], near=near, frac=frac, closest=closest is not None)

    def update(self, T: np.ndarray) -> dict:
        """Solve `T` and redraw (the worker thread calls this; callable directly for scripting)."""
        out = self.solve(T)
        N = int(self.n_ghosts.value)
        ghost_q = out["ghost_q"][:N]
        g = self.geometry
        wxyz, pos, sc = g.poses(np.concatenate([out["q"][None], ghost_q]))
        near_parts = {i for i, p in enumerate(g.parts) if p.chain_index >= 0 and out["near"][p.chain_index]}
        K = len(ghost_q)
        colors = GHOST_COLORS[np.arange(K) % len(GHOST_COLORS)]
        with self.server.atomic():
            for i, node in enumerate(self.solid):
                node.wxyz, node.position = wxyz[i, 0], pos[i, 0]
                if g.parts[i].capsule is not None:
                    node.scale = tuple(sc[i, 0])
                node.color = NEAR_LIMIT if i in near_parts else SOLID
            for i, node in enumerate(self.ghost_nodes):
                if node is None:
                    continue
                if K == 0:
                    node.visible = False
                    continue
                # a ghost link where the best solution's link is (same upstream joints) would only z-fight
                # with it: drawn fully transparent
                same = (np.linalg.norm(pos[i, 1:] - pos[i, :1], axis=1) < 0.01 * self.chain.reach) & \
                    (np.abs(np.sum(wxyz[i, 1:] * wxyz[i, :1], axis=1)) > np.cos(np.radians(4.0)))
                node.batched_wxyzs = wxyz[i, 1:].astype(np.float32)
                node.batched_positions = pos[i, 1:].astype(np.float32)
                node.batched_scales = sc[i, 1:].astype(np.float32)
                node.batched_colors = colors
                node.batched_opacities = np.where(same, 0.0, 1.0).astype(np.float32)
                node.visible = True
            self.status.content = self._status_text(out, K)
        self.q_best = out["q"]
        out["ghosts_drawn"] = K
        with self._cv:
            self.last = out
            self.update_count += 1
            self.ready.content = f'<span id="morphik-ready" data-update="{self.update_count}"></span>'
            self._cv.notify_all()
        return out

    def _status_text(self, out: dict, drawn: int) -> str:
        p = out["target"][:3, 3]
        ok = "converged" if out["converged"] else "**not converged** (best effort)"
        rows = [
            "| | |", "|---|---|",
            f"| target (base) | {p[0]:+.3f} {p[1]:+.3f} {p[2]:+.3f} m |",
            f"| best solution | {ok} |",
            f"| position error | {out['position_error'] * 1e3:.4f} mm |",
            f"| orientation error | {np.degrees(out['orientation_error']):.4f}° |",
        ]
        if self.show_timing:
            rows.append(f"| solve / sample | {out['t_solve'] * 1e3:.0f} ms / {out['t_sample'] * 1e3:.0f} ms |")
        rows += [
            f"| distinct solutions | {out['n_distinct']} |",
            f"| samples converged | {out['n_converged']} of {out['samples']} |",
            f"| ghosts drawn | {drawn} |",
        ]
        near = [f"{self.joint_names[i]} ({100 * min(out['frac'][i], 1 - out['frac'][i]):.0f}%)"
                for i in np.flatnonzero(out["near"])]
        rows.append(f"| within 5% of a limit | {', '.join(near) if near else 'none'} |")
        return "\n".join(rows)

    # lifecycle ---------------------------------------------------------------------------------------
    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._worker.join(timeout=10)
        with self._quiet():
            self.server.stop()

    def _quiet(self):
        """viser prints its banner and "Server stopped" whatever its `verbose`; silenced unless `verbose`."""
        import contextlib
        import io

        return contextlib.nullcontext() if self.verbose else contextlib.redirect_stdout(io.StringIO())

    def __enter__(self) -> "ViewerApp":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
