"""Simpler PSO (SPSO) of Hu & Li 2007: the velocity-free update of eq. (22)::

    X <- omega X + c1 r1 (P - X) + c2 r2 (G - X)

with ``r1``, ``r2`` U[0, 1) per particle and dimension and the inertia weight
decreasing linearly from ``w_max`` to ``w_min`` over the iterations
(``omega(iter) = w_max - (w_max - w_min) iter / iter_max``, iter = 1..iter_max).
Positions start uniform in the box and are clamped to it after each move.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ._core import Method, SwarmState, cognitive_social

__all__ = ["SPSO", "linear_inertia"]


def linear_inertia(it: float, it_max: float, w_min: float, w_max: float) -> float:
    """Linearly decreasing inertia ``w_max - (w_max - w_min) it / it_max``."""
    return w_max - (w_max - w_min) * (it / it_max)


class SPSO(Method):
    """Velocity-free PSO, eq. (22)."""

    name = "spso"
    defaults: ClassVar[dict[str, Any]] = {"c1": 2.0, "c2": 2.0, "w_max": 0.9, "w_min": 0.4}
    n_random = 2

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:
        p: dict[str, Any] = st.params
        w = linear_inertia(it, st.T, p["w_min"], p["w_max"])
        t = cognitive_social(st, rnd)
        st.Z *= w
        st.Z += t
