"""Golden sine algorithm (Gold-SA, Tanyildizi & Demir 2017), eq. (25)–(28)::

    X <- X |sin R1| - R2 sin R1 |x1 G - x2 X|

``R1`` U[0, 2 pi), ``R2`` U[0, pi), drawn independently, by default once per
particle per iteration (``random_per="particle"``, as Tanyildizi & Demir's
reference code does; ``"component"`` draws them per particle and dimension);
``G`` is
the best point found so far (Gold-SA keeps no personal bests).  ``x1``, ``x2``
are the golden-section coefficients of eq. (26)–(27) whose interval
``[a, b]``, starting at ``[-pi, pi]``, narrows after every evaluated point as
described in :class:`woodctl.swarm.golden.GoldenSection`.  Positions start
uniform in the box and are clamped to it after each move.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from ._core import Method, SwarmState
from .golden import TAU, GoldenSection

__all__ = ["GoldSA", "GoldenMethod", "GoldenSection", "TAU", "golden_sine_term"]

_TWO_PI = 2.0 * math.pi


def golden_sine_term(st: SwarmState, s: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """``U2 sin R1 |x1 G - x2 X|`` into ``st.buf[0]`` (returned), from ``s = sin R1`` and ``u2``.

    The factor pi of ``R2 = pi u2`` is left to the callers (they fold it into
    their constants).  ``s``, ``u2`` have shape (R, N, 1) (one draw per
    particle) or (R, N, D) (per component).  ``sin R1`` comes precomputed,
    once per block of iterations, by :meth:`GoldenMethod.prepare_block`.
    """
    b = st.buf[0]
    np.multiply(st.Z, st.x2, out=b)
    np.subtract(st.x1 * st.G, b, out=b)  # x1 G - x2 X
    np.abs(b, out=b)
    b *= u2
    b *= s
    return b


class GoldenMethod(Method):
    """Shared by Gold-SA and GoldS-PSO: R1, R2 per particle or per component."""

    n_random = 2
    uses_golden = True
    choices: ClassVar[dict[str, tuple[str, ...]]] = {"random_per": ("particle", "component")}

    def random_shape(self, st: SwarmState) -> tuple[int, ...]:
        per_dim = st.D if st.params.get("random_per") == "component" else 1
        return (self.n_random, st.R, st.N, per_dim)

    def prepared_shape(self, st: SwarmState) -> tuple[int, ...]:
        return (3, st.R, st.N, st.D)

    def prepare_block(self, st: SwarmState, drawn: np.ndarray, out: np.ndarray) -> None:
        """Rows of an iteration: ``sin R1`` (``R1 = 2 pi u1``), ``u2``, ``|sin R1|``, each (R, N, D).

        Per-particle draws are broadcast over the dimensions here, once per
        block: the update then runs on same-shape arrays only.
        """
        s = drawn[:, 0]
        s *= _TWO_PI
        np.sin(s, out=s)
        out[:, 0] = s
        out[:, 1] = drawn[:, 1]
        np.abs(out[:, 0], out=out[:, 2])


class GoldSA(GoldenMethod):
    """Gold-SA, eq. (25) with the golden-section coefficients of eq. (26)–(28)."""

    name = "goldsa"
    defaults: ClassVar[dict[str, Any]] = {"a0": -math.pi, "b0": math.pi, "random_per": "particle"}
    uses_pbest = False

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:
        b = golden_sine_term(st, rnd[0], rnd[1])
        st.Z *= rnd[2]  # X |sin R1|
        b *= math.pi  # R2 = pi U2
        st.Z -= b
