"""The one-step model's fast path (morphik.solve.fastpath): the C++ forward pass (`_core._OneStepForward`, every
instruction set this CPU runs) and the NumPy reference (onestep_numpy.py) agree with the torch model, through
`encode` + `head` and through `robot_cache` + `encode_query` + `head`, to 1e-4; bad input raises ValueError or,
for bad weights, CheckpointError."""
import numpy as np
import pytest
import torch

from morphik import _core
from morphik.robots import real as robots
from morphik.robot.chain import pack
from morphik.solve.fastpath import FastOneStep
from onestep_numpy import AVX2_RULE, NumpyOneStep
from morphik.learn.tokens import chain_tensors
from morphik.learn.onestep import ONESTEP_PRESETS, OneStepConfig, OneStepIK
from morphik.learn.training import toy_chains

TOL = 1e-4
ISAS = _core._OneStepForward.available_isas()


def random_net(preset=None, seed=0):
    """A network with every parameter drawn from N(0, 0.1^2): the zero-initialised AdaLN and output layers of a
    fresh model would hide most of the head."""
    torch.manual_seed(seed)
    net = OneStepIK(OneStepConfig(**ONESTEP_PRESETS[preset]) if preset else OneStepConfig())
    with torch.no_grad():
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.1)
    return net.eval()


def chains():
    """A 6-, a 7- (Panda, canonical) and a 9-DoF chain."""
    P = toy_chains(2, dofs=(6, 9), seed=3)
    return {6: P.chain(0), 7: robots.get("panda").chain().canonical().chain, 9: P.chain(1)}


CHAINS = chains()


def inputs(chain, B, S, seed=0):
    rng = np.random.default_rng(seed)
    Tc = chain.fk(chain.random_q(B, rng))
    z = rng.standard_normal((B, S, 9), dtype=np.float32)
    return Tc, z


def torch_outputs(net, chain, Tc, z):
    """(encode + head, robot_cache + encode_query + head) of the torch model, as NumPy."""
    ch = chain_tensors(pack([chain]), dtype=torch.float32)
    T = torch.as_tensor(Tc, dtype=torch.float32)
    zt = torch.from_numpy(z)
    B = Tc.shape[0]
    with torch.inference_mode():
        full = ch.index(torch.zeros(B, dtype=torch.long))
        ada, mask = net.encode(full, T)
        x_full = net.head(ada, mask, zt)
        ada_q, mask_q = net.encode_query(net.robot_cache(ch), T)
        x_query = net.head(ada_q, mask_q, zt)
    return x_full.numpy(), x_query.numpy(), ada_q.numpy()


@pytest.fixture(scope="module")
def default_net():
    return random_net()


@pytest.mark.parametrize("dof", [6, 7, 9])
def test_cpp_numpy_and_torch_agree(default_net, dof):
    """C++ (every instruction set), NumPy and both torch paths: outputs (and modulations) within 1e-4."""
    chain = CHAINS[dof]
    Tc, z = inputs(chain, 5, 7, seed=dof)
    x_full, x_query, ada = torch_outputs(default_net, chain, Tc, z)
    ref = NumpyOneStep(default_net, chain)
    x_np = ref(Tc, z)
    assert np.abs(ada).max() > 0.1 and np.abs(x_full - z).max() > 0.1  # the head is exercised
    assert np.abs(x_full - x_query).max() <= TOL
    assert np.abs(x_np - x_full).max() <= TOL and np.abs(ref.modulation(Tc) - ada).max() <= TOL
    for isa in ISAS:
        f = FastOneStep(default_net, chain, isa=isa).cpp
        assert f.isa == isa
        x = f.forward(Tc, z)
        assert x.dtype == np.float32 and x.shape == (5, 7, 9)
        assert np.abs(f.modulation(Tc) - ada).max() <= TOL, isa
        assert np.abs(x - x_full).max() <= TOL and np.abs(x - x_query).max() <= TOL, isa
        assert np.abs(x - x_np).max() <= TOL, isa
        assert np.all(x[..., dof:] == 0.0), isa  # padded joint slots stay exactly 0


INT8_TOL = 1e-3  # the int8 and float passes differ by a few 1e-2; the int8 kernels are held to their reference 1e-3


def int8_kernel(isa):
    """How `_OneStepForward(isa=isa, int8=True)` computes a product of `rows` rows (onestep_kernels.cpp, `linear`):
    one row as int8 weights times 16-bit inputs; on AVX-512 VNNI every product as int8 weights times 8-bit inputs;
    on AVX2 more rows as int8 weights times float inputs."""
    if isa == "avx512":
        return lambda rows: "int8+int8"
    return AVX2_RULE


@pytest.mark.skipif(ISAS[-1] == "generic", reason="int8 kernels need AVX2 (x86-64)")
@pytest.mark.parametrize("isa", ISAS[1:])
@pytest.mark.parametrize("B,S", [(1, 1), (1, 2), (1, 3), (1, 5), (1, 6), (1, 8), (3, 2), (8, 1), (3, 5), (16, 2)])
def test_int8_kernels_match_their_numpy_reference(default_net, isa, B, S):
    """`_OneStepForward(int8=True)` against NumPy computing the same rounded products in exact integers
    (onestep_numpy.py): every row count of the small-call kernels (1 to 8 rows, one template each), and calls of
    more rows (one head chunk and one encoder chunk each, so the reference's rule holds for the whole call)."""
    from morphik.learn.weights import weights_bytes

    chain = CHAINS[7]
    Tc, z = inputs(chain, B, S, seed=10 * B + S)
    data = weights_bytes(default_net.state_dict(), default_net.config_dict(), "F32")
    fast = _core._OneStepForward(data, chain.w, chain.p, chain.lower, chain.upper, chain.M, isa=isa, int8=True)
    ref = NumpyOneStep(default_net, chain, kernel=int8_kernel(isa))
    exact = NumpyOneStep(default_net, chain)(Tc, z)
    got, want = fast.forward(Tc, z), ref(Tc, z)
    assert np.abs(want - exact).max() > 10 * INT8_TOL  # the reference rounds as the kernels do, not as float32
    assert np.abs(got - want).max() <= INT8_TOL, np.abs(got - want).max()
    assert np.abs(fast.modulation(Tc) - ref.modulation(Tc)).max() <= INT8_TOL


@pytest.mark.skipif("avx2" not in ISAS, reason="the AVX2 kernels need an x86-64 CPU with AVX2")
def test_int8_seeds_do_not_depend_on_the_batch_beside_them(default_net):
    """With int8 on the AVX2 kernels, a batch of 96 targets gives each target the seeds that calls of 3 targets
    give it, within float32 rounding: the int8 products of every row are summed the same way whatever the number
    of rows, and only the small float32 products (the 9 pose inputs, the 9 joint outputs) follow Eigen's
    size-dependent order. Until 0.15 more than 8 rows read float32 weights, which moved a target's seeds by up to
    0.17 with the size of its call. (The VNNI kernels round each input row to 8 bits, where a float32 rounding
    difference can flip a step: they are held to their NumPy reference instead.)"""
    isa = "avx2"
    from morphik.learn.weights import weights_bytes

    chain = CHAINS[7]
    Tc, z = inputs(chain, 96, 2, seed=4)
    data = weights_bytes(default_net.state_dict(), default_net.config_dict(), "F32")
    fast = _core._OneStepForward(data, chain.w, chain.p, chain.lower, chain.upper, chain.M, isa=isa, int8=True)
    whole = fast.forward(Tc, z)
    parts = np.concatenate([fast.forward(Tc[i:i + 3], z[i:i + 3]) for i in range(0, 96, 3)])
    assert np.abs(whole - z).max() > 0.1  # the network moved the noise
    assert np.abs(whole - parts).max() <= 1e-5, np.abs(whole - parts).max()


@pytest.mark.skipif(ISAS[-1] == "generic", reason="int8 kernels need AVX2 (x86-64)")
@pytest.mark.parametrize("isa", ISAS[1:])
@pytest.mark.parametrize("B,S", [(1, 3), (3, 5), (16, 2)])
def test_int8_kernels_of_odd_widths_follow_the_avx2_rule(isa, B, S):
    """Matrices whose outputs are not a multiple of 16 (a conditioning of 72, a head of width 24) leave the
    AVX-512 VNNI kernel for the AVX2 kernels' rule, the others in the same pass keep it: both against the NumPy
    reference of the same rule."""
    from morphik.learn.weights import weights_bytes

    torch.manual_seed(5)
    net = OneStepIK(OneStepConfig(d_model=32, n_layers=2, n_heads=2, ff_mult=2, cond_dim=72, head_width=24,
                                  head_blocks=2))
    with torch.no_grad():
        for p in net.parameters():
            torch.nn.init.normal_(p, std=0.1)
    net.eval()
    chain = CHAINS[6]
    Tc, z = inputs(chain, B, S, seed=B + S)
    data = weights_bytes(net.state_dict(), net.config_dict(), "F32")
    fast = _core._OneStepForward(data, chain.w, chain.p, chain.lower, chain.upper, chain.M, isa=isa, int8=True)
    want = NumpyOneStep(net, chain, kernel=int8_kernel(isa))(Tc, z)
    assert np.abs(fast.forward(Tc, z) - want).max() <= INT8_TOL


def test_tiny_preset_agrees():
    """The `tiny` preset (one layer, two heads, two head blocks) through the C++ pass and the NumPy one."""
    net = random_net("tiny", seed=1)
    chain = CHAINS[7]
    Tc, z = inputs(chain, 4, 16, seed=11)
    x_full, x_query, _ = torch_outputs(net, chain, Tc, z)
    fast = FastOneStep(net, chain)
    x = fast(Tc, z)
    assert np.abs(x - x_full).max() <= TOL and np.abs(x - x_query).max() <= TOL
    assert np.abs(x - NumpyOneStep(net, chain)(Tc, z)).max() <= TOL
    for isa in ISAS:
        f = FastOneStep(net, chain, isa=isa).cpp
        assert np.abs(f.forward(Tc, z) - x_full).max() <= TOL, isa


@pytest.mark.parametrize("B,S", [(1, 1), (1, 16), (3, 100), (1, 700), (70, 16)])
def test_batch_shapes_and_threads(default_net, B, S):
    """Samples of one target spread over several tasks, and batches split over threads, give the NumPy result;
    the thread count does not change a bit of it."""
    chain = CHAINS[6]
    fast = FastOneStep(default_net, chain)
    Tc, z = inputs(chain, B, S, seed=B + S)
    x_np = NumpyOneStep(default_net, chain)(Tc, z)
    old = _core.get_num_threads()
    try:
        _core.set_num_threads(1)
        one = fast(Tc, z)
        _core.set_num_threads(2)
        two = fast(Tc, z)
    finally:
        _core.set_num_threads(old)
    assert np.array_equal(one, two)
    assert np.abs(one - x_np).max() <= TOL


def test_empty_batches(default_net):
    fast = FastOneStep(default_net, CHAINS[7])
    assert fast(np.zeros((0, 4, 4)), np.zeros((0, 5, 9), np.float32)).shape == (0, 5, 9)
    Tc, _ = inputs(CHAINS[7], 2, 1)
    assert fast(Tc, np.zeros((2, 0, 9), np.float32)).shape == (2, 0, 9)


def test_wrong_call_shapes_raise(default_net):
    """Tc must be (B, 4, 4) and z (B, S, 9): anything else raises ValueError naming the argument."""
    fast = FastOneStep(default_net, CHAINS[7])
    Tc, z = inputs(CHAINS[7], 3, 4)
    bad = [(Tc[0], z, "Tc"), (Tc[:, :3], z, "Tc"), (Tc.reshape(3, 16), z, "Tc"), (Tc, z[:2], "z"),
           (Tc, z[..., :8], "z"), (Tc, z[:, 0], "z"), (Tc, z[None], "z")]
    for T, zz, name in bad:
        with pytest.raises(ValueError, match=rf"^{name} must have shape \("):
            fast(T, zz)
    with pytest.raises(ValueError, match=r"^Tc must have shape \(B, 4, 4\), got \(4, 4\)$"):
        fast.cpp.modulation(Tc[0])
    Tn = Tc.copy()
    Tn[1, 0, 3] = np.nan
    zn = z.copy()
    zn[2, 1, 0] = np.inf
    for T, zz, name in [(Tn, z, "Tc"), (Tc, zn, "z")]:
        with pytest.raises(ValueError, match=f"{name} contains NaN or inf"):
            fast(T, zz)


def test_bad_weights_or_chain_raise(default_net):
    """The weights reach C++ in one structure (safetensors bytes): truncated bytes, a NaN weight or a tensor of the
    wrong shape raise CheckpointError; a chain of the wrong shape and an unknown instruction set ValueError."""
    from morphik.errors import CheckpointError
    from morphik.learn.weights import weights_bytes

    c = CHAINS[7]
    data = weights_bytes(default_net.state_dict(), default_net.config_dict(), "F32")
    _core._OneStepForward(data, c.w, c.p, c.lower, c.upper, c.M)
    with pytest.raises(CheckpointError):
        _core._OneStepForward(data[: len(data) // 2], c.w, c.p, c.lower, c.upper, c.M)
    sd = {k: v.clone() for k, v in default_net.state_dict().items()}
    sd["ada.weight"][0, 0] = float("nan")
    with pytest.raises(CheckpointError, match="NaN or inf in tensor .ada.weight."):
        _core._OneStepForward(weights_bytes(sd, default_net.config_dict(), "F32"), c.w, c.p, c.lower, c.upper, c.M)
    sd = {k: v.clone() for k, v in default_net.state_dict().items()}
    sd["ada.weight"] = sd["ada.weight"][:-1]
    with pytest.raises(CheckpointError, match="ada.weight"):
        _core._OneStepForward(weights_bytes(sd, default_net.config_dict(), "F32"), c.w, c.p, c.lower, c.upper, c.M)
    for args, name in [((c.w[:-1], c.p, c.lower, c.upper, c.M), "w"), ((c.w, c.p[:, :2], c.lower, c.upper, c.M), "p"),
                       ((c.w, c.p, c.lower, c.upper[:-1], c.M), "upper"), ((c.w, c.p, c.lower, c.upper, c.M[:3]), "M")]:
        with pytest.raises(ValueError, match=rf"^{name} must have shape \("):
            _core._OneStepForward(data, *args)
    with pytest.raises(ValueError, match="isa 'sse9' is not available"):
        _core._OneStepForward(data, c.w, c.p, c.lower, c.upper, c.M, isa="sse9")


def test_model_seeds_use_the_cpp_backend(default_net):
    """ModelSeeds' fast path (FastOneStep) runs in C++ and draws what torch draws."""
    from morphik.solve.seeds import ModelSeeds

    chain = CHAINS[7]
    Tc, _ = inputs(chain, 3, 1, seed=5)
    fast = ModelSeeds(default_net, chain)
    slow = ModelSeeds(default_net, chain, fast_path_samples=0)
    assert isinstance(fast.fast, FastOneStep)
    a = fast(Tc, 16, np.random.default_rng(9))
    b = slow(Tc, 16, np.random.default_rng(9))
    assert a.shape == (3, 16, 7) and np.abs(a - b).max() < 1e-3


def test_compiled_angles_equal_forward_then_the_python_map(default_net):
    """`_OneStepForward.angles` (forward and the map to clamped joint angles in one call, what ModelSeeds runs)
    gives bit for bit what `forward` followed by ModelSeeds' NumPy map gives; bad limits raise ValueError."""
    from morphik.solve.seeds import ModelSeeds

    chain = CHAINS[7]
    Tc, z = inputs(chain, 4, 33, seed=8)
    ms = ModelSeeds(default_net, chain)
    z = z * 3.0  # some values beyond the limits: the clamp is exercised
    a = ms._angles(Tc, z, ms.lower, ms.upper)
    b = ms._to_theta(ms.fast.cpp.forward(Tc, z))
    np.testing.assert_array_equal(a, b)
    assert (a == chain.upper).any() or (a == chain.lower).any()
    with pytest.raises(ValueError, match="lower must have shape"):
        ms._angles(Tc, z, np.zeros(10), np.ones(10))
    with pytest.raises(ValueError, match="upper must have shape"):
        ms._angles(Tc, z, ms.lower, np.ones(3))
    with pytest.raises(ValueError, match="lower must not exceed upper"):
        ms._angles(Tc, z, ms.upper, ms.lower)


def test_the_callers_network_is_not_changed(default_net):
    """A half-precision network is read through a float32 copy: the caller's stays half, bit for bit, and the
    forward pass is the float32 network's."""
    import copy

    half = copy.deepcopy(default_net).half()
    before = {k: v.clone() for k, v in half.state_dict().items()}
    fast = FastOneStep(half, CHAINS[7])
    assert all(p.dtype == torch.float16 for p in half.parameters())
    assert all(torch.equal(before[k], v) for k, v in half.state_dict().items())
    Tc, z = inputs(CHAINS[7], 2, 8, seed=5)
    ref = FastOneStep(copy.deepcopy(half).float(), CHAINS[7])(Tc, z)
    assert np.array_equal(fast(Tc, z), ref)
