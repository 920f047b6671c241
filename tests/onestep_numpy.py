"""The one-step network's forward pass in NumPy: the reference the compiled `_OneStepForward` and the torch
model are held to in tests/test_fastpath.py (the package runs the C++ pass, `morphik.solve.fastpath`).

`NumpyOneStep(..., kernel=...)` is the reference of the int8 kernels (`_OneStepForward(int8=True)`): `kernel(rows)`
names how a product of that many rows is computed: "float32"; "int8", each of the eight large matrices rounded to
int8 with one scale per output column (per layer or block); "int8+int16", the input rows also rounded to 16-bit
integers on a scale of their own each and the products summed exactly in integers; or "int8+int8", the input rows
rounded to 8-bit integers so (the AVX-512 VNNI kernel, vpdpbusd), where a matrix has a multiple of 4 inputs and of
16 outputs, else by the AVX2 kernels' rule (`AVX2_RULE`; onestep_kernels.cpp, `linear`)."""
import copy
import math

import numpy as np
import torch

from morphik.learn.tokens import chain_tensors
from morphik.robot.chain import pack

try:  # exact GELU needs erf; SciPy is a dependency of Pinocchio's stack but keep a fallback
    from scipy.special import erf as _erf
except ImportError:  # pragma: no cover
    _erf = np.vectorize(math.erf, otypes=[np.float32])

_SQRT1_2 = np.float32(1.0 / math.sqrt(2.0))
_TANH_C = np.float32(math.sqrt(2.0 / math.pi))


def _ln(x: np.ndarray, g=None, b=None, eps: float = 1e-5) -> np.ndarray:
    mu = x.mean(-1, keepdims=True)
    xc = x - mu
    var = (xc * xc).mean(-1, keepdims=True)
    y = xc / np.sqrt(var + np.float32(eps))
    if g is not None:
        y = y * g + b
    return y


def _gelu_exact(x: np.ndarray) -> np.ndarray:
    return np.float32(0.5) * x * (np.float32(1.0) + _erf(x * _SQRT1_2).astype(np.float32))


def _gelu_tanh(x: np.ndarray) -> np.ndarray:
    return np.float32(0.5) * x * (np.float32(1.0) + np.tanh(_TANH_C * (x + np.float32(0.044715) * x * x * x)))


def _rot6d(R: np.ndarray) -> np.ndarray:
    return R[..., :, :2].transpose(0, 2, 1).reshape(R.shape[0], 6)


def _int8_columns(w: np.ndarray) -> tuple:
    """`w (in, out)` as int8 `q` and per-column scales `s`, w ~ q * s: s = max |column| / 127 (1 for a zero column),
    q = w / s rounded half away from zero in float32, as `append_int8` (onestep.cpp)."""
    m = np.abs(w).max(axis=0)
    s = np.where(m > 0, m / np.float32(127.0), np.float32(1.0)).astype(np.float32)
    r = (w / s).astype(np.float32)
    q = np.clip(np.sign(r) * np.floor(np.abs(r) + np.float32(0.5)), -127, 127)
    return q.astype(np.int64), s


def _int16_rows(x: np.ndarray) -> tuple:
    """Rows of `x (R, in)` as 16-bit integers and a scale each: the largest entry to +-L (L <= 32767, so that `in`
    products with int8 stay within 32 bits), rounded to nearest even (`quantize_row`, onestep_kernels.cpp)."""
    n = x.shape[-1]
    L = np.float32(min(32767.0, math.floor(2147483647.0 / (127.0 * n))))
    m = np.abs(x).max(axis=-1, keepdims=True).astype(np.float32)
    inv = np.where(m > 0, L / np.where(m > 0, m, 1), 0).astype(np.float32)
    xq = np.rint((x * inv).astype(np.float32)).astype(np.int64)
    return xq, np.where(m > 0, m / L, 0).astype(np.float32)


def AVX2_RULE(rows: int) -> str:
    """How the AVX2 kernels compute a product of `rows` rows: one row as int8 weights times 16-bit inputs, more
    rows (any number, since 0.15) as int8 weights times float inputs."""
    return "int8+int16" if rows == 1 else "int8"


def _int8_rows(x: np.ndarray) -> tuple:
    """Rows of `x (R, in)` as 8-bit integers and a scale each: the largest entry to +-127, rounded to nearest even
    (`quantize_row8`, onestep_kernels.cpp)."""
    m = np.abs(x).max(axis=-1, keepdims=True).astype(np.float32)
    inv = np.where(m > 0, np.float32(127.0) / np.where(m > 0, m, 1), 0).astype(np.float32)
    xq = np.rint((x * inv).astype(np.float32)).astype(np.int64)
    return xq, np.where(m > 0, m / np.float32(127.0), 0).astype(np.float32)


class NumpyOneStep:
    """The network's weights as float32 arrays and the robot's encoding by torch (`OneStepIK.robot_cache`), run
    by NumPy step by step as the torch model does: independent of the C++ encoding and kernels.

    kernel: `kernel(rows)` -> "float32", "int8", "int8+int16" or "int8+int8", how a product of that many rows is computed
    (module docstring); None: float32 throughout."""

    def __init__(self, net, chain, kernel=None):
        self.kernel = kernel or (lambda rows: "float32")
        c = net.config
        self.n_heads, self.d, self.W = c.n_heads, c.d_model, c.head_width
        self.blocks = c.head_blocks
        f32 = lambda t: t.detach().float().cpu().numpy().copy()  # noqa: E731
        if any(t.dtype != torch.float32 for t in net.parameters()):
            net = copy.deepcopy(net).float()
        sd = {k: f32(v) for k, v in net.state_dict().items()}
        with torch.inference_mode():
            cache = net.robot_cache(chain_tensors(pack([chain]), dtype=torch.float32))
        self.mask = cache.mask[0].numpy().astype(np.float32)                       # (9,)
        self.valid = cache.valid[0].numpy()
        self.keys = [f32(k[0]) for k in cache.keys]                                 # (h, L_r, dh)
        self.values = [f32(v[0]) for v in cache.values]
        self.cond_part = f32(cache.cond_part[0])                                    # (cond,)
        self.q_w, self.q_b = sd["query_in.weight"].T.copy(), sd["query_in.bias"]
        self.layers = []
        for i in range(c.n_layers):
            p = f"encoder.layers.{i}."
            self.layers.append(dict(
                g1=sd[p + "norm1.weight"], b1=sd[p + "norm1.bias"], g2=sd[p + "norm2.weight"], b2=sd[p + "norm2.bias"],
                w_in=sd[p + "self_attn.in_proj_weight"].T.copy(), b_in=sd[p + "self_attn.in_proj_bias"],
                w_o=sd[p + "self_attn.out_proj.weight"].T.copy(), b_o=sd[p + "self_attn.out_proj.bias"],
                w1=sd[p + "linear1.weight"].T.copy(), c1=sd[p + "linear1.bias"],
                w2=sd[p + "linear2.weight"].T.copy(), c2=sd[p + "linear2.bias"]))
        self.gn, self.bn = sd["encoder.norm.weight"], sd["encoder.norm.bias"]
        self.cond_wq = sd["cond.0.weight"][:, -self.d:].T.copy()                    # (d, cond)
        self.ada_w, self.ada_b = sd["ada.weight"].T.copy(), sd["ada.bias"]
        self.x_w, self.x_b = sd["x_in.weight"].T.copy(), sd["x_in.bias"]
        self.head = [(sd[f"blocks.{i}.mlp.0.weight"].T.copy(), sd[f"blocks.{i}.mlp.0.bias"],
                      sd[f"blocks.{i}.mlp.2.weight"].T.copy(), sd[f"blocks.{i}.mlp.2.bias"]) for i in range(self.blocks)]
        self.out_w, self.out_b = sd["out.weight"].T.copy(), sd["out.bias"]
        self.key_bias = np.where(self.valid, 0.0, -np.inf).astype(np.float32)            # (L_r,)
        self.scale = np.float32(1.0 / math.sqrt(self.d // self.n_heads))
        self._q = {}  # id of a large matrix -> its int8 form

    def _mm(self, x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
        """`x @ w + b` for one of the large matrices, as the kernels compute it (float32, or int8 weights)."""
        lead = x.shape[:-1]
        x2 = x.reshape(-1, x.shape[-1])
        kind = self.kernel(x2.shape[0])
        if kind == "int8+int8" and (w.shape[0] % 4 or w.shape[1] % 16):
            kind = AVX2_RULE(x2.shape[0])
        if kind == "float32":
            return x @ w + b
        if id(w) not in self._q:
            self._q[id(w)] = _int8_columns(w)
        q, s = self._q[id(w)]
        if kind == "int8+int8":
            xq, sx = _int8_rows(x2)
            y = (xq @ q).astype(np.float32) * (sx * s) + b
        elif kind == "int8+int16":
            xq, sx = _int16_rows(x2)
            y = (xq @ q).astype(np.float32) * (sx * s) + b
        else:
            y = x2 @ (q.astype(np.float32) * s) + b
        return y.astype(np.float32).reshape(*lead, -1)

    def modulation(self, Tc: np.ndarray) -> np.ndarray:
        """AdaLN modulation `(B, n_mod)` for canonical targets `Tc (B,4,4)`."""
        B, h, d = Tc.shape[0], self.n_heads, self.d
        dh = d // h
        T = Tc.astype(np.float32)
        x = np.concatenate([T[:, :3, 3], _rot6d(T[:, :3, :3])], axis=1) @ self.q_w + self.q_b     # (B, d)
        for L, K, V in zip(self.layers, self.keys, self.values):
            y = self._mm(_ln(x, L["g1"], L["b1"]), L["w_in"], L["b_in"])                                  # (B, 3d)
            q, k, v = y[:, :d].reshape(B, h, dh), y[:, d:2 * d].reshape(B, h, dh), y[:, 2 * d:].reshape(B, h, dh)
            s_r = np.einsum("bhd,hkd->bhk", q, K) * self.scale + self.key_bias                    # (B, h, L_r)
            s_q = (q * k).sum(-1, keepdims=True) * self.scale                                     # (B, h, 1)
            m = np.maximum(s_r.max(-1, keepdims=True), s_q)
            e_r, e_q = np.exp(s_r - m), np.exp(s_q - m)
            att = (np.einsum("bhk,hkd->bhd", e_r, V) + e_q * v) / (e_r.sum(-1, keepdims=True) + e_q)
            x = x + self._mm(att.reshape(B, d), L["w_o"], L["b_o"])
            x = x + self._mm(_gelu_exact(self._mm(_ln(x, L["g2"], L["b2"]), L["w1"], L["c1"])), L["w2"], L["c2"])
        hq = _ln(x, self.gn, self.bn)
        pre = self._mm(hq, self.cond_wq, self.cond_part)
        cond = pre / (np.float32(1.0) + np.exp(-pre))                                             # SiLU
        return self._mm(cond, self.ada_w, self.ada_b)

    def __call__(self, Tc: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Normalised joints `(B,S,9)` for canonical targets `Tc (B,4,4)` and noise `z (B,S,9)`."""
        W = self.W
        ada = self.modulation(Tc)[:, None, :]                                                     # (B, 1, n_mod)
        z = z.astype(np.float32) * self.mask
        h = z @ self.x_w + self.x_b
        for i, (w1, b1, w2, b2) in enumerate(self.head):
            o = 3 * i * W
            y = _ln(h, eps=1e-6) * (np.float32(1.0) + ada[..., o + W:o + 2 * W]) + ada[..., o:o + W]
            h = h + ada[..., o + 2 * W:o + 3 * W] * self._mm(_gelu_tanh(self._mm(y, w1, b1)), w2, b2)
        o = 3 * self.blocks * W
        y = _ln(h, eps=1e-6) * (np.float32(1.0) + ada[..., o + W:o + 2 * W]) + ada[..., o:o + W]
        return (z + y @ self.out_w + self.out_b) * self.mask
