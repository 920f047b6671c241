"""Distillation of the flow model into the one-step student (`morphik.learn.distill`): it learns on real data, it
continues from a student export and from states written before the device options existed, the device data
path resumes exactly, and the GPU script `scripts/train_gpu.sh` runs end to end on CPU with the tiny preset."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from morphik.robots import zoo
from morphik.robot.chain import PackedChains
from morphik.learn.checkpoint import load_checkpoint, load_state, save_state
from morphik.learn.distill import DistillConfig, distill, distillation_loss
from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK

ROOT = Path(__file__).resolve().parents[1]
TEACHER = ROOT / "models" / "morphik-cpu-xs.pt"
pytestmark = pytest.mark.skipif(not TEACHER.exists(), reason="needs the shipped teacher models/morphik-cpu-xs.pt")


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _pool(per_dof: int, start: int = 200) -> PackedChains:
    """Zoo robots of the train range (indices >= 200 of each class), `per_dof` of each DoF."""
    return PackedChains.concatenate([zoo.generate_packed(d, per_dof, start=start) for d in zoo.DOFS])


@pytest.fixture(scope="module")
def pools():
    return _pool(2), _pool(2, start=0)   # train, held-out


def _cfg(tmp, **kw) -> DistillConfig:
    base = dict(preset="tiny", teacher=str(TEACHER), teacher_steps=4, run_dir=str(tmp), export_path=None, steps=6,
                targets_per_step=16, draws=2, warmup_steps=1, bf16=False, eval_every_steps=10**9, eval_robots=4,
                eval_targets=2, log_every=2, ckpt_every_minutes=1e9, export_every_minutes=1e9, threads=1,
                device="cpu")
    base.update(kw)
    return DistillConfig(**base)


def _run(cfg, pools, **kw):
    train, held = pools
    return distill(cfg, train_pool=lambda: train, eval_pool=lambda: held, progress=False, **kw)


def _params(model):
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()])


def test_distillation_lowers_the_students_loss(tmp_path):
    """On eight real zoo robots, 100 steps bring the EMA student's objective well below where it started
    (the student starts as x = z, the teacher's map is far from that)."""
    from morphik.learn.distill import DeviceData, _load_teacher

    train = _pool(2)
    cfg = _cfg(tmp_path, steps=100, targets_per_step=32, draws=4, lr=3e-3, warmup_steps=10, lambda_fk=0.25)
    teacher, _ = _load_teacher(cfg.teacher)
    data = DeviceData(train, "cpu")
    g = torch.Generator().manual_seed(123)
    batches = [data.batch(64, g) for _ in range(3)]

    def objective(net):
        gz = torch.Generator().manual_seed(5)
        with torch.no_grad():
            return float(np.mean([distillation_loss(net, teacher, ch, T, cfg, gz)[1]["loss"]
                                  for ch, T, _ in batches]))

    torch.manual_seed(cfg.seed)
    start = OneStepIK(OneStepConfig(**ONESTEP_PRESETS[cfg.preset]))   # as distill() builds it
    out = distill(cfg, train_pool=lambda: train, eval_pool=lambda: _pool(1, start=0), progress=False)
    before, after = objective(start), objective(out["ema"])
    assert out["progress"]["step"] == 100 and out["stop"] == "steps"
    assert after < 0.7 * before, (before, after)


def test_winner_takes_all_term_is_each_targets_best_draw(tmp_path):
    """lambda_wta adds the FK loss of each target's most accurate draw only (draws grouped per target), so the
    other draws keep the teacher's branches."""
    from morphik.learn.distill import DeviceData, _load_teacher, fk_losses

    cfg = _cfg(tmp_path, draws=4, lambda_d=0.0, lambda_fk=0.0, lambda_wta=1.0)
    teacher, _ = _load_teacher(cfg.teacher)
    ch, T, _ = DeviceData(_pool(1), "cpu").batch(6, torch.Generator().manual_seed(0))
    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    with torch.no_grad():
        loss, _ = distillation_loss(net, teacher, ch, T, cfg, torch.Generator().manual_seed(9))
        z = torch.randn(6, 4, ch.w.shape[1], generator=torch.Generator().manual_seed(9)) * ch.mask[:, None, :].float()
        pos, ori = fk_losses(ch, net(ch, T, z).float(), T, cfg.beta)
    per_target = (cfg.w_pos * pos + cfg.w_ori * ori).reshape(6, 4)
    assert float(loss) == pytest.approx(float(per_target.min(dim=1).values.mean()), rel=1e-6)
    assert float(loss) < float(per_target.mean()) - 1e-3


def test_polished_teacher_targets_are_closer_to_their_targets():
    """`teacher_polish`: the teacher's endpoints after C++ DLS steps reach their targets better (position and
    orientation, judged by torch FK), stay within the limits, and padded joint slots stay 0."""
    from morphik.learn.distill import DeviceData, _load_teacher, fk_losses, polish_targets, teacher_map

    teacher, _ = _load_teacher(str(TEACHER))
    ch, T, _ = DeviceData(_pool(2), "cpu").batch(48, torch.Generator().manual_seed(0))
    z = torch.randn(48, 4, ch.w.shape[1], generator=torch.Generator().manual_seed(1)) * ch.mask[:, None, :].float()
    x = teacher_map(teacher, ch, T, z, 4)
    xp = polish_targets(ch, T, x, 5)
    pos0, ori0 = fk_losses(ch, x, T, 0.1)
    pos, ori = fk_losses(ch, xp, T, 0.1)
    assert float(pos.mean()) < 0.9 * float(pos0.mean()) and float(ori.mean()) < 0.5 * float(ori0.mean())
    assert xp.abs().max() <= 1.0 and torch.all(xp[~ch.mask[:, None, :].expand_as(xp)] == 0)


def test_exact_teacher_targets_mask_the_distillation_to_endpoints_in_spec():
    """`teacher_exact`: `polish_targets(with_spec=True)` flags exactly the polished endpoints within 1e-3 of
    reach and 1 degree, judged by float64 FK of the canonical chains (not the DLS's own errors); the loss then
    regresses only those: the MSE part equals the per-draw MSE times that mask, averaged over every draw."""
    from morphik.learn.distill import (EXACT_ORIENTATION, EXACT_POSITION, DeviceData, DistillConfig, _load_teacher,
                                       distillation_loss, polish_targets, teacher_map)
    from morphik.learn import kinematics

    teacher, _ = _load_teacher(str(TEACHER))
    ch, T, _ = DeviceData(_pool(2), "cpu").batch(48, torch.Generator().manual_seed(0))
    z = torch.randn(48, 4, ch.w.shape[1], generator=torch.Generator().manual_seed(1)) * ch.mask[:, None, :].float()
    x = teacher_map(teacher, ch, T, z, 4)
    xp, spec = polish_targets(ch, T, x, 10, with_spec=True)
    assert torch.equal(xp, polish_targets(ch, T, x, 10))
    rows = torch.arange(48).repeat_interleave(4)
    c64 = ch.to(dtype=torch.float64).index(rows)
    T_hat = kinematics.fk(c64.w, c64.p, c64.M, c64.to_theta(xp.reshape(-1, xp.shape[-1]).double()))
    T_ref = T.double()[rows]
    e_p = (T_hat[:, :3, 3] - T_ref[:, :3, 3]).norm(dim=-1)
    cos = ((T_ref[:, :3, :3].transpose(1, 2) @ T_hat[:, :3, :3]).diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2
    e_o = torch.arccos(cos.clamp(-1, 1))
    judged = ((e_p < EXACT_POSITION) & (e_o < EXACT_ORIENTATION)).reshape(48, 4)
    clear = ((e_p - EXACT_POSITION).abs() > 1e-6 * EXACT_POSITION).reshape(48, 4)  # not on the threshold itself
    assert torch.equal(spec[clear], judged[clear])
    assert 0.1 < float(spec.float().mean()) < 0.95      # a real mix of exact and inexact endpoints

    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    parts = {}
    for exact in (False, True):
        cfg = DistillConfig(preset="tiny", teacher_steps=4, teacher_polish=10, teacher_exact=exact, lambda_fk=0.0,
                            lambda_d=1.0, bf16=False)
        with torch.no_grad():
            _, parts[exact] = distillation_loss(net, teacher, ch, T, cfg, torch.Generator().manual_seed(9))
    g = torch.Generator().manual_seed(9)
    z = torch.randn(48, 4, ch.w.shape[1], generator=g) * ch.mask[:, None, :].float()
    x_t, spec_t = polish_targets(ch, T, teacher_map(teacher, ch, T, z, 4), 10, with_spec=True)
    with torch.no_grad():
        x_s = net(ch, T, z).float()
    mse = (((x_s - x_t) ** 2) * ch.mask[:, None, :].float()).sum(-1) / ch.dof.float()[:, None]
    assert parts[False]["mse"] == pytest.approx(float(mse.mean()), rel=1e-5)
    assert parts[True]["mse"] == pytest.approx(float((mse * spec_t.float()).mean()), rel=1e-5)
    assert parts[True]["mse"] < parts[False]["mse"]


def test_self_polish_regresses_each_draw_onto_its_own_polished_output():
    """`lambda_self`: each draw of the student is pulled towards its own output after `self_polish` DLS steps (a
    fixed target, no gradient through the DLS). The part equals that MSE computed by hand; the gradient is the
    MSE's with the target held fixed; a step along it brings the student's outputs closer to exact solutions
    (FK errors fall); and with the weight at 0 the loss is the recipe's as it was."""
    from morphik.learn.distill import DeviceData, _load_teacher, fk_losses, polish_targets

    teacher, _ = _load_teacher(str(TEACHER))
    ch, T, _ = DeviceData(_pool(2), "cpu").batch(48, torch.Generator().manual_seed(0))
    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    base = dict(preset="tiny", teacher_steps=4, lambda_fk=0.0, lambda_d=0.0, bf16=False)
    cfg = DistillConfig(**base, self_polish=5, lambda_self=1.0)
    loss, parts = distillation_loss(net, teacher, ch, T, cfg, torch.Generator().manual_seed(9))
    g = torch.Generator().manual_seed(9)
    z = torch.randn(48, 4, ch.w.shape[1], generator=g) * ch.mask[:, None, :].float()
    x_s = net(ch, T, z).float()
    x_p = polish_targets(ch, T, x_s.detach(), 5)
    mse = ((((x_s - x_p) ** 2) * ch.mask[:, None, :].float()).sum(-1) / ch.dof.float()[:, None]).mean()
    assert parts["self_mse"] == pytest.approx(mse.item(), rel=1e-5) and parts["self_mse"] > 1e-3
    assert loss.item() == pytest.approx(mse.item(), rel=1e-5)
    params = [p for p in net.parameters() if p.requires_grad]
    grads = torch.autograd.grad(loss, params)
    ref = torch.autograd.grad(mse, params)
    assert all(torch.allclose(a, b, rtol=1e-4, atol=1e-8) for a, b in zip(grads, ref))
    pos0, ori0 = fk_losses(ch, x_s.detach(), T, 0.1)
    opt = torch.optim.Adam(params, lr=3e-3)
    for _ in range(60):  # the term alone, its targets drawn afresh each step, drives the outputs towards solutions
        opt.zero_grad()
        distillation_loss(net, teacher, ch, T, cfg, torch.Generator().manual_seed(9))[0].backward()
        opt.step()
    with torch.no_grad():
        pos1, ori1 = fk_losses(ch, net(ch, T, z).float(), T, 0.1)
    assert float(pos1.mean()) < 0.8 * float(pos0.mean()) and float(ori1.mean()) < 0.8 * float(ori0.mean())
    with torch.no_grad():
        off, parts_off = distillation_loss(net, teacher, ch, T, DistillConfig(**base, self_polish=5, lambda_self=0.0),
                                           torch.Generator().manual_seed(9))
    assert "self_mse" not in parts_off and float(off) == 0.0


@pytest.mark.parametrize("data", ["online", "device"])
def test_resume_continues_exactly(tmp_path, pools, data):
    """8 steps at once equal 4 steps, a checkpoint and 4 resumed steps (both data sources, CPU)."""
    a = _run(_cfg(tmp_path / "a", steps=8, data=data), pools)
    _run(_cfg(tmp_path / "b", steps=4, data=data), pools)
    b = _run(_cfg(tmp_path / "b", steps=8, data=data), pools, resume=True)
    assert b["progress"]["step"] == 8 and b["data"] == data
    assert torch.equal(_params(a["ema"]), _params(b["ema"]))


def test_states_from_before_the_device_options_resume(tmp_path, pools):
    """A last.pt whose train_config and rng lack the newer keys (device, data, init_from, curve_path,
    zoo_per_class, compile, rng device) resumes: on the CPU with the C++-filtered data, as it was written."""
    _run(_cfg(tmp_path, steps=4), pools)
    path = tmp_path / "last.pt"
    st = load_state(path)
    for key in ("device", "data", "init_from", "curve_path", "zoo_per_class", "compile"):
        st["train_config"].pop(key)
    st["rng"].pop("device")
    save_state(st, path)
    cfg = DistillConfig.from_dict(st["train_config"])
    assert cfg.device == "auto" and cfg.data == "auto" and cfg.zoo_per_class == 0 and not cfg.compile
    cfg.steps = 8
    out = _run(cfg, pools, resume=True, device="cpu")
    assert out["progress"]["step"] == 8 and out["data"] == "online"


def test_init_from_an_export_keeps_progress_with_a_fresh_optimiser(tmp_path, pools):
    """--init-from: the export's EMA weights, progress and held-out history carry on; the optimiser is new and
    warms up again from the export's step."""
    exp = tmp_path / "a.pt"
    a = _run(_cfg(tmp_path / "a", steps=6, export_path=str(exp), eval_every_steps=2), pools)
    start = load_checkpoint(exp)
    cfg = _cfg(tmp_path / "b", steps=6, init_from=str(exp))
    b0 = _run(cfg, pools)   # no step to take: the run starts where the export ended
    assert b0["progress"]["step"] == 6 and b0["progress"]["samples"] == a["progress"]["samples"]
    assert torch.equal(_params(b0["ema"]), _params(start))
    cfg = _cfg(tmp_path / "c", steps=12, init_from=str(exp), warmup_steps=4, lr=1e-3)
    c = _run(cfg, pools)
    st = load_state(tmp_path / "c" / "last.pt")
    assert c["progress"]["step"] == 12 and st["progress"]["warmup_from"] == 6
    assert st["optimizer"]["state"][0]["step"] == 6          # a fresh optimiser took 6 steps
    recs = [json.loads(x) for x in (tmp_path / "c" / "metrics.jsonl").read_text().splitlines()]
    lr = {r["step"]: r["lr"] for r in recs if r["kind"] == "train"}
    assert lr[8] == pytest.approx(1e-3 * 2 / 4) and lr[12] == pytest.approx(1e-3)
    evals = [r for r in recs if r["kind"] == "eval"]
    assert evals[0]["step"] == 0 and evals[-1]["step"] == 6  # the export's curve, then this run's first eval


def test_cli_init_from_takes_the_exports_recipe(tmp_path, monkeypatch):
    """`--init-from` on the command line: the export's recipe (teacher steps, FK weight, model) carries on,
    where and how it ran (threads, intervals, paths) does not, and flags given override it."""
    from morphik.commands.distill import main

    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path / "cache"))
    exp = tmp_path / "a.pt"
    common = ["--runs", str(tmp_path), "--device", "cpu", "--zoo-per-class", "201", "--eval-robots", "4",
              "--no-progress", "--no-bf16", "--log-every", "2", "--targets-per-step", "8", "--draws", "2"]
    assert main(["--name", "a", "--preset", "tiny", "--teacher", str(TEACHER), "--teacher-steps", "3", "--lambda-fk", "0.5",
          "--threads", "1", "--steps", "4", "--export", str(exp), *common]) == 0
    assert main(["--name", "b", "--init-from", str(exp), "--steps", "8", "--lr", "2e-4", "--export", "none",
                 *common]) == 0
    cfg = load_state(tmp_path / "b" / "last.pt")["train_config"]
    assert cfg["teacher_steps"] == 3 and cfg["lambda_fk"] == 0.5 and cfg["lr"] == 2e-4 and cfg["preset"] == "tiny"
    assert cfg["init_from"] == str(exp) and cfg["run_dir"] == str(tmp_path / "b") and cfg["export_path"] is None
    assert cfg["model"]["d_model"] == 32 and cfg["threads"] == 1 and cfg["ckpt_every_minutes"] == 5.0
    assert load_state(tmp_path / "b" / "last.pt")["progress"]["step"] == 8


def test_straight_share_reaches_the_training_robots_only(tmp_path, monkeypatch):
    """`--straight-share`: recorded in the recipe, handed to the training split's zoo; the held-out split (the
    run's evaluation, comparable across runs) stays the default zoo."""
    from morphik.commands.distill import main

    monkeypatch.setenv("MORPHIK_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    real = zoo.load_zoo

    def spy(split="train", *a, **kw):
        calls.append((split, kw.get("straight_share", 0.0)))
        return real(split, *a, **kw)

    monkeypatch.setattr(zoo, "load_zoo", spy)
    assert main(["--name", "s", "--runs", str(tmp_path), "--preset", "tiny", "--teacher", str(TEACHER),
                 "--teacher-steps", "2", "--device", "cpu", "--zoo-per-class", "204", "--eval-robots", "4",
                 "--no-progress", "--no-bf16", "--log-every", "2", "--targets-per-step", "8", "--draws", "2",
                 "--threads", "1", "--steps", "2", "--export", "none", "--straight-share", "0.4"]) == 0
    assert sorted(calls) == [("heldout", 0.0), ("train", 0.4)]
    assert load_state(tmp_path / "s" / "last.pt")["train_config"]["straight_share"] == 0.4


def test_init_from_refuses_a_flow_model(tmp_path, pools):
    from morphik.errors import CheckpointError

    with pytest.raises(CheckpointError, match="one-step"):
        _run(_cfg(tmp_path, init_from=str(TEACHER)), pools)


def test_train_gpu_script_rehearsal_on_cpu(tmp_path):
    """scripts/train_gpu.sh OUT end to end on CPU, tiny preset, limits in seconds: the export appears while the
    run goes on (periodic exports), then OUT holds the export (<= 16 MiB), metrics, curve and state; the export
    loads and samples in one step; a second call into the same OUT resumes it."""
    out = tmp_path / "out"
    env = dict(os.environ, DEVICE="cpu", DATA="device", PRESET="tiny", INIT="", TARGETS="16", DRAWS="2",
               TRAIN_SECONDS="5", EXPORT_EVERY_SECONDS="1.5", TOTAL_SECONDS="300", EVAL_ROBOTS="8", EVAL_EVERY="20",
               LOG_EVERY="2", ZOO_PER_CLASS="210", BF16="0", THREADS="1", PYTHON=sys.executable,
               MORPHIK_CACHE_DIR=str(tmp_path / "cache"), NAME="student")
    export = out / "student.pt"
    proc = subprocess.Popen(["bash", str(ROOT / "scripts" / "train_gpu.sh"), str(out)], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen_while_running = False
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:
        if export.exists() and (out / "curve.png").exists():
            seen_while_running = True
        time.sleep(0.2)
    log = proc.communicate(timeout=60)[0]
    assert proc.returncode == 0, log
    assert seen_while_running, log
    for name in ("student.pt", "metrics.jsonl", "curve.png", "last.pt", "train_gpu.log"):
        assert (out / name).exists(), name
    assert export.stat().st_size <= 16 * 2**20 and (out / "curve.png").read_bytes()[:4] == b"\x89PNG"
    recs = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert any(r["kind"] == "train" for r in recs) and any(r["kind"] == "eval" for r in recs)
    net = load_checkpoint(export)
    assert isinstance(net, OneStepIK) and net.metadata["progress"]["step"] > 0
    held = _pool(1, start=0)
    T = torch.as_tensor(np.stack([held.chain(i).fk(held.chain(i).random_q(1, np.random.default_rng(i)))[0]
                                  for i in range(len(held))]), dtype=torch.float32)
    th = net.sample(held, T, n_samples=4, steps=1, generator=torch.Generator().manual_seed(0))
    assert th.shape == (len(held), 4, 9) and torch.isfinite(th).all()
    lo, up = torch.as_tensor(held.lower, dtype=th.dtype), torch.as_tensor(held.upper, dtype=th.dtype)
    assert bool(((th >= lo[:, None] - 1e-5) & (th <= up[:, None] + 1e-5)).all())
    step = load_state(out / "last.pt")["progress"]["step"]
    again = subprocess.run(["bash", str(ROOT / "scripts" / "train_gpu.sh"), str(out)], cwd=ROOT, text=True,
                           env=dict(env, TRAIN_SECONDS="0.5"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           timeout=120)
    assert again.returncode == 0 and "resuming" in again.stdout, again.stdout
    assert load_state(out / "last.pt")["progress"]["step"] > step


def test_learning_rate_warms_up_holds_then_decays_linearly():
    """Warm-up from the run's first step, constant after it, and with a decay set, a straight line from the
    decay's start to lr * lr_final, which then holds."""
    from morphik.learn.distill import DistillConfig, learning_rate

    cfg = DistillConfig(lr=1e-3, warmup_steps=10)
    assert learning_rate(cfg, 0) == pytest.approx(1e-4) and learning_rate(cfg, 9) == pytest.approx(1e-3)
    assert learning_rate(cfg, 5000) == pytest.approx(1e-3)
    assert learning_rate(cfg, 100, warmup_from=95) == pytest.approx(6e-4)
    cfg = DistillConfig(lr=1e-3, warmup_steps=10, lr_decay_start=1000, lr_decay_steps=500, lr_final=0.2)
    assert learning_rate(cfg, 999) == pytest.approx(1e-3)
    assert learning_rate(cfg, 1250) == pytest.approx(0.6e-3)
    assert learning_rate(cfg, 1500) == pytest.approx(0.2e-3) and learning_rate(cfg, 9000) == pytest.approx(0.2e-3)
