"""`morphik.learn.widen`: a widened student computes what the original did (torch and the compiled forward
pass), has the wider head, and trains on from its export."""
import numpy as np
import pytest
import torch

from morphik.learn.checkpoint import build_checkpoint, load_checkpoint
from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
from morphik.learn.widen import widen_export, widen_head_state
from morphik.errors import InvalidArgument
from morphik.robot.chain import pack
from morphik.learn.tokens import chain_tensors
from morphik.learn.training import toy_chains


def _net(seed=0):
    torch.manual_seed(seed)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS["tiny"]))
    with torch.no_grad():  # every parameter non-zero: the zero-initialised AdaLN would hide the head
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.2)
    return net.eval()


def test_widened_head_computes_the_same_outputs_and_trains_its_new_units(tmp_path):
    net = _net()
    cfg = net.config_dict()
    src = tmp_path / "net.pt"
    torch.save(build_checkpoint(cfg, {k: v.half() for k, v in net.state_dict().items()}), src)
    orig = load_checkpoint(src)
    out = widen_export(src, tmp_path / "wide.pt", mult=4)
    assert out["head_mlp_mult"] == 4
    wide = load_checkpoint(tmp_path / "wide.pt")
    W = cfg["head_width"]
    assert wide.blocks[0].mlp[0].weight.shape == (4 * W, W) and orig.blocks[0].mlp[0].weight.shape == (2 * W, W)
    chain = toy_chains(1, dofs=(7,), seed=1).chain(0)
    ch = chain_tensors(pack([chain]), dtype=torch.float32)
    rng = np.random.default_rng(0)
    T = torch.as_tensor(chain.fk(chain.random_q(6, rng)), dtype=torch.float32)
    z = torch.randn(6, 5, 9)
    full = ch.index(torch.zeros(6, dtype=torch.long))
    with torch.no_grad():
        a, b = orig(full, T, z), wide(full, T, z)
    assert (a - z).abs().max() > 0.1                    # the head does something
    assert torch.allclose(a, b, atol=1e-5)
    from morphik.solve.fastpath import FastOneStep      # the compiled pass reads the wider head too
    x = FastOneStep(wide, chain).cpp.forward(np.asarray(T, dtype=np.float64), z.numpy())
    assert np.abs(x - a.numpy()).max() < 1e-4
    # the new units' output weights start at 0 and get a gradient: training grows them
    wide.train()
    loss = wide(full, T, z).pow(2).sum()
    loss.backward()
    g = wide.blocks[0].mlp[2].weight.grad
    assert g[:, 2 * W:].abs().max().item() > 0
    assert wide.blocks[0].mlp[2].weight.detach()[:, 2 * W:].abs().max().item() == 0


def test_widening_refuses_a_narrower_head():
    net = _net()
    with pytest.raises(InvalidArgument):
        widen_head_state(net.state_dict(), 2, 2, 2)
    with pytest.raises(InvalidArgument):
        widen_head_state(net.state_dict(), 2, 3, 4)
