"""Thread counts of torch and of the C++ core, set for a block of code.

Small batches run fastest on one thread: a thread pool's spin-up costs more than it saves, and on a busy
machine (a training run holding a core) torch's pool stalls waiting for the second core.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Optional

__all__ = ["threads", "set_threads", "get_threads"]


def get_threads() -> tuple[int, int]:
    """The current (torch, C++ core) thread counts."""
    import torch

    import morphik._core as _core

    return torch.get_num_threads(), _core.get_num_threads()


def set_threads(n: Optional[int], core: bool = True) -> tuple[int, int]:
    """Set torch's (and with `core`, the C++ core's) thread count to `n` for good; None or 0 leaves them.

    Returns the previous (torch, core) counts (core: -1 when `core` is False).
    """
    import torch

    old_torch = torch.get_num_threads()
    old_core = -1
    if core:
        import morphik._core as _core

        old_core = _core.get_num_threads()
    if n:
        if n != old_torch:
            torch.set_num_threads(int(n))
        if core and n != old_core:
            import morphik._core as _core

            _core.set_num_threads(int(n))
    return old_torch, old_core


@contextmanager
def threads(n: Optional[int], core: bool = True) -> Iterator[None]:
    """Run the block with `n` torch threads (and `n` C++ threads with `core`), then restore the old counts.

    `n` None or 0 leaves the settings alone. Usage: `with threads(1): solver.solve(T)`.
    """
    if not n:
        yield
        return
    old_torch, old_core = set_threads(n, core=core)
    try:
        yield
    finally:
        import torch

        if torch.get_num_threads() != old_torch:
            torch.set_num_threads(old_torch)
        if core:
            import morphik._core as _core

            if _core.get_num_threads() != old_core:
                _core.set_num_threads(old_core)
