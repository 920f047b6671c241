"""The one-step student's refinement stage (`OneStepIK.refine`): its input is the tool's error under the core's
forward kinematics, growing it onto an export changes no output, it trains, and a Solver runs it in torch."""
import numpy as np
import pinocchio as pin
import pytest
import torch

from morphik.errors import InvalidArgument
from morphik.learn.checkpoint import build_checkpoint, load_checkpoint
from morphik.learn.onestep import ONESTEP_PRESETS, REFINE_FEATURES, OneStepConfig, OneStepIK, tool_error_features
from morphik.learn.tokens import chain_tensors
from morphik.learn.training import toy_chains
from morphik.learn.widen import refine_export
from morphik.robot.chain import pack


def _net(seed=0, **extra):
    torch.manual_seed(seed)
    net = OneStepIK(OneStepConfig(**{**ONESTEP_PRESETS["tiny"], **extra}))
    with torch.no_grad():  # every parameter non-zero: the zero-initialised AdaLN would hide the head
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.2)
    return net.eval()


def _chain_and_targets(n_targets=6, dof=7, seed=1):
    chain = toy_chains(1, dofs=(dof,), seed=seed).chain(0)
    rng = np.random.default_rng(seed)
    T = torch.as_tensor(chain.fk(chain.random_q(n_targets, rng)), dtype=torch.float32)
    ch = chain_tensors(pack([chain]), dtype=torch.float32).index(torch.zeros(n_targets, dtype=torch.long))
    return chain, ch, T


def test_tool_error_features_are_the_tool_error_under_the_core_fk_and_vanish_at_a_solution():
    chain, ch, _ = _chain_and_targets()
    rng = np.random.default_rng(3)
    q_target, q_draw = chain.random_q(6, rng), chain.random_q(6 * 4, rng).reshape(6, 4, -1)
    T = torch.as_tensor(chain.fk(q_target), dtype=torch.float32)
    x = ch.to_x(torch.as_tensor(np.pad(q_draw, ((0, 0), (0, 0), (0, 9 - chain.n))), dtype=torch.float32))
    f = tool_error_features(ch, x, T).double().numpy()
    assert f.shape == (6, 4, REFINE_FEATURES)
    Td = chain.fk(q_draw.reshape(-1, chain.n)).reshape(6, 4, 4, 4)   # the oracle: the core's FK, in float64
    Tt = chain.fk(q_target)
    for b in range(6):
        for s in range(4):
            R, p = Td[b, s, :3, :3], Td[b, s, :3, 3]
            np.testing.assert_allclose(f[b, s, 9:18], (R.T @ Tt[b, :3, :3] - np.eye(3)).ravel(), atol=2e-5)
            np.testing.assert_allclose(f[b, s, 18:], R.T @ (Tt[b, :3, 3] - p), atol=2e-5)
    np.testing.assert_allclose(f[..., :9], x.numpy(), atol=0)
    x_exact = ch.to_x(torch.as_tensor(np.pad(q_target, ((0, 0), (0, 9 - chain.n))), dtype=torch.float32))[:, None]
    assert np.abs(tool_error_features(ch, x_exact, T)[..., 9:].numpy()).max() < 2e-5


def test_a_grown_refinement_stage_changes_no_output_then_trains(tmp_path):
    net = _net()
    src = tmp_path / "net.pt"
    torch.save(build_checkpoint(net.config_dict(), {k: v.half() for k, v in net.state_dict().items()}), src)
    out = refine_export(src, tmp_path / "refined.pt", width=16, blocks=2)
    assert out["refine_width"] == 16 and out["refine_blocks"] == 2
    orig, grown = load_checkpoint(src), load_checkpoint(tmp_path / "refined.pt")
    assert grown.config.refine_width == 16 and grown.refine_in.weight.shape == (16, REFINE_FEATURES)
    _, ch, T = _chain_and_targets()
    z = torch.randn(6, 5, 9)
    with torch.no_grad():
        a, b = orig(ch, T, z), grown(ch, T, z)
    assert (a - z).abs().max() > 0.1                    # the head does something
    assert torch.equal(a, b)                            # the new stage starts as the identity
    grown.train()                                        # its output layer gets a gradient; one step moves it
    opt = torch.optim.SGD(grown.parameters(), lr=1e-2)
    loss = grown(ch, T, z).pow(2).sum()
    loss.backward()
    assert grown.refine_out.weight.grad.abs().max() > 0
    opt.step()
    with torch.no_grad():
        assert (grown(ch, T, z) - b).abs().max() > 1e-4
    with pytest.raises(InvalidArgument):
        refine_export(tmp_path / "refined.pt", tmp_path / "twice.pt")


def _train_refinement(features_on: bool, steps: int = 100) -> tuple[float, float]:
    """FK error of a tiny network's output before and after `steps` Adam steps on its refinement stage alone (the
    first stage and its modulation frozen), with the tool-error features on or zeroed."""
    import morphik.learn.onestep as onestep
    from morphik.learn.kinematics import fk, pose_error

    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**{**ONESTEP_PRESETS["tiny"], "refine_width": 32, "refine_blocks": 1}))
    chain = toy_chains(1, dofs=(6,), seed=4).chain(0)
    q = chain.random_q(64, np.random.default_rng(4))
    T = torch.as_tensor(chain.fk(q), dtype=torch.float32)
    ch = chain_tensors(pack([chain]), dtype=torch.float32).index(torch.zeros(64, dtype=torch.long))
    x_true = ch.to_x(torch.as_tensor(np.pad(q, ((0, 0), (0, 9 - chain.n))), dtype=torch.float32))
    # the first stage starts as x = z: draws 0.15 off a solution in normalised joints, which the stage corrects
    z = (x_true[:, None] + 0.15 * torch.randn(64, 2, 9)) * ch.mask[:, None]
    for p in net.parameters():
        p.requires_grad_(False)
    for m in (net.refine_in, net.refine_out, *net.refine_blocks, net.refine_ada):
        m.requires_grad_(True)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=3e-3)
    real = onestep.tool_error_features

    def features(chains, x, targets):
        f = real(chains, x, targets)
        return f if features_on else torch.cat([f[..., :9], torch.zeros_like(f[..., 9:])], dim=-1)

    def fk_error():
        th = ch.to_theta(net(ch, T, z).clamp(-1, 1))
        rows = lambda t: t[:, None].expand(64, 2, *t.shape[1:]).reshape(128, *t.shape[1:])  # noqa: E731
        pos, ori = pose_error(fk(rows(ch.w), rows(ch.p), rows(ch.M), th.reshape(128, 9)), rows(T))
        return pos.mean() + 0.2 * ori.mean()

    onestep.tool_error_features = features
    try:
        before = float(fk_error().detach())
        for _ in range(steps):
            opt.zero_grad()
            loss = fk_error()
            loss.backward()
            opt.step()
        return before, float(fk_error().detach())
    finally:
        onestep.tool_error_features = real


def test_a_refinement_stage_learns_from_the_tool_error():
    """Real descent on one arm, the refinement stage alone, from draws near solutions: with its tool-error input
    it ends well below where the same stage ends with that input zeroed (which sees the joints alone)."""
    before, with_error = _train_refinement(True)
    before_blind, blind = _train_refinement(False)
    assert before == pytest.approx(before_blind)         # the same start: the stage begins as the identity
    assert with_error < 0.3 * before
    assert with_error < 0.7 * blind


def test_a_refined_network_needs_its_chains_and_targets():
    net = _net(refine_width=16, refine_blocks=1)
    _, ch, T = _chain_and_targets()
    ada, mask = net.encode(ch, T)
    with pytest.raises(InvalidArgument):
        net.head(ada, mask, torch.randn(6, 2, 9))


def test_a_solver_runs_a_refined_network_in_torch(tmp_path):
    """The compiled pass has no refinement stage, so the Solver draws a refined network's seeds in torch: each
    seed is the network's own output for its noise, and solves come out right under Pinocchio's FK."""
    import morphik
    from morphik.robots import real as robots

    net = _net(refine_width=16, refine_blocks=1)
    path = tmp_path / "refined.pt"
    torch.save(build_checkpoint(net.config_dict(), net.state_dict()), path)
    e = robots.get("panda")
    model = e.pinocchio_model()
    s = morphik.Solver(model, tip=e.tip, base=e.base, checkpoint=str(path))
    seeds = s.seed_source
    assert not s._cpp_noise and seeds.fast is None
    Tc = s.to_canonical(np.eye(4)[None].repeat(3, 0) @ np.diag([1, 1, 1, 1.0]))[1]
    Tc[:, :3, 3] = [[0.3, 0.1, 0.4], [0.2, -0.3, 0.5], [0.4, 0.0, 0.2]]
    z = seeds.noise(3, 4, np.random.default_rng(0))
    with torch.no_grad():
        theta = seeds._draw(torch.as_tensor(Tc, dtype=torch.float32), torch.from_numpy(z))
        ch = seeds.tensors.index(torch.zeros(3, dtype=torch.long))
        mine = ch.to_theta(s.net.head(*s.net.encode(ch, torch.as_tensor(Tc, dtype=torch.float32)), torch.from_numpy(z),
                                      ch, torch.as_tensor(Tc, dtype=torch.float32)).clamp(-1, 1))[..., :seeds.n]
    np.testing.assert_allclose(theta, np.clip(mine.numpy(), seeds.lower, seeds.upper), atol=1e-5)
    data = model.createData()
    q = e.chain().to_pinocchio_q(e.chain().random_q(4, np.random.default_rng(2)))
    for qq in q:
        pin.framesForwardKinematics(model, data, qq)
        T = data.oMf[model.getFrameId(e.base)].actInv(data.oMf[model.getFrameId(e.tip)])
        res = s.solve(T)
        assert res.converged.all()
        pin.framesForwardKinematics(model, data, res.q[0])
        got = data.oMf[model.getFrameId(e.base)].actInv(data.oMf[model.getFrameId(e.tip)])
        assert np.linalg.norm(got.translation - T.translation) < 1e-3


def test_distillation_trains_a_grown_refinement_stage(tmp_path):
    """`morphik widen --refine` then `distill --init-from`: the run rebuilds the refined student from the export's
    config, starts from its exact outputs and moves the new stage."""
    from test_distill import TEACHER, _cfg, _pool, _run
    from morphik.commands.widen import main as widen_main

    if not TEACHER.exists():
        pytest.skip("needs the shipped teacher models/morphik-cpu-xs.pt")
    torch.set_num_threads(1)
    pools = _pool(1), _pool(1, start=0)
    exp = tmp_path / "a.pt"
    _run(_cfg(tmp_path / "a", steps=2, export_path=str(exp)), pools)
    assert widen_main([str(exp), str(tmp_path / "r.pt"), "--refine", "16", "--refine-blocks", "1"]) == 0
    grown = load_checkpoint(tmp_path / "r.pt")
    out = _run(_cfg(tmp_path / "b", steps=6, init_from=str(tmp_path / "r.pt"), lr=1e-3), pools)
    net = out["ema"]
    assert net.config.refine_width == 16 and net.config.refine_blocks == 1
    assert grown.refine_out.weight.abs().max() == 0 and net.refine_out.weight.abs().max() > 0


def test_the_refinement_stage_takes_its_own_learning_rate():
    from morphik.learn.training.step import TrainStep, configure_optimizer

    net = _net(refine_width=16, refine_blocks=1)
    opt = configure_optimizer(net, lr=1e-3, weight_decay=0.01, lr_mults={"refine": 10.0})
    seen = {id(p): g for g in opt.param_groups for p in g["params"]}
    assert len(seen) == sum(1 for _ in net.parameters())            # every parameter in exactly one group
    for name, p in net.named_parameters():
        assert seen[id(p)]["lr"] == pytest.approx(1e-2 if name.startswith("refine") else 1e-3), name
    step = TrainStep(net, optimizer=dict(lr=1e-3, lr_mults={"refine": 10.0}))
    step.set_lr(2e-4)
    assert sorted({g["lr"] for g in step.opt.param_groups}) == pytest.approx([2e-4, 2e-3])
    plain = configure_optimizer(_net(), lr=1e-3, weight_decay=0.01, lr_mults={"refine": 10.0})
    assert len(plain.param_groups) == 2                              # no refinement stage: the two usual groups


def test_the_compiled_pass_refuses_a_refinement_stage_rather_than_skip_it():
    """C++ reads the safetensors of any one-step network; one with a refinement stage would lose that stage
    silently, so the loader refuses it (CheckpointError) and a plain network still loads."""
    from morphik import _core
    from morphik.errors import CheckpointError
    from morphik.learn.weights import weights_bytes

    chain = toy_chains(1, dofs=(7,), seed=1).chain(0)
    args = (chain.w, chain.p, chain.lower, chain.upper, chain.M)
    net = _net(refine_width=16, refine_blocks=1)
    with pytest.raises(CheckpointError, match="refinement stage"):
        _core._OneStepForward(weights_bytes(net.state_dict(), net.config_dict(), "F32"), *args)
    plain = _net()
    _core._OneStepForward(weights_bytes(plain.state_dict(), plain.config_dict(), "F32"), *args)
