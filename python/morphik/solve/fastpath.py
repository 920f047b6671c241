"""The one-step model's forward pass on the CPU for one robot, without torch: `FastOneStep`.

At batch 1 the network is a few MFLOP, but torch's eager dispatch costs several microseconds per op and its
thread pool stalls when another process holds a core. `FastOneStep` reads the weights as float32 arrays and
the robot's cached encoding (`OneStepIK.robot_cache`) into the compiled `morphik._core._OneStepForward`
(Eigen, GIL released, large batches over the core's threads), so one call is the query token through the
encoder plus one head evaluation per sample. torch stays the path for training, bf16 and GPUs. A NumPy
implementation of the same pass is the test reference (tests/onestep_numpy.py); parity tests hold all three
to 1e-4.
"""
from __future__ import annotations

import copy

import numpy as np
import torch

from ..robot.chain import Chain, pack

__all__ = ["FastOneStep"]


class FastOneStep:
    """`OneStepIK` for one robot in float32: `fast(Tc (B,4,4), z (B,S,9)) -> x (B,S,9)` normalised joints, run
    by the compiled `_OneStepForward` (`self.cpp`); the float32 weight arrays it is built from stay as
    attributes (`cpp_arrays`)."""

    def __init__(self, net: torch.nn.Module, chain: Chain):
        import morphik._core as _core

        from ..learn.tokens import chain_tensors

        c = net.config
        self.n_heads, self.d, self.W = c.n_heads, c.d_model, c.head_width
        self.blocks = c.head_blocks
        f32 = lambda t: t.detach().float().cpu().numpy().copy()  # noqa: E731
        sd = {k: f32(v) for k, v in net.state_dict().items()}
        ch = chain_tensors(pack([chain]), dtype=torch.float32)
        if any(t.dtype != torch.float32 for t in net.parameters()):
            net = copy.deepcopy(net).float()  # a float32 copy: the caller's network is not changed in place
        with torch.inference_mode():
            cache = net.robot_cache(ch)
        self.mask = cache.mask[0].numpy().astype(np.float32)                       # (9,)
        valid = cache.valid[0].numpy()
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
        self.valid = valid
        self.cpp = _core._OneStepForward(**self.cpp_arrays())

    def cpp_arrays(self) -> dict:
        """The weights and the robot cache as `_core._OneStepForward`'s keyword arguments (layers, blocks stacked)."""
        st = lambda key, arrs: np.ascontiguousarray(np.stack([a[key] for a in arrs]))  # noqa: E731
        L = self.layers
        head = [dict(w1=w1, b1=b1, w2=w2, b2=b2) for w1, b1, w2, b2 in self.head]
        return dict(
            n_heads=self.n_heads, query_w=self.q_w, query_b=self.q_b,
            norm1_w=st("g1", L), norm1_b=st("b1", L), in_proj_w=st("w_in", L), in_proj_b=st("b_in", L),
            out_proj_w=st("w_o", L), out_proj_b=st("b_o", L), norm2_w=st("g2", L), norm2_b=st("b2", L),
            linear1_w=st("w1", L), linear1_b=st("c1", L), linear2_w=st("w2", L), linear2_b=st("c2", L),
            keys=np.ascontiguousarray(np.stack(self.keys)), values=np.ascontiguousarray(np.stack(self.values)),
            key_valid=self.valid, norm_w=self.gn, norm_b=self.bn, cond_w=self.cond_wq, cond_part=self.cond_part,
            ada_w=self.ada_w, ada_b=self.ada_b, x_w=self.x_w, x_b=self.x_b,
            mlp1_w=st("w1", head), mlp1_b=st("b1", head), mlp2_w=st("w2", head), mlp2_b=st("b2", head),
            out_w=self.out_w, out_b=self.out_b, mask=self.mask)

    def modulation(self, Tc: np.ndarray) -> np.ndarray:
        """AdaLN modulation `(B, n_mod)` for canonical targets `Tc (B,4,4)`."""
        return self.cpp.modulation(Tc)

    def __call__(self, Tc: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.cpp.forward(Tc, z)
