"""The real-robot catalogue: counts per DoF class, every entry loads and matches Pinocchio, the wrist composites."""
import collections
import os
import tempfile
import zlib

import numpy as np
import pinocchio as pin
import pytest

from morphik import MorphikError
from morphik.robots import real as robots
from morphik.robot.importers import chain_from_urdf

CATALOGUE = robots.catalogue()
NAMES = [e.name for e in CATALOGUE]
HAVE_MANIFEST = robots.manifest_path() is not None


def test_counts_per_dof_class():
    """At least the paper's 14 / 8 / 14 / 8 robots per DoF class (12 six-DoF arms without ../shared/robots)."""
    counts = collections.Counter(e.dof for e in CATALOGUE)
    need = {6: 14 if HAVE_MANIFEST else 12, 7: 8, 8: 14, 9: 8}
    assert all(counts[d] >= n for d, n in need.items()), dict(counts)
    assert set(counts) == {6, 7, 8, 9}
    assert len(set(NAMES)) == len(NAMES)
    assert [e.dof for e in robots.catalogue(dofs=(8,))] == [8] * counts[8]


@pytest.mark.parametrize("name", NAMES)
def test_entry_loads_and_matches_pinocchio_fk(name):
    """Every catalogue entry loads, has its DoF, and its chain FK equals Pinocchio's base->tip pose of its own model."""
    e = robots.get(name)
    chain = e.chain()
    assert chain is e.chain()  # cached
    assert chain.n == e.dof and chain.name == e.name and len(chain.joint_names) == e.dof
    model = e.pinocchio_model()
    data = model.createData()
    b, t = model.getFrameId(e.base), model.getFrameId(e.tip)
    th = chain.random_q(20, np.random.default_rng(zlib.crc32(name.encode())))
    T = chain.fk(th)
    for k, q in enumerate(chain.to_pinocchio_q(th)):
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(T[k], data.oMf[b].actInv(data.oMf[t]).homogeneous, rtol=0, atol=1e-10)
    assert np.all(np.isfinite(chain.lower)) and np.all(chain.upper > chain.lower)


def test_sources_and_composites():
    """Composites are the 6- and 7-DoF example-robot-data arms plus two wrist joints with the Shadow-Hand limits."""
    erd = [e for e in CATALOGUE if e.source == "example-robot-data" and e.dof in (6, 7)]
    comps = {e.name: e for e in CATALOGUE if e.source == "composite"}
    assert {f"{a.name}_wrist2" for a in erd} == set(comps)
    for name, c in comps.items():
        assert c.dof == c.arm.dof + 2 and c.base == c.arm.base and c.tip == "wrist2_tip"
    chain = comps["ur5_wrist2"].chain()
    assert chain.joint_names[-2:] == ["wrist2_WRJ2", "wrist2_WRJ1"]
    np.testing.assert_allclose(chain.lower[-2:], [-0.523599, -0.698132])
    np.testing.assert_allclose(chain.upper[-2:], [0.174533, 0.488692])


@pytest.mark.parametrize("name", ["ur5_wrist2", "panda_wrist2", "kinova_jaco2_j2s6s200_wrist2", "g1_left_arm_wrist2"])
def test_wrist_geometry(name):
    """The wrist sits 0.04 m out along the arm's last axis; WRJ2 is perpendicular to it and to WRJ1, 0.034 m apart; tip 0.095 m on."""
    e = robots.get(name)
    arm, c = e.arm.chain(), e.chain()
    np.testing.assert_allclose(c.w[:-2], arm.w, atol=1e-12)
    np.testing.assert_allclose(c.p[:-2], arm.p, atol=1e-12)
    a = arm.M[:3, :3] @ robots.outward_last_axis(arm)  # the mount axis in the base frame
    assert abs(np.dot(a, arm.w[-1])) == pytest.approx(1, abs=1e-12)
    mount = arm.M[:3, 3] + 0.04 * a
    np.testing.assert_allclose(c.p[-2], mount, atol=1e-12)
    np.testing.assert_allclose(c.p[-1], mount + 0.034 * a, atol=1e-12)
    np.testing.assert_allclose(c.M[:3, 3], mount + (0.034 + 0.095) * a, atol=1e-12)
    assert abs(np.dot(c.w[-2], a)) < 1e-12 and abs(np.dot(c.w[-1], a)) < 1e-12 and abs(np.dot(c.w[-1], c.w[-2])) < 1e-12


@pytest.mark.skipif(not HAVE_MANIFEST, reason="../shared/robots is not present")
@pytest.mark.parametrize("arm_name", ["kuka_kr6r900sixx", "halodi_eve_r3_right_arm"])
def test_composite_builder_reproduces_the_manifest_wrist2(arm_name):
    """wrist2_urdf on a manifest arm gives the manifest's own *_wrist2 robot (same chain to 1e-8)."""
    arm, ref = robots.get(arm_name), robots.get(arm_name + "_wrist2").chain()
    with open(arm.urdf) as fh:
        text = robots.wrist2_urdf(fh.read(), arm.tip, robots.outward_last_axis(arm.chain()))
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "composite.urdf")
        with open(path, "w") as f:
            f.write(text)
        mine = chain_from_urdf(path, "wrist2_tip", arm.base)
    for key in ("w", "p", "lower", "upper", "M"):
        np.testing.assert_allclose(getattr(mine, key), getattr(ref, key), rtol=0, atol=1e-8)


def test_get_unknown_robot_lists_close_names():
    """get() of an unknown name raises UnknownRobot (a MorphikError and KeyError) listing close names."""
    with pytest.raises(robots.UnknownRobot, match="'pandaa'.*panda") as exc:
        robots.get("pandaa")
    assert isinstance(exc.value, KeyError) and isinstance(exc.value, MorphikError)


def test_pinocchio_model_is_a_fresh_copy():
    """pinocchio_model() returns an independent full model each call (editing one leaves the entry intact)."""
    e = robots.get("panda")
    m1, m2 = e.pinocchio_model(), e.pinocchio_model()
    assert m1 is not m2 and m1.nq == m2.nq == 9
    m1.upperPositionLimit[:] = 0
    assert e.pinocchio_model().upperPositionLimit[0] > 0


def test_example_robot_data_located(monkeypatch):
    """example-robot-data is found (env override first); with nowhere to look, RobotDataNotFound names the env var."""
    root = robots.example_robot_data_dir()
    assert (root / "panda_description").is_dir()
    robots.example_robot_data_dir.cache_clear()
    try:
        monkeypatch.setenv(robots.ERD_ENV, str(root))
        assert robots.example_robot_data_dir() == root
        robots.example_robot_data_dir.cache_clear()
        monkeypatch.setattr(robots, "_candidate_roots", lambda: iter([root / "nowhere"]))
        with pytest.raises(robots.RobotDataNotFound, match=robots.ERD_ENV):
            robots.example_robot_data_dir()
    finally:
        robots.example_robot_data_dir.cache_clear()


def test_catalogue_without_the_shared_manifest(monkeypatch):
    """Without ../shared/robots the catalogue still builds, from example-robot-data and the composites alone."""
    monkeypatch.setattr(robots, "manifest_path", lambda: None)
    robots._all.cache_clear()
    try:
        cat = robots.catalogue()
        assert cat and all(e.source in ("example-robot-data", "composite", "robot_descriptions") for e in cat)
        assert {e.dof for e in cat} == {6, 7, 8, 9}
    finally:
        robots._all.cache_clear()


def test_composite_urdf_is_cached_by_content(monkeypatch, tmp_path):
    """Composite URDFs go to $MORPHIK_CACHE_DIR/robots under a content hash and load with plain Pinocchio."""
    monkeypatch.setenv(robots.CACHE_ENV, str(tmp_path))
    arm = robots.get("unitree_z1_wrist2").arm
    e = robots.RobotEntry("z1_test_wrist2", 8, "composite", arm.base, "wrist2_tip", arm=arm)
    path = e.urdf
    assert path.startswith(str(tmp_path / "robots")) and os.path.isfile(path)
    assert pin.buildModelFromUrdf(path).existFrame("wrist2_tip")
    e2 = robots.RobotEntry("z1_test_wrist2", 8, "composite", arm.base, "wrist2_tip", arm=arm)
    assert e2.urdf == path


def test_variants_point_at_entries_of_the_same_geometry():
    """Each variant names an entry with the same screw axes and tool pose; distinct=True leaves the variants out."""
    for e in CATALOGUE:
        if e.variant_of:
            a, b = e.chain(), robots.get(e.variant_of).chain()
            assert a.n == b.n
            for key in ("w", "p", "M"):
                np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=0, atol=1e-9)
    distinct = robots.catalogue(distinct=True)
    assert distinct and not any(e.variant_of for e in distinct)
    assert len(distinct) < len(CATALOGUE)


def test_chain_pickles():
    """Catalogue chains (with their Pinocchio q map) survive pickling, for worker processes."""
    import pickle

    c = robots.get("pr2_left_arm").chain()
    c2 = pickle.loads(pickle.dumps(c))
    th = c.random_q(3, np.random.default_rng(0))
    np.testing.assert_array_equal(c2.fk(th), c.fk(th))
    np.testing.assert_array_equal(c2.to_pinocchio_q(th), c.to_pinocchio_q(th))


def test_robot_descriptions_offline_is_skipped_with_a_notice(monkeypatch, tmp_path, caplog):
    """With robot_descriptions installed but its repositories not cached, no module is imported (no download) and one notice is logged."""
    import importlib
    import logging
    import sys

    pkg = tmp_path / "site" / "robot_descriptions"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "_repositories.py").write_text(
        "class _R:\n    cache_path = 'fake_repo'\nREPOSITORIES = {'fake': _R()}\n")
    (pkg / "iiwa14_description.py").write_text(
        "raise RuntimeError('would download')\nREPOSITORY_PATH = _clone_to_cache(\n    \"fake\")\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    monkeypatch.setenv("ROBOT_DESCRIPTIONS_CACHE", str(tmp_path / "empty_cache"))
    for mod in [m for m in sys.modules if m.startswith("robot_descriptions")]:
        monkeypatch.delitem(sys.modules, mod)
    importlib.invalidate_caches()
    try:
        with caplog.at_level(logging.INFO, logger="morphik.robots.real"):
            assert robots._rd_entries() == []
    finally:  # forget the fake package
        for mod in [m for m in sys.modules if m.startswith("robot_descriptions")]:
            del sys.modules[mod]
    notices = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(notices) == 1 and "not cached" in notices[0].getMessage()
    assert "robot_descriptions.iiwa14_description" not in sys.modules


def test_written_manifest_loads_as_the_checks_read_it(tmp_path):
    """`write_manifest` (`morphik robots-manifest`): absolute URDF paths whose base -> tip chains have the stated
    DoF, read the way the acceptance checks read a manifest (urdf joined to the manifest's folder)."""
    import json

    from morphik.cli import main as cli_main

    out = tmp_path / "m" / "manifest.json"
    assert cli_main(["robots-manifest", str(out), "--dofs", "6", "7"]) == 0
    rows = json.loads(out.read_text())
    distinct = robots.catalogue((6, 7), sources=("example-robot-data",), distinct=True)
    assert [r["name"] for r in rows] == [e.name for e in distinct] and len(rows) >= 10
    for r in rows[::4]:
        urdf = os.path.join(str(out.parent), r["urdf"])
        assert os.path.isabs(r["urdf"]) and os.path.isfile(urdf)
        chain = chain_from_urdf(urdf, tip=r["tip"], base=r["base"])
        assert chain.n == r["dof"]
