"""CasADi/IPOPT references: the exact 3-5-3 timing optimum and the jerk-limited planner.

The only package of woodctl that imports CasADi (in :mod:`._casadi`).
:mod:`.ipopt353` solves the paper's 3-5-3 segment-time problem exactly;
:mod:`.jerk` plans jerk-limited time-optimal trajectories.  Derivations are in
``docs/reference.md``.

Both return data (:class:`ReferenceResult`, :class:`JerkSolution`); the
planner (:mod:`woodctl.planner`) turns them into plans.
"""

from __future__ import annotations

from .ipopt353 import MAX_STARTS, SCREEN_LOG, SCREEN_N, U_GRID, ReferenceResult, ratios_353, solve_353
from .jerk import T_MIN, JerkSolution, solve_jerk

__all__ = [
    "ReferenceResult",
    "solve_353",
    "ratios_353",
    "JerkSolution",
    "solve_jerk",
    "U_GRID",
    "SCREEN_N",
    "SCREEN_LOG",
    "MAX_STARTS",
    "T_MIN",
]
