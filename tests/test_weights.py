"""The C++ weights format (morphik.learn.weights): the shipped export holds the shipped checkpoint's numbers, a network
round-trips exactly, and a C++ Solver built from the file gives the seeds of one built from the network."""
import numpy as np
import pytest
import torch

from morphik import Solver, errors
from morphik.robots import real as robots
from morphik.learn.checkpoint import default_checkpoint_path, load_checkpoint
from morphik.learn.onestep import OneStepConfig, OneStepIK
from morphik.learn.weights import export_checkpoint, read_weights, save_weights, weights_bytes, weights_path_of


def test_shipped_export_agrees_with_the_checkpoint():
    """models/<default>.safetensors holds exactly the EMA weights of models/<default>.pt and its config (F16, the
    checkpoint's precision): regenerate it with `python -m morphik.learn.weights` when the prior changes."""
    pt = default_checkpoint_path()
    config, tensors = read_weights(weights_path_of(pt))
    ck = torch.load(pt, map_location="cpu", weights_only=False)
    assert config == dict(ck["model_config"])
    assert set(tensors) == set(ck["ema"])
    for name, v in ck["ema"].items():
        np.testing.assert_array_equal(tensors[name], v.float().numpy(), err_msg=name)


def test_network_round_trips_exactly(tmp_path):
    torch.manual_seed(0)
    net = OneStepIK(OneStepConfig(d_model=16, n_layers=1, n_heads=2, ff_mult=2, cond_dim=8, head_width=8,
                                  head_blocks=1))
    with torch.no_grad():
        for p in net.parameters():
            p.normal_(std=0.1)
    path = save_weights(net, tmp_path / "net.safetensors")
    config, tensors = read_weights(path)
    assert config == net.config_dict()
    for name, v in net.state_dict().items():
        np.testing.assert_array_equal(tensors[name], v.numpy())
    raw = path.read_bytes()
    assert int.from_bytes(raw[:8], "little") % 8 == 0  # the header is padded to 8 bytes
    export = export_checkpoint(default_checkpoint_path(), tmp_path / "shipped.safetensors")
    assert export.read_bytes() == weights_path_of(default_checkpoint_path()).read_bytes()


def test_cpp_solver_from_the_file_matches_the_network():
    """A C++ Solver reading the shipped file and one handed the loaded network draw the same seeds exactly."""
    e = robots.get("panda")
    from_net = Solver(e.urdf, e.tip, base=e.base)
    c, m = from_net.chain, from_net.chain.pinocchio_map
    from morphik import _core

    from_file = _core.Solver(c.w, c.p, c.lower, c.upper, c.M, m.nq, m.idx_q, m.continuous, m.q_ref,
                             list(c.joint_names), c.name, e.base, e.tip, weights=str(weights_path_of(default_checkpoint_path())))
    rng = np.random.default_rng(3)
    Tc = from_net._cpp.to_canonical(c.fk(c.random_q(3, rng)))
    z = rng.standard_normal((3, 8, 9), dtype=np.float32)
    np.testing.assert_array_equal(from_file.model_seeds(Tc, z), from_net._cpp.model_seeds(Tc, z))


def test_bad_weights_raise_checkpoint_error(tmp_path):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a weights file at all")
    with pytest.raises(errors.CheckpointError):
        read_weights(bad)
    with pytest.raises(errors.CheckpointError):
        weights_bytes({}, {"kind": "flow"})
    net = load_checkpoint()
    data = bytearray(weights_bytes(net.state_dict(), net.config_dict()))
    e = robots.get("ur5")
    s = Solver(e.urdf, e.tip, base=e.base, seeds="uniform")
    c, m = s.chain, s.chain.pinocchio_map
    from morphik import _core

    args = (c.w, c.p, c.lower, c.upper, c.M, m.nq, m.idx_q, m.continuous, m.q_ref, list(c.joint_names), c.name,
            e.base, e.tip)
    _core.Solver(*args, weights=bytes(data))
    with pytest.raises(errors.CheckpointError):
        _core.Solver(*args, weights=bytes(data[:-4]))  # a tensor cut short
