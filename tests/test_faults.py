"""Faults on purpose during training and fine-tuning: SIGKILL at random moments, a kill inside the checkpoint
write itself, and Ctrl-C (SIGINT) during fine-tuning.

- A short training run and a short distillation run, each checkpointing every half second, are killed (SIGKILL) at
  a random moment after their first checkpoint. What is on disk must be exactly a state the run meant to write
  (its weights' digest, logged by the child just before each write) and the newest or the one before it (at
  most one interval lost); the run resumes from it.
- A writer killed inside `torch.save` leaves the previous checkpoint whole (the atomic write), and a writer
  killed at random moments of back-to-back writes never leaves a torn file.
- Ctrl-C during fine-tuning keeps the weights of the last finished step, bit for bit, even when it lands inside
  the EMA update; `Solver.finetune` hit by a real SIGINT at a random moment saves exactly those weights.
"""
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from morphik.learn.checkpoint import load_checkpoint, load_state

ROOT = Path(__file__).resolve().parents[1]
TEACHER = ROOT / "models" / "morphik-cpu-xs.pt"
INTERVAL_S = 0.5  # checkpoint interval of the killed runs

CHILD = textwrap.dedent('''
    """A short run that logs the digest of every state just before it writes it (fault tests' child)."""
    import hashlib, json, sys
    import torch
    torch.set_num_threads(1)
    import morphik.learn.checkpoint as ck
    from morphik.learn.training import TrainConfig, toy_chains, train

    kind, run, log = sys.argv[1], sys.argv[2], sys.argv[3]

    def digest(state):
        h = hashlib.sha1(str(state["progress"]["step"]).encode())
        for part in ("model", "ema", "optimizer"):
            if part == "optimizer":
                tensors = [t for s in state["optimizer"]["state"].values() for t in s.values()
                           if torch.is_tensor(t)]
                items = [(str(i), t) for i, t in enumerate(tensors)]
            else:
                items = sorted(state[part].items())
            for k, v in items:
                h.update(k.encode())
                h.update(v.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()

    real = ck.save_state

    def logged(state, path):
        with open(log, "a") as f:
            f.write(json.dumps({"step": state["progress"]["step"], "digest": digest(state)}) + "\\n")
        real(state, path)

    ck.save_state = logged
    pool = lambda: toy_chains(6, seed=7)
    every = float(sys.argv[4]) / 60
    if kind == "train":
        cfg = TrainConfig(preset="tiny", run_dir=run, export_path=None, steps=10**6, targets_per_step=16, draws=2,
                          warmup_steps=0, lr_constant_frac=1.0, curriculum=[[3, 6], [0, 0]], curriculum_unit="steps",
                          eval_every_steps=0, eval_every_minutes=1e9, eval_robots=4, eval_targets=2, log_every=1,
                          ckpt_every_minutes=every, export_every_minutes=1e9, progress=False, bf16=False, threads=1)
        train(cfg, train_pool=pool, eval_pool=pool)
    else:
        from morphik.learn.distill import DistillConfig, distill
        cfg = DistillConfig(preset="tiny", teacher=sys.argv[5], teacher_steps=2, run_dir=run, export_path=None,
                            steps=10**6, targets_per_step=8, draws=2, warmup_steps=1, bf16=False,
                            eval_every_steps=10**9, eval_robots=2, eval_targets=2, log_every=1,
                            ckpt_every_minutes=every, export_every_minutes=1e9, threads=1, device="cpu")
        distill(cfg, train_pool=pool, eval_pool=pool, progress=False)
''')


def digest(state):
    """The child's digest of a state (step, model, EMA, optimiser tensors)."""
    h = hashlib.sha1(str(state["progress"]["step"]).encode())
    for part in ("model", "ema", "optimizer"):
        if part == "optimizer":
            tensors = [t for s in state["optimizer"]["state"].values() for t in s.values() if torch.is_tensor(t)]
            items = [(str(i), t) for i, t in enumerate(tensors)]
        else:
            items = sorted(state[part].items())
        for k, v in items:
            h.update(k.encode())
            h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


STALLER = textwrap.dedent('''
    """Writes state 0 through save_state, then stalls inside torch.save of state 1 with half of its bytes
    written, says so in a marker file and waits to be killed (fault tests' child)."""
    import io, sys, time
    from pathlib import Path
    import torch
    import morphik.learn.checkpoint as ck

    path, marker = sys.argv[1], Path(sys.argv[2])
    real_save = torch.save

    def stalling_save(obj, f, *a, **kw):
        buf = io.BytesIO()
        real_save(obj, buf, *a, **kw)
        data = buf.getvalue()
        with open(f, "wb") as fh:
            fh.write(data[: len(data) // 2])
            fh.flush()
            marker.write_text("mid-write")
            time.sleep(600)

    for k in range(2):
        torch.save = stalling_save if k == 1 else real_save
        ck.save_state({"format_version": ck.FORMAT_VERSION, "k": k, "payload": torch.full((100_000,), float(k))},
                      path)
''')


ZYGOTE = textwrap.dedent('''
    """Imports torch once (the optimiser's lazy torch._dynamo import included: seconds), then forks one process
    per job {kind: [script, *argv]}, prints {kind: pid}, and reports each one's end {kind, signal, exit}
    (fault tests' parent of the killed runs: their start-ups cost one import, not three)."""
    import json, os, runpy, sys
    import torch
    torch.set_num_threads(1)
    torch.optim.AdamW(torch.nn.Linear(1, 1).parameters())
    import morphik.learn.checkpoint, morphik.learn.distill, morphik.learn.training  # noqa: F401

    jobs, pids = json.loads(sys.argv[1]), {}
    for kind, argv in jobs.items():
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                sys.argv = argv
                runpy.run_path(argv[0], run_name="__main__")
            except BaseException as e:  # noqa: BLE001
                print(f"{kind}: {e!r}", file=sys.stderr, flush=True)
                code = 3
            os._exit(code)
        pids[pid] = kind
    print(json.dumps({kind: pid for pid, kind in pids.items()}), flush=True)
    for _ in range(len(pids)):
        pid, status = os.wait()
        print(json.dumps({"kind": pids[pid], "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None,
                          "exit": os.WEXITSTATUS(status) if os.WIFEXITED(status) else None}), flush=True)
''')


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """The three killed runs, forked from one warm parent and run at once: a training run and a distillation
    run SIGKILLed at a random moment 0 to 2.5 intervals after their first checkpoint is on disk, and a checkpoint
    writer SIGKILLed inside torch.save. Returns {kind: (folder, logged checkpoints [(step, digest)], last step
    the run logged)} ("stall": (folder, None, None))."""
    base = tmp_path_factory.mktemp("killed")
    for name, text in (("child.py", CHILD), ("staller.py", STALLER), ("zygote.py", ZYGOTE)):
        (base / name).write_text(text)
    rng = np.random.default_rng(int(time.time()))
    jobs = {"train": [str(base / "child.py"), "train", str(base / "train"), str(base / "train.jsonl"), str(INTERVAL_S)],
            "stall": [str(base / "staller.py"), str(base / "stall" / "last.pt"), str(base / "stall" / "marker")],
            "distill": [str(base / "child.py"), "distill", str(base / "distill"), str(base / "distill.jsonl"),
                        str(INTERVAL_S), str(TEACHER)]}  # the shipped teacher: missing, the test fails
    (base / "stall").mkdir()
    ready = {"train": lambda: (base / "train" / "last.pt").exists() and (base / "train.jsonl").exists(),
             "distill": lambda: (base / "distill" / "last.pt").exists() and (base / "distill.jsonl").exists(),
             "stall": lambda: (base / "stall" / "marker").exists()}
    ends: dict = {}
    with subprocess.Popen([sys.executable, str(base / "zygote.py"), json.dumps(jobs)], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, env=_env()) as proc:
        try:
            pids = json.loads(proc.stdout.readline() or "{}")
            assert set(pids) == set(jobs), proc.stderr.read()
            kill_at: dict = {}
            t0 = time.time()
            while len(kill_at) < len(jobs):
                now = time.time()
                for k in jobs:
                    if k not in kill_at and ready[k]():
                        kill_at[k] = now + (0.0 if k == "stall" else rng.uniform(0, 2.5 * INTERVAL_S))
                assert proc.poll() is None, f"a run ended early: {proc.stderr.read()}"
                assert now - t0 < 180, f"no checkpoint within 180 s (ready: {sorted(kill_at)})"
                time.sleep(0.01)
            for k, when in sorted(kill_at.items(), key=lambda kv: kv[1]):
                time.sleep(max(0.0, when - time.time()))
                os.kill(pids[k], signal.SIGKILL)
            out, err = proc.communicate(timeout=60)
        finally:
            for pid in locals().get("pids", {}).values():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            proc.kill()
    for line in out.splitlines():
        rec = json.loads(line)
        ends[rec["kind"]] = rec
    result = {}
    for k in jobs:
        assert ends.get(k, {}).get("signal") == signal.SIGKILL, (k, ends.get(k), err)
        if k == "stall":
            result[k] = (base / "stall", None, None)
            continue
        logged = [json.loads(line) for line in (base / f"{k}.jsonl").read_text().splitlines()]
        walls = {r["step"]: r["wall_s"] for r in map(json.loads, (base / k / "metrics.jsonl").read_text().splitlines())
                 if r.get("kind") == "train"}
        result[k] = (base / k, [(r["step"], r["digest"]) for r in logged], walls)
    return result


def check_on_disk(run, logged, walls):
    """The state on disk is one the run wrote whole: the newest logged or (killed inside a write) the one
    before; the writes kept their time cadence, so at most two intervals of the run's own wall time (`walls`:
    step -> wall_s of its metrics line) and a step or two are lost, however fast the steps ran under the
    machine's load. Returns the state."""
    st = load_state(run / "last.pt")
    step = st["progress"]["step"]
    assert (step, digest(st)) in logged[-2:], f"step {step} on disk is not one of the last two written states"
    last_step = max(walls)
    step_s = float(np.diff(sorted(walls.values())).max()) if len(walls) > 1 else 0.0
    lost_s = walls[last_step] - walls.get(step, 0.0)
    assert lost_s <= 2 * INTERVAL_S + 2 * step_s + 0.25, (last_step, step, lost_s, step_s)
    return st


def test_training_killed_at_a_random_moment_resumes_from_a_whole_checkpoint(killed):
    """SIGKILL a tiny training run at a random moment after its first checkpoint (one every half second):
    last.pt is whole and at most two intervals old (in the run's wall time), and the run resumes from it and
    finishes."""
    from morphik.learn.training import TrainConfig, toy_chains, train

    st = check_on_disk(*killed["train"])
    pool = lambda: toy_chains(6, seed=7)  # noqa: E731
    cfg = TrainConfig.from_dict({**st["train_config"], "steps": st["progress"]["step"] + 3, "ckpt_every_minutes": 1e9})
    out = train(cfg, resume=True, train_pool=pool, eval_pool=pool)
    assert out["stop"] == "steps" and out["progress"]["step"] == st["progress"]["step"] + 3


def test_distillation_killed_at_a_random_moment_resumes_from_a_whole_checkpoint(killed):
    """The same for a tiny distillation run: last.pt is a whole state at most two intervals old, and resumes."""
    from morphik.learn.distill import DistillConfig, distill
    from morphik.learn.training import toy_chains

    st = check_on_disk(*killed["distill"])
    pool = lambda: toy_chains(6, seed=7)  # noqa: E731
    cfg = DistillConfig.from_dict({**st["train_config"], "steps": st["progress"]["step"] + 3,
                                   "ckpt_every_minutes": 1e9})
    out = distill(cfg, resume=True, train_pool=pool, eval_pool=pool, progress=False)
    assert out["stop"] == "steps" and out["progress"]["step"] == st["progress"]["step"] + 3


def test_a_kill_inside_the_checkpoint_write_leaves_the_previous_checkpoint(killed):
    """A writer SIGKILLed inside torch.save of state 1 (half of its bytes written) leaves state 0 whole at the
    checkpoint's path; the torn temporary file beside it is the only trace."""
    folder = killed["stall"][0]
    st = load_state(folder / "last.pt")
    assert st["k"] == 0 and torch.equal(st["payload"], torch.zeros(100_000))
    assert list(folder.glob(".last.*.tmp.pt")), "the kill should have landed inside the write"


WRITER = textwrap.dedent('''
    """Writes 4 MB blobs k = 0, 1, ... to one path through morphik's atomic write, loaded from its file so the
    child starts in milliseconds (fault tests' child)."""
    import importlib.util, sys, time
    spec = importlib.util.spec_from_file_location("files", sys.argv[1])
    files = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(files)
    path = sys.argv[2]

    def write(tmp, k):
        """4 MB in 16 flushed pieces with a pause after each, as a large torch.save spends its time writing
        (a single write_bytes is over in a fraction of the rename that follows it, on ext4 the longer part)."""
        with open(tmp, "wb") as f:
            for _ in range(16):
                f.write(bytes([k % 256]) * 250_000)
                f.flush()
                time.sleep(0.0005)

    for k in range(10**6):
        files.atomic_write(path, lambda tmp: write(tmp, k))
        print("wrote", k, flush=True)
''')


def test_a_writer_killed_at_random_moments_never_leaves_a_torn_file(tmp_path):
    """morphik's atomic write (every checkpoint goes through it) SIGKILLed at 8 random moments of back-to-back
    4 MB writes: the path always holds one whole blob, the last one finished or the one after it."""
    from morphik import _files

    script, path = tmp_path / "writer.py", tmp_path / "blob.bin"
    script.write_text(WRITER)
    rng = np.random.default_rng(int(time.time()))
    torn = 0
    for _ in range(8):
        with subprocess.Popen([sys.executable, str(script), _files.__file__, str(path)], stdout=subprocess.PIPE,
                              text=True, env=_env()) as proc:
            try:
                assert proc.stdout.readline().split() == ["wrote", "0"]
                time.sleep(rng.uniform(0.0, 0.2))
            finally:
                proc.kill()
                out, _ = proc.communicate()
        complete = out.split("\n")[:-1]  # a kill can cut the last line short ("wrote", or "wrote 1" of 12)
        done = [int(line.split()[1]) for line in ["wrote 0"] + complete if line.startswith("wrote")]
        data = path.read_bytes()
        assert len(data) == 4_000_000 and data.count(data[:1]) == len(data), "a torn file"
        assert data[0] in (done[-1] % 256, (done[-1] + 1) % 256), (data[0], done[-1])
        torn = len(list(tmp_path.glob(".blob.*.tmp.bin")))  # the torn temporary files so far, one per kill inside a write
    assert torn > 0, "no kill landed inside a write"


def _tiny_flow():
    from morphik.learn.model import ModelConfig, MorphIK

    torch.manual_seed(0)
    return MorphIK(ModelConfig.tiny())


def _params(net):
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


@pytest.fixture(scope="module")
def ur5_packed():
    from morphik.robots import real as robots
    from morphik.robot.chain import network_view, pack

    return pack([network_view(robots.get("ur5").chain().canonical().chain)])  # what Solver.finetune() trains on


def test_ctrl_c_inside_the_ema_update_keeps_the_last_finished_step(ur5_packed, monkeypatch):
    """SIGINT arriving halfway through the EMA update of step 3: fine-tuning stops after that step, and its
    weights equal an uninterrupted run's after 3 steps bit for bit (not a mix of steps 2 and 3); the previous
    SIGINT handler is back afterwards."""
    from morphik.learn import finetune
    from morphik.learn.training import step as step_mod

    real, calls = step_mod.update_ema, []

    def interrupted_midway(ema, model, decay):
        calls.append(1)
        if len(calls) != 3:
            return real(ema, model, decay)
        pairs = list(zip(ema.parameters(), model.parameters()))
        with torch.no_grad():
            for i, (pe, pm) in enumerate(pairs):
                if i == len(pairs) // 2:
                    os.kill(os.getpid(), signal.SIGINT)
                pe.mul_(decay).add_(pm.detach(), alpha=1 - decay)

    before = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(step_mod, "update_ema", interrupted_midway)
    tuner = finetune.FineTuner(_tiny_flow(), ur5_packed, batch_size=16)
    tuner.run(10, progress=False)
    monkeypatch.setattr(step_mod, "update_ema", real)
    assert tuner.steps_done == 3 and signal.getsignal(signal.SIGINT) is before
    ref = finetune.FineTuner(_tiny_flow(), ur5_packed, batch_size=16)
    ref.run(3, progress=False)
    assert torch.equal(_params(tuner.ema), _params(ref.ema))


def test_sigint_at_a_random_moment_of_solver_finetune_keeps_the_last_finished_steps_weights(ur5_packed, tmp_path):
    """A real SIGINT to this process at a random moment of Solver.finetune (sent from a timer thread started by
    the loop's first data draw): it returns, saves, and the saved weights equal an uninterrupted fine-tuning of
    as many steps, bit for bit; the solver runs on them."""
    import threading

    from morphik import Solver
    from morphik.learn import finetune
    from morphik.robots import real as robots

    e = robots.get("ur5")
    s = Solver(e.pinocchio_model(), tip=e.tip, base=e.base, checkpoint=_tiny_flow())
    real_run, delay = finetune.FineTuner.run, np.random.default_rng(int(time.time())).uniform(0.05, 0.6)

    def armed(self, steps, progress=True):  # the timer starts inside the loop, where Ctrl-C is handled
        draw = self.data.batch

        def first(*a, **kw):
            self.data.batch = draw
            threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT)).start()
            return draw(*a, **kw)

        self.data.batch = first
        return real_run(self, steps, progress)

    path = tmp_path / "ft.pt"
    budget = 2000  # ~10 ms a step: a SIGINT that gets lost costs 20 s, not a hang
    finetune.FineTuner.run = armed
    try:
        info = s.finetune(steps=budget, batch_size=16, progress=False, save=path)
    finally:
        finetune.FineTuner.run = real_run
    steps = info["finetune_steps"]
    assert 0 < steps < budget, "the SIGINT did not stop fine-tuning"
    ref = finetune.FineTuner(_tiny_flow(), ur5_packed, batch_size=16)
    ref.run(steps, progress=False)
    assert torch.equal(_params(load_checkpoint(path)), _params(ref.ema))
    assert torch.equal(_params(s.net), _params(ref.ema))
    T = s.forward(s.chain.to_pinocchio_q(s.chain.mid))
    assert np.isfinite(s.solve(T, samples=4).q).all()


def test_save_cadence_writes_on_time_and_exports_on_stop():
    """`SaveCadence` (training and distillation): a state write is due every `ckpt_minutes` of the run's wall time
    counted from the last write, an export every `export_minutes` and whenever the run stops."""
    from morphik.learn.training.loop import SaveCadence

    writes = []
    c = SaveCadence(wall=100.0, ckpt_minutes=1.0, export_minutes=5.0)
    for wall in np.arange(100.0, 700.5, 0.5):
        c.save_if_due(lambda export: writes.append((wall, export)), wall, *c.due(wall), stop=False)
    c.save_if_due(lambda export: writes.append((700.5, export)), 700.5, *c.due(700.5), stop=True)
    assert [w for w, _ in writes] == [160.0 + 60.0 * k for k in range(10)] + [700.5]
    assert [w for w, e in writes if e] == [400.0, 700.0, 700.5]
