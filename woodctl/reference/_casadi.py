"""CasADi plumbing shared by the reference solvers: IPOPT options, the solver cache, status codes.

This package (``woodctl.reference``) is the only part of woodctl that imports CasADi.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

__all__ = ["ca", "IPOPT_BASE", "OK_STATUS", "CACHE"]

#: IPOPT options every reference solver starts from.
IPOPT_BASE: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.bound_relax_factor": 0.0,
}
#: IPOPT return statuses that are accepted (the exact check decides afterwards).
OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Solvers and grids built once per structure (number of joints, segments, intervals).
CACHE: dict[tuple, Any] = {}
