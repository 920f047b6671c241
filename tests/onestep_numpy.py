"""The one-step network's forward pass in NumPy: the reference the compiled `_OneStepForward` and the torch
model are held to in tests/test_fastpath.py (the package runs the C++ pass, `morphik.solve.fastpath`)."""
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


class NumpyOneStep:
    """The network's weights as float32 arrays and the robot's encoding by torch (`OneStepIK.robot_cache`), run
    by NumPy step by step as the torch model does: independent of the C++ encoding and kernels."""

    def __init__(self, net, chain):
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

    def modulation(self, Tc: np.ndarray) -> np.ndarray:
        """AdaLN modulation `(B, n_mod)` for canonical targets `Tc (B,4,4)`."""
        B, h, d = Tc.shape[0], self.n_heads, self.d
        dh = d // h
        T = Tc.astype(np.float32)
        x = np.concatenate([T[:, :3, 3], _rot6d(T[:, :3, :3])], axis=1) @ self.q_w + self.q_b     # (B, d)
        for L, K, V in zip(self.layers, self.keys, self.values):
            y = _ln(x, L["g1"], L["b1"]) @ L["w_in"] + L["b_in"]                                  # (B, 3d)
            q, k, v = y[:, :d].reshape(B, h, dh), y[:, d:2 * d].reshape(B, h, dh), y[:, 2 * d:].reshape(B, h, dh)
            s_r = np.einsum("bhd,hkd->bhk", q, K) * self.scale + self.key_bias                    # (B, h, L_r)
            s_q = (q * k).sum(-1, keepdims=True) * self.scale                                     # (B, h, 1)
            m = np.maximum(s_r.max(-1, keepdims=True), s_q)
            e_r, e_q = np.exp(s_r - m), np.exp(s_q - m)
            att = (np.einsum("bhk,hkd->bhd", e_r, V) + e_q * v) / (e_r.sum(-1, keepdims=True) + e_q)
            x = x + att.reshape(B, d) @ L["w_o"] + L["b_o"]
            x = x + _gelu_exact(_ln(x, L["g2"], L["b2"]) @ L["w1"] + L["c1"]) @ L["w2"] + L["c2"]
        hq = _ln(x, self.gn, self.bn)
        pre = self.cond_part + hq @ self.cond_wq
        cond = pre / (np.float32(1.0) + np.exp(-pre))                                             # SiLU
        return cond @ self.ada_w + self.ada_b

    def __call__(self, Tc: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Normalised joints `(B,S,9)` for canonical targets `Tc (B,4,4)` and noise `z (B,S,9)`."""
        W = self.W
        ada = self.modulation(Tc)[:, None, :]                                                     # (B, 1, n_mod)
        z = z.astype(np.float32) * self.mask
        h = z @ self.x_w + self.x_b
        for i, (w1, b1, w2, b2) in enumerate(self.head):
            o = 3 * i * W
            y = _ln(h, eps=1e-6) * (np.float32(1.0) + ada[..., o + W:o + 2 * W]) + ada[..., o:o + W]
            h = h + ada[..., o + 2 * W:o + 3 * W] * (_gelu_tanh(y @ w1 + b1) @ w2 + b2)
        o = 3 * self.blocks * W
        y = _ln(h, eps=1e-6) * (np.float32(1.0) + ada[..., o + W:o + 2 * W]) + ada[..., o:o + W]
        return (z + y @ self.out_w + self.out_b) * self.mask
