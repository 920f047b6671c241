"""The solver's default numbers, read once from the C++ `morphik::SolverOptions` (`_core.solver_defaults()`):
the one source that `SolverOptions`, the module constants of `morphik.solve.solver`, `Polisher` and
`DEFAULT_DAMPING` read, so the Python and C++ solvers cannot disagree."""
from __future__ import annotations

import morphik._core as _core

__all__ = ["SOLVER_DEFAULTS"]

SOLVER_DEFAULTS: dict = _core.solver_defaults()
