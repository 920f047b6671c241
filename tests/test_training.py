"""Loss, training loop, resume and DDP (morphik.learn.training)."""
import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from morphik.learn import kinematics
from morphik.learn.model import ModelConfig, MorphIK
from morphik.learn.training import (LossConfig, OnlineData, TrainConfig, flow_matching_loss, time_gate, toy_chains,
                              train)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Single-threaded torch: small ops gain nothing from 2 threads and collapse when the CPU is shared."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _pool():
    return toy_chains(6, seed=7)


def _cfg(tmp, **kw):
    base = dict(preset="tiny", run_dir=str(tmp), export_path=None, steps=12, targets_per_step=16, draws=2,
                warmup_steps=0, lr_constant_frac=1.0, curriculum=[[3, 6], [0, 0]], curriculum_unit="steps",
                eval_every_steps=0, eval_every_minutes=1e9, eval_robots=4, eval_targets=2, log_every=2,
                ckpt_every_minutes=1e9, export_every_minutes=1e9, progress=False, bf16=False)
    base.update(kw)
    return TrainConfig(**base)


class ExactField(torch.nn.Module):
    """Returns the exact conditional velocity x_1 - x_0 (it knows x_0 and the targets' theta)."""

    def __init__(self, chains, theta, x_0, scale=1.0):
        super().__init__()
        self.v = (chains.to_x(theta)[:, None, :] - x_0 * chains.mask[:, None, :]) * scale

    def forward(self, chains, targets, x_t, t):
        return self.v


@pytest.fixture(scope="module")
def batch():
    data = OnlineData(_pool())
    return data.batch(32, torch.Generator().manual_seed(0))


def test_loss_vanishes_for_exact_velocity(batch):
    """Flow-matching and FK losses are zero for the exact velocity field."""
    ch, T, theta = batch
    g = torch.Generator().manual_seed(1)
    x_0, t = torch.randn(32, 3, 9, generator=g), torch.rand(32, 3, generator=g)
    loss, parts = flow_matching_loss(ExactField(ch, theta, x_0), ch, T, theta, LossConfig(), draws=3, x_0=x_0, t=t)
    assert parts["fm"] < 1e-10 and float(loss) < 1e-6 and parts["pos"] < 1e-6


def test_time_gate():
    """gamma(t) is t^2 from t = 1/2 on and 0 before; early times carry no FK loss."""
    t = torch.tensor([0.0, 0.3, 0.49, 0.5, 0.8, 1.0])
    assert torch.allclose(time_gate(t), torch.tensor([0, 0, 0, 0.25, 0.64, 1.0]))


def test_fk_term_gated_off_before_half(batch):
    """With all t < 1/2, the loss of a wrong field equals lambda_fm times its flow-matching MSE."""
    ch, T, theta = batch
    g = torch.Generator().manual_seed(2)
    x_0, t = torch.randn(32, 2, 9, generator=g), 0.49 * torch.rand(32, 2, generator=g)
    cfg = LossConfig(lambda_fm=2.0)
    loss, parts = flow_matching_loss(ExactField(ch, theta, x_0, scale=0.5), ch, T, theta, cfg, draws=2, x_0=x_0, t=t)
    assert parts["fm"] > 0.01 and abs(float(loss) - 2.0 * parts["fm"]) < 1e-6
    t2 = t + 0.5
    loss2, parts2 = flow_matching_loss(ExactField(ch, theta, x_0, scale=0.5), ch, T, theta, cfg, draws=2, x_0=x_0, t=t2)
    assert float(loss2) > 2.0 * parts2["fm"] + 1e-4


def test_training_data_within_limits_and_consistent(batch):
    """Online samples are within limits and their targets are the FK of theta."""
    ch, T, theta = batch
    assert bool(((theta >= ch.lower - 1e-6) & (theta <= ch.upper + 1e-6)).all())
    assert torch.allclose(kinematics.fk(ch.w, ch.p, ch.M, theta), T)


def _collisions(pool, idx, theta):
    from morphik import _core

    col, _ = _core.self_collision_packed(pool.w[idx], pool.p[idx], pool.M[idx], pool.dof[idx], theta, pool.radii[idx], 0.0)
    return np.asarray(col, dtype=bool)


def test_collision_filter_leaves_no_collisions():
    """Unfiltered uniform configurations of the toy robots collide about 13% of the time; after the filter none do."""
    P = _pool()
    idx = torch.randint(len(P), (2000,), generator=torch.Generator().manual_seed(3))
    raw = OnlineData(P, collision_filter=False).sample_q(idx, torch.Generator().manual_seed(4))
    filtered = OnlineData(P).sample_q(idx, torch.Generator().manual_seed(4))
    assert 0.08 < _collisions(P, idx.numpy(), raw).mean() < 0.2
    assert not _collisions(P, idx.numpy(), filtered).any()
    assert np.array_equal(raw[~_collisions(P, idx.numpy(), raw)], filtered[~_collisions(P, idx.numpy(), raw)])


def test_collision_filter_gives_up_on_a_robot_that_always_collides(caplog):
    """A robot folded onto itself collides in every configuration: the filter stops after RESAMPLE_ROUNDS redraws,
    keeps the samples, counts them and logs a warning (it used to loop, or pass them on silently)."""
    from morphik.robot.chain import Chain, pack
    from morphik.learn.training.data import RESAMPLE_ROUNDS

    tool = np.eye(4)
    tool[:3, 3] = [0.5, 0.02, 0.0]
    points = [[0, 0, 0], [1, 0, 0], [1, 0.5, 0], [0.5, 0.5, 0], [0.4, 0.5, 0], [0.3, 0.5, 0]]
    chain = Chain(np.array([[0.0, 0.0, 1.0]] * 6), np.array(points, float), -1e-3 * np.ones(6), 1e-3 * np.ones(6),
                  tool, radii=np.full(6, 0.05))
    data = OnlineData(pack([chain]))
    with caplog.at_level("WARNING", logger="morphik.learn.training"):
        theta = data.sample_q(torch.zeros(5, dtype=torch.long), torch.Generator().manual_seed(0))
    assert theta.shape == (5, 9) and data.kept_colliding == 5
    assert f"still collide after {RESAMPLE_ROUNDS} redraws" in caplog.text


def _params(model):
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()])


def test_resume_continues_the_same_run(tmp_path):
    """Training 12 steps equals training 6, checkpointing, and resuming to 12 (params, EMA, curriculum)."""
    a = train(_cfg(tmp_path / "a"), model_cfg=ModelConfig.tiny(), train_pool=_pool, eval_pool=_pool)
    b1 = train(_cfg(tmp_path / "b", steps=6), model_cfg=ModelConfig.tiny(), train_pool=_pool, eval_pool=_pool)
    assert b1["progress"]["stage"] == 1 and os.path.exists(tmp_path / "b" / "last.pt")
    b = train(_cfg(tmp_path / "b"), resume=True, train_pool=_pool, eval_pool=_pool)
    keys = ("step", "samples", "stage", "stage_start_step")
    assert b["progress"]["step"] == 12 and all(a["progress"][k] == b["progress"][k] for k in keys)
    assert torch.equal(_params(a["model"]), _params(b["model"]))
    assert torch.equal(_params(a["ema"]), _params(b["ema"]))
    rec = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert any(r["kind"] == "stage" for r in rec) and any(r["kind"] == "eval" for r in rec)


def _ddp_worker(rank, world, port, tmp):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    out = train(_cfg(tmp, steps=6, threads=1), model_cfg=ModelConfig.tiny(), train_pool=_pool, eval_pool=_pool,
                device="cpu")
    torch.save({"model": _params(out["model"]), "ema": _params(out["ema"])}, os.path.join(tmp, f"rank{rank}.pt"))
    torch.distributed.destroy_process_group()


def test_ddp_two_processes_keep_params_identical(tmp_path):
    """A 2-process gloo DDP run ends with identical parameters (and EMA) on both ranks, and they moved."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(2, port, str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert torch.equal(r0["model"], r1["model"]) and torch.equal(r0["ema"], r1["ema"])
    torch.manual_seed(0)
    assert not torch.equal(r0["model"], _params(MorphIK(ModelConfig.tiny())))


def test_tiny_model_learns_one_robot(tmp_path):
    """A tiny model trained briefly on one robot beats random best-of-16 seeds on that robot by 2x (position)."""
    one = toy_chains(1, dofs=(6,), seed=11)
    cfg = _cfg(tmp_path, steps=250, targets_per_step=128, draws=4, lr=2e-3, warmup_steps=20, curriculum=[[0, 0]],
               eval_robots=1, eval_targets=64, log_every=50)
    out = train(cfg, model_cfg=ModelConfig.tiny(), train_pool=lambda: one, eval_pool=lambda: one)
    m = out["metrics"]
    assert m["pos_median"] < 0.5 * m["rand_pos_median"], m


def test_init_from_export_fresh_optimiser(tmp_path):
    """--init-from starts from an export's EMA weights and progress with a fresh optimiser, and trains on."""
    from morphik.learn import checkpoint
    a = train(_cfg(tmp_path / "a", steps=4, export_path=str(tmp_path / "m.pt")), model_cfg=ModelConfig.tiny(),
              train_pool=_pool, eval_pool=_pool)
    exported = checkpoint.load_checkpoint(tmp_path / "m.pt")
    assert torch.equal(_params(exported), _params(a["ema"]).half().float())
    b = train(_cfg(tmp_path / "b", steps=8), init_from=str(tmp_path / "m.pt"), train_pool=_pool, eval_pool=_pool)
    assert b["progress"]["step"] == 8 and not torch.equal(_params(b["model"]), _params(exported))


def test_optimizer_groups_decay_matrices_only():
    """The model's AdamW decays weight matrices (dim >= 2) only; overrides reach the optimiser."""
    from morphik.learn.training import configure_optimizer

    model = MorphIK(ModelConfig.tiny())
    opt = configure_optimizer(model, lr=1e-3, weight_decay=0.05, betas=(0.8, 0.9))
    decay, other = opt.param_groups
    assert decay["weight_decay"] == 0.05 and other["weight_decay"] == 0.0
    assert all(p.dim() >= 2 for p in decay["params"]) and all(p.dim() < 2 for p in other["params"])
    assert len(decay["params"]) + len(other["params"]) == len(list(model.parameters()))
    assert decay["lr"] == 1e-3 and decay["betas"] == (0.8, 0.9)


def test_finetuning_runs_the_training_step(monkeypatch, tmp_path):
    """Fine-tuning calls the same TrainStep as training, with its own AdamW settings (no decay, betas 0.9/0.999)."""
    from morphik.learn import finetune
    from morphik.learn.training import step as step_mod

    calls = []
    real = step_mod.TrainStep.__call__

    def counted(self, *a, **k):
        calls.append(self)
        return real(self, *a, **k)

    monkeypatch.setattr(step_mod.TrainStep, "__call__", counted)
    torch.manual_seed(0)
    net = MorphIK(ModelConfig.tiny())
    out, summary = finetune.finetune_network(net, toy_chains(1, dofs=(7,), seed=2), steps=3, batch_size=8,
                                             progress=False)
    assert len(calls) == 3 and summary["finetune_steps"] == 3
    group = calls[0].opt.param_groups[0]
    assert group["weight_decay"] == 0.0 and group["betas"] == (0.9, 0.999) and group["lr"] == finetune.ADAPT_LR
    train(_cfg(tmp_path, steps=2), model_cfg=ModelConfig.tiny(), train_pool=_pool, eval_pool=_pool)
    assert len(calls) == 3 + 2 and calls[-1].opt.param_groups[0]["betas"] == (0.9, 0.99)

