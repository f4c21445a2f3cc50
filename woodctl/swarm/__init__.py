"""Swarm optimizers of the paper (its sections 2.3-2.5), population-batched and seeded (numpy only).

::

    from woodctl.swarm import minimize, SwarmResult, METHODS
    res = minimize(objective, lower, upper, method="goldspso", particles=50,
                   iterations=300, seed=1, runs=None, coords="centered", params=None)

``objective(X)`` gets ``X`` of shape (R, N, D) (R runs advancing together, N
particles, D dimensions) and returns (R, N); the only Python loop is over
iterations.  Methods, one module each: ``pso`` (basic PSO), ``spso`` (simpler
PSO), ``cfpso`` (constriction factor), ``goldsa`` (golden sine), ``goldspso``
(the paper's GoldS-PSO); the shared run loop is in ``_core``.  The parameter
values and where each comes from, the update coordinates, the randomness, the
stopping rule and lazy objectives: ``docs/swarm.md``.
"""

from __future__ import annotations

from ._core import SwarmResult
from .api import METHODS, default_params, get_method, minimize
from .goldspso import circle_map, circle_sequence, s_curve_inertia
from .pso import constriction
from .spso import linear_inertia

__all__ = [
    "minimize",
    "SwarmResult",
    "METHODS",
    "default_params",
    "get_method",
    "circle_map",
    "circle_sequence",
    "s_curve_inertia",
    "linear_inertia",
    "constriction",
]
