"""`morphik view`: the scene it builds, its bad-input errors, and screenshots through headless Chromium.

The screenshot tests need the `viewer` extra (viser, playwright) and a Chromium; `.ci/run` installs both, so
CI runs them. They skip, saying why, only where those cannot be had.
"""
import importlib.util
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from morphik import cli
from morphik.robots import real as robots
from morphik.viewer import UnknownRobotOrFile, resolve_robot
from morphik.viewer.geometry import RobotGeometry, capsule_mesh, cluster_decimate

HAVE_VISER = importlib.util.find_spec("viser") is not None
needs_viser = pytest.mark.skipif(not HAVE_VISER, reason='viser missing: pip install ".[viewer]"')


def _chromium_reason():
    """Why the screenshot tests cannot run here, or None."""
    if not HAVE_VISER or importlib.util.find_spec("playwright") is None:
        return 'the viewer extra is missing (pip install ".[viewer]"): viser and playwright'
    from morphik.viewer import browser

    try:
        browser.find_chromium()
    except browser.BrowserNotFound as e:
        return f"{e} (.ci/run installs it with apt-get)"
    return None


needs_browser = pytest.mark.skipif(_chromium_reason() is not None, reason=str(_chromium_reason()))


# geometry (no viser) ------------------------------------------------------------------------------
def _panda_geometry(**kw):
    e = robots.get("panda")
    m, c = e.pinocchio_model(), e.chain()
    return e, m, c, RobotGeometry(m, e.urdf, [m.getJointId(n) for n in c.joint_names], m.getFrameId(e.tip),
                                  c.reach, **kw)


def test_panda_meshes_load_and_follow_the_configuration():
    """The Panda's visual meshes load (simplified), every chain joint carries one, and they move with q."""
    import pinocchio as pin

    e, m, c, g = _panda_geometry()
    assert g.has_meshes and not any(p.capsule for p in g.parts)
    assert {p.chain_index for p in g.parts} >= set(range(7))
    assert 5_000 < g.triangles < 60_000  # simplified from about 135,000
    q0 = pin.neutral(m)
    q1 = c.to_pinocchio_q(c.mid)[0]
    _, p0, _ = g.poses(q0[None])
    _, p1, _ = g.poses(q1[None])
    moved = np.linalg.norm(p1[:, 0] - p0[:, 0], axis=1)
    assert moved[[p.chain_index for p in g.parts].index(0)] < 1e-9  # link1 turns in place
    assert moved.max() > 0.1


def test_capsules_where_the_urdf_has_no_meshes(tmp_path):
    """A URDF without visual geometry is drawn as one capsule per chain joint, ending at the next joint/tip."""
    joints, links = [], ['<link name="l0"/>']
    for i in range(6):
        axis = "0 0 1" if i % 2 == 0 else "0 1 0"
        links.append(f'<link name="l{i + 1}"/>')
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
                      f'<origin xyz="0 0 {0.1 if i else 0.0}"/><axis xyz="{axis}"/>'
                      f'<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>')
    links.append('<link name="tool"/>')
    joints.append('<joint name="tool_joint" type="fixed"><parent link="l6"/><child link="tool"/>'
                  '<origin xyz="0 0 0.08"/></joint>')
    path = tmp_path / "bare.urdf"
    path.write_text(f'<robot name="bare">{"".join(links)}{"".join(joints)}</robot>')
    import pinocchio as pin

    from morphik import Chain

    m = pin.buildModelFromUrdf(str(path))
    c = Chain.from_pinocchio(m, "tool")
    g = RobotGeometry(m, str(path), [m.getJointId(n) for n in c.joint_names], m.getFrameId("tool"), c.reach)
    assert not g.has_meshes and len(g.parts) == 6 and all(p.capsule for p in g.parts)
    lengths = sorted(round(p.length, 6) for p in g.parts)
    assert lengths == [0.08, 0.1, 0.1, 0.1, 0.1, 0.1]
    q = c.to_pinocchio_q(np.full(6, 0.7))[0]
    _, pos, sc = g.poses(q[None])
    assert np.allclose(sc, 1.0)  # segments are rigid: no stretching
    assert pos[-1, 0, 2] < 0.5


def test_cluster_decimate_keeps_the_shape():
    v, f = capsule_mesh(0.1, 0.5, segments=64, rings=24)
    v2, f2 = cluster_decimate(v, f, 0.03)
    assert len(f2) < len(f) / 3 and f2.max() < len(v2)
    assert np.allclose(v2.min(0), v.min(0), atol=0.03) and np.allclose(v2.max(0), v.max(0), atol=0.03)


# bad input ----------------------------------------------------------------------------------------
def test_unknown_robot_lists_the_catalogue(capsys):
    with pytest.raises(UnknownRobotOrFile) as e:
        resolve_robot("pandaa")
    msg = str(e.value)
    assert "closest: panda" in msg and "catalogue: " in msg and "ur5" in msg and "\n" not in msg
    assert cli.main(["view", "not_a_robot"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "catalogue:" in err


def test_catalogue_name_gives_its_tip_and_base():
    urdf, tip, base = resolve_robot("panda")
    assert os.path.isfile(urdf) and tip == "panda_hand_tcp" and base == "panda_link0"
    assert resolve_robot("panda", tip="panda_link8")[1] == "panda_link8"


@needs_viser
def test_no_browser_is_one_line_naming_the_package(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("MORPHIK_CHROMIUM", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no chromium on it
    rc = cli.main(["view", "panda", "--screenshot", str(tmp_path / "x.png")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "chromium" in err and "apt-get install" in err
    assert not (tmp_path / "x.png").exists()


def test_import_morphik_does_not_import_viser():
    code = textwrap.dedent("""
        import sys, morphik, morphik.viewer, morphik.cli
        morphik.cli.build_parser()
        bad = [m for m in ("viser", "playwright", "trimesh") if m in sys.modules]
        assert not bad, bad
    """)
    subprocess.run([sys.executable, "-c", code], check=True)


# the app without a browser ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def panda_solver():
    import morphik

    urdf, tip, base = resolve_robot("panda")
    return morphik.Solver(urdf, tip=tip, base=base)


@needs_viser
def test_port_in_use_picks_the_next_free_one(panda_solver):
    from morphik.viewer.app import ViewerApp, free_port

    port = free_port("127.0.0.1", 18730)
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen(1)
        with ViewerApp(panda_solver, port=port, verbose=False) as app:
            assert app.port > port and app.requested_port == port
            assert app.url == f"http://127.0.0.1:{app.port}/"


@needs_viser
def test_update_draws_best_and_distinct_ghosts_and_follows_with_closest(panda_solver):
    """An update solves the target (converged), draws at most N ghosts that differ from the best by the
    distinct rule, colours joints near a limit, and with "closest to current" a small target move keeps
    the solution near the previous one."""
    from morphik.viewer.app import ViewerApp

    c = panda_solver.chain
    with ViewerApp(panda_solver, seed=0, ghosts=5, samples=64, verbose=False) as app:
        T = app.target
        app.set_target(T, wait=True)
        out = app.last
        assert out["converged"] and out["position_error"] < 1e-3
        assert out["ghosts_drawn"] <= 5 and out["n_distinct"] >= 1
        ga = c.from_pinocchio_q(out["ghost_q"])
        d = np.abs(ga - out["angles"])
        d = np.minimum(np.mod(d, 2 * np.pi), 2 * np.pi - np.mod(d, 2 * np.pi))  # a turn away draws the same arm
        assert np.all(d.max(axis=1) >= 0.25)
        assert np.allclose(panda_solver.forward(out["q"][None])[0], T, atol=2e-3)
        # near-limit colouring: a target reached with joint 6 (range -0.0175..3.75) near its lower limit
        q = c.mid.copy()
        q[5] = c.lower[5] + 0.02 * (c.upper[5] - c.lower[5])
        app.closest.value = True  # its GUI callback re-solves the current target: let that finish first
        assert app.wait_idle()
        app.q_best = c.to_pinocchio_q(q)[0]
        app.set_target(c.fk(q[None])[0], wait=True)
        assert app.last["near"][5]
        assert any(tuple(node.color) == (235, 85, 35) for node in app.solid)
        # continuity: step the target 1 cm at a time; each solution stays near the one before
        prev = app.last["angles"]
        for k in range(3):
            T2 = app.target.copy()
            T2[1, 3] += 0.01
            app.set_target(T2, wait=True)
            assert app.last["converged"] and app.last["closest"]
            assert np.abs(app.last["angles"] - prev).max() < 0.2
            prev = app.last["angles"]


# screenshots --------------------------------------------------------------------------------------
def _pixels(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(np.int16)


def _robot_in_the_middle(img):
    """Robot pixels in the middle of the frame: dark shaded and coloured (ghost) pixels, far above what the
    grid alone gives (about 2% dark, no coloured pixels)."""
    H, W, _ = img.shape
    mid = img[H // 4: 3 * H // 4, W // 8: 5 * W // 8]
    dark = (mid.max(-1) < 200).mean()
    coloured = ((mid.max(-1) - mid.min(-1)) > 40).mean()
    return dark, coloured


@needs_browser
def test_screenshot_shows_the_robot_and_depends_on_the_target(tmp_path, capsys, panda_solver):
    """`morphik view panda --tip panda_hand_tcp --screenshot` writes a PNG with the arm and its ghosts in the
    middle; another target gives another image; the same target and seed give the same image."""
    from morphik.viewer import screenshot

    a = tmp_path / "a.png"
    rc = cli.main(["view", "panda", "--tip", "panda_hand_tcp", "--screenshot", str(a), "--size", "960", "600"])
    out = capsys.readouterr().out
    assert rc == 0 and a.is_file() and "wrote" in out and "ghosts" in out, out
    img_a = _pixels(a)
    assert img_a.shape == (600, 960, 3)
    dark, coloured = _robot_in_the_middle(img_a)
    assert dark > 0.05 and coloured > 0.01, (dark, coloured)

    c = panda_solver.chain
    q = c.mid.copy()
    q[0] += 1.2
    q[3] += 0.5
    b = tmp_path / "b.png"
    screenshot(panda_solver, str(b), c.fk(q[None])[0], seed=0, width=960, height=600)
    img_b = _pixels(b)
    dark_b, coloured_b = _robot_in_the_middle(img_b)
    assert dark_b > 0.05 and coloured_b > 0.01, (dark_b, coloured_b)
    assert np.abs(img_a - img_b).mean() > 1.0

    a2 = tmp_path / "a2.png"
    screenshot(panda_solver, str(a2), seed=0, width=960, height=600)
    assert a2.read_bytes() == a.read_bytes()


@needs_browser
def test_live_view_follows_scripted_gizmo_drags(panda_solver):
    """Mouse drags on the gizmo's x arrow in headless Chromium move the target; the viewer re-solves during
    the drag, the final solution reaches the final target, and with "closest to current" it stays close to
    the previous one."""
    from morphik.viewer import browser
    from morphik.viewer.app import ViewerApp
    from morphik.viewer.scripted import drag_axis

    W, H = 960, 600
    with ViewerApp(panda_solver, seed=0, ghosts=4, samples=64, closest=True, verbose=False) as app:
        app.request()
        assert app.wait_for_update(1, 60)
        with browser.page(W, H) as pg:
            browser.open_viewer(pg, app.url, app.update_count)
            r = drag_axis(pg, app, 0, -8, W, H)
            assert r is not None, "the gizmo's x arrow is not on screen"
            assert r["along_axis"] < -0.01 and r["rotated_deg"] < 0.01, r
            assert r["updates"] >= 2 and r["solved_final"] and r["converged"], r
            assert r["tip_error"] < 1e-3 and r["closest"] and r["joint_change"] < 0.5, r
