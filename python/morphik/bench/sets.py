"""The robots the paper evaluates on: the zoo's held-out synthetic robots and the real catalogue, as canonical
chains packed together (so every DoF goes through the C++ core in one call per chunk)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..robot.chain import PackedChains, pack
from ..errors import InvalidArgument

__all__ = ["DOFS", "RobotSet", "heldout_set", "real_set"]

DOFS = (6, 7, 8, 9)


@dataclass
class RobotSet:
    """Canonical chains of one robot group, packed, with a name per robot."""

    group: str  # "Heldout" or "Real"
    chains: PackedChains
    names: list

    def __len__(self) -> int:
        return len(self.chains)

    @property
    def dof(self) -> np.ndarray:
        """(R,) joints per robot."""
        return self.chains.dof

    def subset(self, index: np.ndarray) -> "RobotSet":
        """The robots at `index`."""
        index = np.asarray(index)
        return RobotSet(self.group, self.chains.subset(index), [self.names[i] for i in index])

    def per_class(self, count: Optional[int]) -> "RobotSet":
        """The first `count` robots of each DoF class (all with None)."""
        if count is None:
            return self
        keep = np.concatenate([np.flatnonzero(self.dof == d)[:count] for d in DOFS])
        return self.subset(np.sort(keep))


def heldout_set(per_class: int = 200, dofs: Sequence[int] = DOFS, seed: int = 0) -> RobotSet:
    """The held-out synthetic robots: indices 0..per_class-1 of each DoF class (the zoo's held-out split,
    generated directly: robot (dof, index) does not depend on the zoo's size)."""
    from ..robots import zoo

    if per_class > zoo.HELDOUT_PER_CLASS:
        raise InvalidArgument(f"at most {zoo.HELDOUT_PER_CLASS} held-out robots per class, got {per_class}")
    parts, names = [], []
    for d in dofs:
        parts.append(zoo.generate_packed(int(d), per_class, seed=seed, start=0))
        names += [f"zoo-{d}-{i}" for i in range(per_class)]
    return RobotSet("Heldout", PackedChains.concatenate(parts), names)


def real_set(dofs: Sequence[int] = DOFS, names: Optional[Sequence[str]] = None, progress: bool = False) -> RobotSet:
    """The real catalogue (`morphik.robots.real`), canonical chains packed."""
    from .. import robots

    entries = [robots.get(n) for n in names] if names else robots.catalogue(dofs)
    it = entries
    if progress:
        from tqdm import tqdm

        it = tqdm(entries, desc="real robots", unit="robot", leave=False)
    chains = [e.chain().canonical().chain for e in it]
    return RobotSet("Real", pack(chains), [e.name for e in entries])
