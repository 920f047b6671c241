"""Calls timed taking turns: a warm-up of each, then rounds whose order alternates (forwards, then backwards).

These machines are shared and noisy, so a ratio of two timings means something only where both were measured in
the same stretch of time. The batch timings of `morphik precision` (batches on one solver), `morphik seed-budget`
and `scripts/batch_ratio.py` (solvers on one batch) go through here; single-target timings interleave per target
in their own loops (`seed-budget`, `scripts/speed_order.py`, `scripts/single_target.py`).
"""
from __future__ import annotations

import time
from typing import Callable, Hashable, Mapping, TypeVar

from ..errors import InvalidArgument

__all__ = ["taking_turns"]

K = TypeVar("K", bound=Hashable)
R = TypeVar("R")


def taking_turns(calls: Mapping[K, Callable[[], R]], rounds: int = 3) -> tuple[dict[K, list[float]], dict[K, R]]:
    """Call each of `calls` once to warm up, then `rounds` times each, in the given order in even rounds and in
    the reverse order in odd ones: (seconds of each call per round, each call's result of the first timed round)."""
    if rounds < 1:
        raise InvalidArgument(f"rounds must be at least 1, got {rounds}")
    order = list(calls)
    for k in order:
        calls[k]()
    times: dict = {k: [] for k in order}
    first: dict = {}
    for r in range(rounds):
        for k in (order if r % 2 == 0 else order[::-1]):
            t0 = time.perf_counter()
            out = calls[k]()
            times[k].append(time.perf_counter() - t0)
            if r == 0:
                first[k] = out
    return times, first
