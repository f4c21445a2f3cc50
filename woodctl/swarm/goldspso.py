"""GoldS-PSO (the paper's section 2.4): SPSO + Circle-map initialisation +
S-curve inertia + the golden-sine position update with acceleration factor.

* Initial population, eq. (23): for each run and dimension a Circle-map
  sequence ``k(i+1) = mod(k(i) + 0.2 - (0.5 / 2 pi) sin(2 pi k(i)), 1)`` over
  the particle index i, ``k(1)`` U[0, 1); position = lower + k (upper - lower).
* Inertia, eq. (24): ``omega = w_min + (w_max - w_min)(1 + tanh(2 - 4 iter/iter_max)) / 2``.
* Position update, eq. (30)::

      X <- lam (omega X + c1 |sin R1| (P - X) - c2 R2 sin R1 |x1 G - x2 X|)

  ``R1`` U[0, 2 pi), ``R2`` U[0, pi), by default one draw per particle per
  iteration (``random_per``, as Gold-SA); ``x1``, ``x2`` as Gold-SA
  (golden-section narrowing after every evaluated point).
* Step 5: positions clamped to the box; eq. (19): personal bests replaced on
  strict improvement.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from ._core import SwarmState
from .goldsa import GoldenMethod, golden_sine_term

__all__ = ["GoldSPSO", "circle_map", "circle_sequence", "s_curve_inertia"]

_C = 0.5 / (2.0 * math.pi)


def circle_map(k: np.ndarray | float) -> np.ndarray:
    """One step of the Circle map, eq. (23): ``mod(k + 0.2 - (0.5/2pi) sin(2 pi k), 1)``."""
    k = np.asarray(k, dtype=float)
    return np.mod(k + 0.2 - _C * np.sin(2.0 * math.pi * k), 1.0)


def circle_sequence(k1: np.ndarray | float, n: int) -> np.ndarray:
    """``n`` terms ``k(1..n)`` of the Circle map from ``k1``; shape ``(n,) + shape(k1)``.

    The recursion runs over the sequence index (``n - 1`` steps); each step is
    one array operation over every start value (all runs and dimensions).
    """
    k1 = np.asarray(k1, dtype=float)
    out = np.empty((n,) + k1.shape)
    if n:
        out[0] = k1
    for i in range(1, n):
        out[i] = circle_map(out[i - 1])
    return out


def s_curve_inertia(it: float, it_max: float, w_min: float, w_max: float) -> float:
    """S-curve inertia weight, eq. (24)."""
    return w_min + (w_max - w_min) * (1.0 + math.tanh(2.0 - 4.0 * it / it_max)) / 2.0


class GoldSPSO(GoldenMethod):
    """GoldS-PSO, eq. (23), (24), (30), (19) and Step 5."""

    name = "goldspso"
    defaults: ClassVar[dict[str, Any]] = {
        "c1": 1.0,
        "c2": 1.0,
        "lam": 0.7298,
        "w_max": 0.9,
        "w_min": 0.4,
        "a0": -math.pi,
        "b0": math.pi,
        "random_per": "particle",
    }

    def init_positions(self, st: SwarmState, rng: np.random.Generator) -> None:
        k1 = rng.random((st.R, st.D))
        k = circle_sequence(k1, st.N)  # (N, R, D)
        span = np.subtract(st.hi, st.lo)
        np.multiply(k.transpose(1, 0, 2), span, out=st.Z)
        st.Z += st.lo

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:
        p: dict[str, Any] = st.params
        lam = p["lam"]
        w = s_curve_inertia(it, st.T, p["w_min"], p["w_max"])
        b = golden_sine_term(st, rnd[0], rnd[1])  # U2 sin R1 |x1 G - x2 X|
        d = st.buf[1]
        np.subtract(st.P, st.Z, out=d)  # P - X
        d *= rnd[2]  # |sin R1| (P - X)
        d *= lam * p["c1"]
        st.Z *= lam * w
        st.Z += d
        b *= lam * p["c2"] * math.pi  # R2 = pi U2
        st.Z -= b
