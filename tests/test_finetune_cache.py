"""The fine-tune cache keys on the robot itself: near-identical robots miss it, the same robot in another
mounting and joint convention hits it.

Variants of Panda's URDF: one link 1 mm longer, one joint limit 10 mrad or 1 mrad tighter (each a different
robot: it must get its own adapted weights), and the same arm under a new root link with a rotated, offset
mount and every joint axis reversed (limits mirrored): the same robot, so the cached weights apply, and they
give the same seeds, mapped to the mirrored angles."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from morphik import Solver
from morphik.learn import finetune
from morphik.robots import real as robots
from morphik.learn.model import ModelConfig, MorphIK

ARM = [f"panda_joint{i}" for i in range(1, 8)]


def tiny_net():
    torch.manual_seed(0)
    return MorphIK(ModelConfig.tiny())


def variant(tmp_path, name, edit):
    """Panda's URDF with `edit(root)` applied, written as tmp_path/<name>.urdf."""
    tree = ET.parse(robots.get("panda").urdf)
    edit(tree.getroot())
    out = tmp_path / f"{name}.urdf"
    tree.write(out)
    return str(out)


def joint(root, name):
    return next(j for j in root.findall("joint") if j.get("name") == name)


def longer_link(root):
    """panda_joint3 sits 1 mm further along the upper arm (0.316 -> 0.317 m)."""
    o = joint(root, "panda_joint3").find("origin")
    assert o.get("xyz") == "0 -0.316 0"
    o.set("xyz", "0 -0.317 0")


def tighter_limit(by):
    def edit(root):
        lim = joint(root, "panda_joint6").find("limit")
        lim.set("upper", repr(float(lim.get("upper")) - by))
    return edit


def remounted_reversed(root):
    """A new root link and a rotated, offset fixed mount; every arm joint's axis reversed, limits mirrored."""
    children = {j.find("child").get("link") for j in root.findall("joint")}
    old_root = next(link.get("name") for link in root.findall("link") if link.get("name") not in children)
    root.append(ET.Element("link", name="mount_world"))
    j = ET.SubElement(root, "joint", name="mount_fixed", type="fixed")
    ET.SubElement(j, "parent", link="mount_world")
    ET.SubElement(j, "child", link=old_root)
    ET.SubElement(j, "origin", xyz="0.3 -0.2 0.5", rpy="0.4 -1.1 2.0")
    for name in ARM:
        jt = joint(root, name)
        ax = jt.find("axis")
        ax.set("xyz", " ".join(repr(-float(v) + 0.0) for v in ax.get("xyz").split()))
        lim = jt.find("limit")
        lo, hi = float(lim.get("lower")), float(lim.get("upper"))
        lim.set("lower", repr(-hi))
        lim.set("upper", repr(-lo))


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(finetune, "ADAPT_STEPS", 1)
    return tmp_path


def test_near_identical_robots_miss_the_cache_and_the_same_robot_remounted_hits_it(cache):
    """Panda adapted once; a 1 mm longer link and a joint limit 10 mrad or 1 mrad tighter each miss (and get
    their own entry); Panda under a rotated mount with every axis reversed hits, and the cached weights give
    the same raw seeds in the mirrored convention (q' = -q, to 1e-12)."""
    e, net = robots.get("panda"), tiny_net()

    def adapted(urdf):
        return Solver(urdf, tip=e.tip, checkpoint=net, adapt=True)

    first = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=net, adapt=True)
    assert first.adapt_cache_hit is False
    for name, edit in (("longer", longer_link), ("limit10", tighter_limit(0.01)), ("limit1", tighter_limit(0.001))):
        s = adapted(variant(cache, name, edit))
        assert s.adapt_cache_hit is False, f"{name}: a different robot hit the cache"
        assert s.canonical.fingerprint() != first.canonical.fingerprint()
    assert len(list((cache / "cache" / "finetuned").glob("*.pt"))) == 4
    mirrored = adapted(variant(cache, "mirrored", remounted_reversed))
    assert mirrored.adapt_cache_hit is True
    assert torch.equal(torch.cat([p.reshape(-1) for p in mirrored.net.parameters()]),
                       torch.cat([p.reshape(-1) for p in first.net.parameters()]))
    # the same robot: the same targets (moved into the new base) give the same seeds, in the reversed convention
    q = first.chain.random_q(6, np.random.default_rng(0))
    T = first.chain.fk(q)
    Tm = mirrored.chain.fk(-q)
    a = first.solve(T, polish_steps=0, seed=1).joint_angles
    b = mirrored.solve(Tm, polish_steps=0, seed=1).joint_angles
    np.testing.assert_allclose(b, -a, rtol=0, atol=1e-9)
