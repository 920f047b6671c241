"""The importers as free functions (in the manner of pytorch_kinematics' `build_chain_from_urdf`):
`chain_from_urdf`, `chain_from_pinocchio`, and `import_chain`, what `Solver` runs (the model too, and the DoF check).

They sit above `chain` and `pinocchio_import`: the importer reads the model into plain arrays, `Chain.from_*`
builds the chain from them, and these functions call those, so no import runs back up.
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Optional

import numpy as np

from .chain import MAX_DOF, MIN_DOF, Chain
from ..errors import InvalidChain
from .pinocchio import MimicJoints, as_mimic_map, label, load_urdf, urdf_mimic_joints

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

__all__ = ["chain_from_pinocchio", "chain_from_urdf", "import_chain"]


def chain_from_pinocchio(model: "pinocchio.Model", tip: str, base: Optional[str] = None,
                         q_ref: Optional[np.ndarray] = None, *, name: Optional[str] = None,
                         mimic_joints: MimicJoints = ()) -> Chain:
    """`Chain.from_pinocchio` as a free function (arguments and errors: `pinocchio_import.chain_parts_from_pinocchio`)."""
    return Chain.from_pinocchio(model, tip, base=base, q_ref=q_ref, name=name, mimic_joints=mimic_joints)


def chain_from_urdf(path: str, tip: str, base: Optional[str] = None) -> Chain:
    """`Chain.from_urdf` as a free function (arguments and errors: `pinocchio_import.chain_parts_from_urdf`)."""
    return Chain.from_urdf(path, tip, base=base)


def import_chain(source: Any, tip: str, base: Optional[str] = None, q_ref: Optional[np.ndarray] = None, *,
                 name: Optional[str] = None, dof: Optional[tuple[int, int]] = None,
                 mimic_joints: MimicJoints = ()) -> tuple["pinocchio.Model", "Chain"]:
    """The Pinocchio model and the base -> tip chain of `source`, with every check of every entry point.

    This is what `Solver(model_or_path, tip, base)` runs: a URDF path and a `pinocchio.Model` go through the
    same checks, so neither skips one.

    Args:
        source: a URDF path (str or os.PathLike; read by `load_urdf`, its `<mimic>` tags applied), or a
            `pinocchio.Model` (mimic joints known only if it was built with `mimic=True`, or via `mimic_joints`).
        tip, base, q_ref, name, mimic_joints: as for `chain_from_pinocchio`.
        dof: (lowest, highest) joint count allowed; default `(MIN_DOF, MAX_DOF)`, what the model handles.

    Returns:
        `(model, chain)`: the model (read from the file for a path; `source` itself otherwise) and its chain.

    Raises:
        URDFNotFound, InvalidURDF: the path is missing or unreadable.
        UnknownFrame, InvalidChain, UnsupportedJoint: as for `chain_from_pinocchio`; also `InvalidChain` for a
            chain with a joint count outside `dof`.
    """
    lo, hi = (MIN_DOF, MAX_DOF) if dof is None else dof
    mimic = as_mimic_map(mimic_joints)
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        model = load_urdf(path)
        mimic = {**urdf_mimic_joints(path), **mimic}
        name = label(path, base, tip) if name is None else name
    else:
        model = source
    chain = Chain.from_pinocchio(model, tip, base=base, q_ref=q_ref, name=name, mimic_joints=mimic)
    if not lo <= chain.n <= hi:
        raise InvalidChain(f"the chain {base or 'universe'} -> {tip} has {chain.n} joints "
                           f"({', '.join(chain.joint_names or [])}); morphik's model handles {lo} to {hi}. "
                           f"Pick a base or tip that gives {lo}-{hi} joints")
    return model, chain
