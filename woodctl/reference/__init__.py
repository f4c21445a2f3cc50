"""CasADi/IPOPT references: the exact 3-5-3 timing optimum and the jerk-limited planner.

The only package of woodctl that imports CasADi (in :mod:`._casadi`).
:mod:`.ipopt353` solves the paper's 3-5-3 segment-time problem exactly;
:mod:`.jerk` plans jerk-limited time-optimal trajectories.  Derivations are in
``docs/reference.md``.
"""

from __future__ import annotations

from .ipopt353 import MAX_STARTS, SCREEN_LOG, SCREEN_N, U_GRID, ReferenceResult, plan_ipopt, solve_353
from .jerk import T_MIN, plan_jerk

__all__ = ["ReferenceResult", "solve_353", "plan_ipopt", "plan_jerk", "U_GRID", "SCREEN_N", "SCREEN_LOG",
           "MAX_STARTS", "T_MIN"]
