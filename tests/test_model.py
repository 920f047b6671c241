"""The MorphIK network (morphik.learn.model) and its checkpoints (morphik.learn.checkpoint)."""
import numpy as np
import pytest
import torch

from morphik.learn import checkpoint
from morphik.learn.model import MODEL_PRESETS, ModelConfig, MorphIK
from morphik.learn.tokens import chain_tensors
from morphik.learn.training import toy_chains


def _perturbed(model):
    """A tiny model with non-zero AdaLN/output weights (a fresh AdaLN-Zero model outputs exactly 0)."""
    torch.manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model.eval()


@pytest.fixture(scope="module")
def setup():
    P = toy_chains(8, seed=5)
    model = _perturbed(MorphIK(ModelConfig.tiny()))
    ch = chain_tensors(P)
    q = torch.tensor(np.random.default_rng(0).uniform(P.lower, P.upper), dtype=torch.float32)
    from morphik.learn import kinematics
    T = kinematics.fk(ch.w, ch.p, ch.M, q)
    return P, model, ch, T


def test_presets_build():
    """Every preset builds and the tiny model is small."""
    for name, kw in MODEL_PRESETS.items():
        if name != "paper":
            MorphIK(ModelConfig(**kw))
    assert sum(p.numel() for p in MorphIK(ModelConfig.tiny()).parameters()) < 200_000


def test_fresh_model_outputs_zero_velocity(setup):
    """AdaLN-Zero: a freshly initialised head outputs zero velocity."""
    P, _, ch, T = setup
    m = MorphIK(ModelConfig.tiny())
    v = m(ch, T, torch.randn(len(P), 3, 9), torch.rand(len(P), 3))
    assert torch.count_nonzero(v) == 0


def test_padding_is_inert(setup):
    """A 6-DoF robot's padded slots get zero velocity, and padded inputs or geometry do not change outputs."""
    P, model, ch, T = setup
    i = int(np.flatnonzero(P.dof == 6)[0])
    one = ch.index(torch.tensor([i]))
    x = torch.randn(1, 5, 9)
    t = torch.rand(1, 5)
    v = model(one, T[i:i + 1], x, t)
    assert torch.count_nonzero(v[..., 6:]) == 0 and torch.count_nonzero(v[..., :6]) > 0
    x2 = x.clone(); x2[..., 6:] = 7.0
    w2, p2, lo2, up2 = one.w.clone(), one.p.clone(), one.lower.clone(), one.upper.clone()
    w2[:, 6:] = 1.0; p2[:, 6:] = -3.0; lo2[:, 6:] = -1.0; up2[:, 6:] = 2.0
    garbage = one._replace(w=w2, p=p2, lower=lo2, upper=up2)
    v2 = model(garbage, T[i:i + 1], x2, t)
    assert torch.allclose(v, v2, atol=1e-6)


def test_sample_shapes_and_limits(setup):
    """sample returns (B, S, 9) radians within the limits, zero in padded slots."""
    P, model, ch, T = setup
    th = model.sample(P, T, n_samples=5, steps=4, generator=torch.Generator().manual_seed(0))
    assert th.shape == (len(P), 5, 9)
    lo, up = torch.tensor(P.lower)[:, None].float(), torch.tensor(P.upper)[:, None].float()
    assert bool(((th >= lo - 1e-6) & (th <= up + 1e-6)).all())
    mask = torch.arange(9)[None, :] < torch.tensor(P.dof)[:, None]
    assert torch.count_nonzero(th * ~mask[:, None, :]) == 0


def test_sample_integrates_an_analytic_field(setup):
    """The Euler sampler integrates a constant field exactly: x_1 = x_0 + v."""
    P, model, ch, T = setup

    class Const(MorphIK):
        def velocity(self, cond, x_t, t):
            return 0.1 * torch.ones_like(x_t) * cond.mask[:, None, :]

    m = Const(ModelConfig.tiny()).eval()
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    th = m.sample(ch, T, n_samples=2, steps=7, generator=g1)
    x0 = torch.randn(len(P), 2, 9, generator=g2) * ch.mask[:, None, :]
    assert torch.allclose(th, ch.to_theta((x0 + 0.1 * ch.mask[:, None, :]).clamp(-1, 1)), atol=1e-5)


def test_checkpoint_roundtrip_exact(setup, tmp_path):
    """A saved state and an export reload into models with exactly the same outputs (export: fp16 weights)."""
    P, model, ch, T = setup
    x, t = torch.randn(len(P), 3, 9), torch.rand(len(P), 3)
    state = checkpoint.build_checkpoint(model.config_dict(), model.state_dict(), model=model.state_dict(),
                                        progress={"step": 7})
    checkpoint.save_state(state, tmp_path / "last.pt")
    m1 = checkpoint.load_checkpoint(tmp_path / "last.pt")
    with torch.no_grad():
        assert torch.equal(m1(ch, T, x, t), model(ch, T, x, t))
    checkpoint.export_model(state, tmp_path / "export.pt")
    m2 = checkpoint.load_checkpoint(tmp_path / "export.pt")
    ref = MorphIK(model.config).eval()
    ref.load_state_dict({k: v.half().float() for k, v in model.state_dict().items()})
    with torch.no_grad():
        assert torch.equal(m2(ch, T, x, t), ref(ch, T, x, t))
    assert not m2.training and m2.metadata["progress"]["step"] == 7
    assert (tmp_path / "export.pt").stat().st_size < 20e6


def test_checkpoint_layout_and_version(tmp_path):
    """build_checkpoint writes the one layout (format_version = FORMAT_VERSION); load_state refuses another version."""
    model = MorphIK(ModelConfig.tiny())
    ck = checkpoint.build_checkpoint(model.config_dict(), model.state_dict(), train_config={"lr": 1.0},
                                     optimizer={"state": {}}, rng={"torch": None}, finetune_format=1)
    assert ck["format_version"] == checkpoint.FORMAT_VERSION == 1
    assert set(ck) == {"format_version", "model_config", "train_config", "ema", "progress", "metrics", "optimizer",
                       "rng", "finetune_format"}
    assert "model" not in checkpoint.build_checkpoint(model.config_dict(), model.state_dict())
    checkpoint.save_state({**ck, "format_version": 2}, tmp_path / "future.pt")
    with pytest.raises(checkpoint.CheckpointError, match="format_version 2, expected 1"):
        checkpoint.load_state(tmp_path / "future.pt")
