"""Fine-tuning one robot: it learns, it saves and reloads exactly, and the cache keys on the robot itself."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from morphik.learn import finetune
from morphik.robots import real as robots
from morphik.learn.checkpoint import load_checkpoint
from morphik.learn.model import ModelConfig, MorphIK
from morphik.solve.solver import Solver, SolverOptions


@pytest.fixture(scope="module")
def ur5():
    return robots.get("ur5")


def tiny_net():
    torch.manual_seed(0)
    return MorphIK(ModelConfig.tiny())


def raw_error(solver, T):
    r = solver.solve(T, samples=16, polish_steps=0)
    return float(np.mean(r.position_error)) / solver.chain.reach


def pretrained():
    """The shipped checkpoint (the real use case); one that does not load fails the test, no stand-in."""
    net = load_checkpoint()
    assert (net.metadata.get("progress") or {}).get("step", 0) > 0, "the shipped checkpoint holds no training"
    return net


def test_finetuning_lowers_raw_error(ur5):
    """100 fine-tuning steps lower the raw best-of-16 error of the pretrained model on that robot (same targets,
    same sampling seed) by at least 20%."""
    s = Solver(ur5.pinocchio_model(), ur5.tip, base=ur5.base, checkpoint=pretrained(), options=SolverOptions(seed=0))
    T = s.chain.fk(s.chain.random_q(64, np.random.default_rng(0)))
    before = raw_error(s, T)
    info = s.finetune(steps=100, batch_size=128, lr=3e-4, progress=False)
    after = raw_error(s, T)
    assert info["finetune_steps"] == 100
    assert after < 0.8 * before, (before, after)


def test_saved_finetuned_checkpoint_reloads_identically(ur5, tmp_path):
    """A saved fine-tuned checkpoint loads into a new Solver with bit-identical outputs."""
    opts = SolverOptions(seed=3)
    s = Solver(ur5.pinocchio_model(), ur5.tip, base=ur5.base, checkpoint=tiny_net(), options=opts)
    path = tmp_path / "ft.pt"
    s.finetune(steps=5, batch_size=32, progress=False, save=path)
    s2 = Solver(ur5.pinocchio_model(), ur5.tip, base=ur5.base, checkpoint=str(path), options=opts)
    T = s.chain.fk(s.chain.random_q(8, np.random.default_rng(1)))
    assert np.array_equal(s.solve(T, polish_steps=0).q, s2.solve(T, polish_steps=0).q)


def remounted_urdf(path, tmp_path):
    """The same robot under a new root link, mounted through a rigid transform (another base frame)."""
    tree = ET.parse(path)
    root = tree.getroot()
    children = {j.find("child").get("link") for j in root.findall("joint")}
    old_root = next(link.get("name") for link in root.findall("link") if link.get("name") not in children)
    root.append(ET.Element("link", name="mount_world"))
    j = ET.SubElement(root, "joint", name="mount_fixed", type="fixed")
    ET.SubElement(j, "parent", link="mount_world")
    ET.SubElement(j, "child", link=old_root)
    ET.SubElement(j, "origin", xyz="0.3 -0.2 0.5", rpy="0.4 -1.1 2.0")
    out = tmp_path / "remounted.urdf"
    tree.write(out)
    return str(out)


def test_adapt_cache_hit_in_another_base_frame_and_miss_for_another_robot(ur5, tmp_path, monkeypatch):
    """adapt=True caches by canonical fingerprint: hit for the robot remounted elsewhere, miss for another robot."""
    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(finetune, "ADAPT_STEPS", 3)
    net = tiny_net()
    first = Solver(ur5.pinocchio_model(), ur5.tip, base=ur5.base, checkpoint=net, adapt=True)
    assert first.adapt_cache_hit is False
    moved = Solver(remounted_urdf(ur5.urdf, tmp_path), ur5.tip, checkpoint=net, adapt=True)
    assert moved.adapt_cache_hit is True
    panda = robots.get("panda")
    other = Solver(panda.pinocchio_model(), panda.tip, base=panda.base, checkpoint=net, adapt=True)
    assert other.adapt_cache_hit is False


def _params(net):
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


def test_finetune_network_returns_a_new_network(ur5):
    """finetune_network takes a network and a packed chain, leaves the input alone and returns trained weights."""
    net = tiny_net()
    before = _params(net).clone()
    packed = ur5.chain().canonical().chain
    from morphik.robot.chain import pack

    out, summary = finetune.finetune_network(net, pack([packed]), steps=4, batch_size=16, progress=False)
    assert torch.equal(_params(net), before) and out is not net and not out.training
    assert not torch.equal(_params(out), before)
    assert summary["finetune_steps"] == 4 and np.isfinite(summary["final_loss"]) and summary["seconds"] > 0
    with pytest.raises(ValueError, match="one packed chain"):
        finetune.finetune_network(net, pack([packed, packed]), steps=1, progress=False)


def test_adapted_network_caches_by_fingerprint_and_base(ur5, tmp_path, monkeypatch):
    """adapted_network: a miss fine-tunes and writes <cache>/finetuned/<fingerprint>-<base tag>.pt, the next call
    loads it bit-identically; another base network misses; a damaged entry is fine-tuned again."""
    from morphik.robot.chain import pack

    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(finetune, "ADAPT_STEPS", 2)
    canon = ur5.chain().canonical()
    packed, fp = pack([canon.chain]), canon.fingerprint()
    net = tiny_net()
    first, hit = finetune.adapted_network(net, packed, fp, progress=False)
    path = finetune.cache_path(fp, net)
    assert not hit and path.parent == tmp_path / "finetuned" and path.name.startswith(fp)
    again, hit = finetune.adapted_network(net, packed, fp, progress=False)
    assert hit and torch.equal(_params(again), _params(first))
    other = MorphIK(ModelConfig.tiny())  # another base: other tag, a miss
    assert finetune.base_tag(other) != finetune.base_tag(net)
    assert finetune.adapted_network(other, packed, fp, progress=False)[1] is False
    path.write_bytes(b"not a checkpoint")
    _, hit = finetune.adapted_network(net, packed, fp, progress=False)
    assert not hit and load_checkpoint(path) is not None


def test_solver_budget_is_one_constant(ur5, tmp_path, monkeypatch):
    """Solver.finetune() and adapt=True spend the same budget, read from one constant per network kind at call
    time (flow: ADAPT_STEPS x ADAPT_BATCH_SIZE; one-step: ADAPT_STEPS_ONE_STEP x ADAPT_BATCH_SIZE_ONE_STEP)."""
    from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK

    flow, one = tiny_net(), OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    assert finetune.adapt_steps(flow) == finetune.ADAPT_STEPS
    assert finetune.adapt_steps(one) == finetune.ADAPT_STEPS_ONE_STEP
    assert finetune.adapt_batch_size(one) == finetune.ADAPT_BATCH_SIZE_ONE_STEP
    monkeypatch.setattr(finetune, "ADAPT_STEPS_ONE_STEP", 2)
    monkeypatch.setattr(finetune, "ADAPT_BATCH_SIZE_ONE_STEP", 8)
    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path))
    seen = []
    real = finetune.FineTuner.run

    def spy(self, steps, progress=True):
        seen.append((steps, self.batch_size))
        return real(self, steps, progress=False)

    monkeypatch.setattr(finetune.FineTuner, "run", spy)
    s = Solver(ur5.pinocchio_model(), tip=ur5.tip, base=ur5.base, checkpoint=one)
    assert s.finetune(progress=False)["finetune_steps"] == 2
    Solver(ur5.pinocchio_model(), tip=ur5.tip, base=ur5.base, checkpoint=one, adapt=True)
    assert seen == [(2, 8), (2, 8)]



def tiny_one_step():
    from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK

    torch.manual_seed(0)
    return OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))


def test_anchor_weights_reach_the_one_step_objective(ur5):
    """`anchor=` sets the anchored objective's weights: with both terms weighted 0 the gradient is 0 and the
    weights do not move (no weight decay), while the default weights and another w_ori each move them, apart."""
    from morphik.robot.chain import pack

    packed = pack([ur5.chain().canonical().chain])
    net = tiny_one_step()
    start = _params(net).clone()
    run = lambda anchor: _params(finetune.finetune_network(net, packed, steps=3, batch_size=16, progress=False,  # noqa: E731
                                                           anchor=anchor)[0])
    assert torch.equal(run({"lambda_anchor": 0, "lambda_fk": 0}), start)
    default, more_ori = run(None), run(finetune.anchor_config({"w_ori": 4.0}))
    assert not torch.equal(default, start) and not torch.equal(more_ori, default)
    assert torch.equal(run(finetune.anchor_config()), default)  # the default is AnchorConfig()


def test_anchor_weights_are_checked(ur5):
    """An unknown weight, a wrong type, and anchor weights for a flow network are errors that say why."""
    from morphik.errors import InvalidArgument
    from morphik.robot.chain import pack

    packed = pack([ur5.chain().canonical().chain])
    with pytest.raises(InvalidArgument, match="unknown anchor weight.*wori"):
        finetune.anchor_config({"wori": 2.0})
    with pytest.raises(InvalidArgument, match="AnchorConfig or a mapping"):
        finetune.anchor_config(2.0)
    with pytest.raises(InvalidArgument, match="one-step network"):
        finetune.finetune_network(tiny_net(), packed, steps=1, progress=False, anchor={"w_ori": 2.0})
