"""Velocity-based particle swarms: basic PSO and constriction-factor PSO.

Basic PSO (Kennedy & Eberhart 1995; the paper's eq. 20–21 with omega = 1)::

    V <- V + c1 r1 (P - X) + c2 r2 (G - X),   V clamped to [-vmax, vmax]
    X <- X + V

CFPSO (Clerc & Kennedy 2002, constriction type 1'')::

    V <- chi [V + c1 r1 (P - X) + c2 r2 (G - X)],   V clamped to [-vmax, vmax]
    X <- X + V,    chi = 2 / |2 - phi - sqrt(phi^2 - 4 phi)|,  phi = c1 + c2 > 4

``r1``, ``r2`` are U[0, 1) per particle and dimension.  ``vmax`` is
``vmax_frac`` times the box width ``upper - lower`` in each dimension: 0.2 for
basic PSO (the "10-20 % of the dynamic range" of early PSO, Eberhart & Shi
2001), 0.5 for CFPSO (Vmax = Xmax for a range [-Xmax, Xmax], Eberhart & Shi
2000).
Velocities start uniform in ``[-vmax, vmax]``, positions uniform in the box;
after each move positions are clamped to the box (velocity kept).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from ..errors import UsageError
from ._core import Method, SwarmState, cognitive_social

__all__ = ["BasicPSO", "CFPSO", "constriction"]


def constriction(phi: float) -> float:
    """Clerc–Kennedy constriction coefficient ``chi = 2 / |2 - phi - sqrt(phi^2 - 4 phi)|`` (phi > 4)."""
    if not phi > 4.0:
        raise UsageError(f"CFPSO needs phi = c1 + c2 > 4, got phi={phi!r}")
    return 2.0 / abs(2.0 - phi - math.sqrt(phi * phi - 4.0 * phi))


class _VelocityPSO(Method):
    uses_velocity = True
    n_random = 2

    def _check(self, p: dict[str, Any]) -> None:
        if not p["vmax_frac"] > 0:
            raise UsageError(f"{self.name} parameter vmax_frac must be > 0, got {p['vmax_frac']!r}")

    def init_velocity(self, st: SwarmState, rng: np.random.Generator) -> None:
        super().init_velocity(st, rng)
        st.vmax_lo = -st.vmax

    def _move(self, st: SwarmState) -> None:
        V = st.V
        np.clip(V, st.vmax_lo, st.vmax, out=V)
        st.Z += V


class BasicPSO(_VelocityPSO):
    """Basic PSO: eq. (20)–(21) with inertia weight omega = 1, velocity clamp."""

    name = "pso"
    defaults: ClassVar[dict[str, Any]] = {"c1": 2.0, "c2": 2.0, "w": 1.0, "vmax_frac": 0.2}

    def resolve(self, params: dict[str, Any]) -> dict[str, Any]:
        self._check(params)
        return params

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:
        t = cognitive_social(st, rnd)
        w = st.params["w"]
        if w != 1.0:
            st.V *= w
        st.V += t
        self._move(st)


class CFPSO(_VelocityPSO):
    """Constriction-factor PSO (Clerc & Kennedy 2002)."""

    name = "cfpso"
    defaults: ClassVar[dict[str, Any]] = {"c1": 2.05, "c2": 2.05, "vmax_frac": 0.5}

    def resolve(self, params: dict[str, Any]) -> dict[str, Any]:
        self._check(params)
        phi = float(params["c1"]) + float(params["c2"])
        params = dict(params)
        params["phi"] = phi
        if "chi" not in params:
            params["chi"] = constriction(phi)
        return params

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:
        t = cognitive_social(st, rnd)
        st.V += t
        st.V *= st.params["chi"]
        self._move(st)
