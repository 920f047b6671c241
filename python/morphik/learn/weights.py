"""The one-step prior's weights in the file format C++ reads: safetensors with the model config as metadata.

Layout (docs/WEIGHTS.md, cpp/include/morphik/weights.hpp): an 8-byte little-endian header size N, N bytes of
JSON (padded with spaces to a multiple of 8), then the tensors' bytes. The JSON maps each torch state-dict name to
`{"dtype": "F16" | "F32", "shape": [...], "data_offsets": [begin, end]}` and `"__metadata__"` to
`{"format": "morphik-onestep", "format_version": "1", "model_config": "<OneStepConfig as JSON>"}`. Tensors keep
torch's layout ((out, in) matrices); the C++ side re-lays them for its kernels. Any safetensors reader opens it.

`models/morphik-cpu-fast.safetensors` is the shipped checkpoint's export (F16, the checkpoint's own precision, so
the two hold the same numbers; tests/test_weights.py checks it), written by `python -m morphik.learn.weights`.
"""
from __future__ import annotations

import json
import os
import struct
import sys
from pathlib import Path
from typing import Any, Union

import numpy as np

from .._files import atomic_write
from ..errors import CheckpointError, InvalidArgument

__all__ = ["FORMAT", "FORMAT_VERSION", "weights_bytes", "save_weights", "read_weights", "export_checkpoint",
           "weights_path_of"]

FORMAT = "morphik-onestep"
FORMAT_VERSION = "1"
_DTYPES = {"F16": np.dtype("<f2"), "F32": np.dtype("<f4")}


def weights_bytes(state: dict, config: dict, dtype: str = "F32") -> bytes:
    """The file's bytes for a one-step network's state dict `state` (torch tensors or arrays) and its config dict."""
    if dtype not in _DTYPES:
        raise InvalidArgument(f"dtype must be one of {sorted(_DTYPES)}, got {dtype!r}")
    if config.get("kind", "onestep") != "onestep":
        raise CheckpointError(f"C++ runs one-step networks only; this network is of kind {config.get('kind')!r}")
    header: dict[str, Any] = {"__metadata__": {"format": FORMAT, "format_version": FORMAT_VERSION,
                                               "model_config": json.dumps(dict(config), sort_keys=True)}}
    blobs, offset = [], 0
    for name in sorted(state):
        v = state[name]
        a = np.asarray(v.detach().cpu().float().numpy() if hasattr(v, "detach") else v, dtype=np.float32)
        b = np.ascontiguousarray(a.astype(_DTYPES[dtype])).tobytes()
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        blobs.append(b)
        offset += len(b)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def save_weights(net: Any, path: Union[str, os.PathLike], dtype: str = "F32") -> Path:
    """Write a one-step network (`OneStepIK`) in the C++ weights format (atomically)."""
    data = weights_bytes(net.state_dict(), net.config_dict(), dtype)
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def read_weights(path: Union[str, os.PathLike]) -> tuple[dict, dict[str, np.ndarray]]:
    """(model config, {name: float32 array}) of a weights file; `CheckpointError` if it is not one."""
    raw = Path(path).read_bytes()
    try:
        (n,) = struct.unpack("<Q", raw[:8])
        header = json.loads(raw[8:8 + n])
        meta = header.pop("__metadata__")
        if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
            raise CheckpointError(f"format {meta.get('format')!r} version {meta.get('format_version')!r}")
        config = json.loads(meta["model_config"])
        body = memoryview(raw)[8 + n:]
        tensors = {}
        for name, t in header.items():
            b, e = t["data_offsets"]
            tensors[name] = np.frombuffer(body[b:e], dtype=_DTYPES[t["dtype"]]).astype(np.float32).reshape(t["shape"])
    except (ValueError, KeyError, struct.error) as e:
        raise CheckpointError(f"'{path}' is not a morphik weights file: {e}") from None
    return config, tensors


def weights_path_of(checkpoint: Union[str, os.PathLike]) -> Path:
    """The weights file beside a checkpoint: `<name>.safetensors` for `<name>.pt`."""
    return Path(checkpoint).with_suffix(".safetensors")


def export_checkpoint(checkpoint: Union[str, os.PathLike], out: Union[str, os.PathLike, None] = None) -> Path:
    """Export a one-step checkpoint's EMA weights in their stored precision (F16 for the shipped export)."""
    import torch

    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    ema = ck["ema"]
    dtype = "F16" if all(v.dtype == torch.float16 for v in ema.values() if v.is_floating_point()) else "F32"
    data = weights_bytes(ema, ck["model_config"], dtype)
    out = weights_path_of(checkpoint) if out is None else Path(out)
    return atomic_write(out, lambda tmp: Path(tmp).write_bytes(data))


if __name__ == "__main__":  # python -m morphik.learn.weights [checkpoint.pt [out.safetensors]]
    from .checkpoint import default_checkpoint_path

    src = sys.argv[1] if len(sys.argv) > 1 else default_checkpoint_path()
    print(export_checkpoint(src, sys.argv[2] if len(sys.argv) > 2 else None))
