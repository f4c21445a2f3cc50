"""Benchmark functions F1-F8 of the paper's Table 2, batched (numpy only).

The standard definitions of Yao, Liu & Lin, "Evolutionary programming made
faster", IEEE Trans. Evol. Comput. 3(2), 1999, where the paper's ranges and
optima come from (its extracted table is garbled).  Every function takes
``x`` of shape ``(..., N, D)`` and returns ``(..., N)``.  The table of
functions, ranges and optima, and Ackley's floating-point optimum:
``docs/swarm.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "sphere",
    "schwefel_222",
    "schwefel_221",
    "step",
    "quartic_noise",
    "ackley",
    "griewank",
    "penalized2",
    "penalty_u",
    "Benchmark",
    "BENCHMARKS",
    "FUNCTIONS",
    "make_objective",
]

_TWO_PI = 2.0 * math.pi
_THREE_PI = 3.0 * math.pi


def _arr(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim < 1:
        raise ValueError(f"benchmark input must have a last axis of dimensions, got shape {x.shape}")
    return x


def _batched(func: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
    """Let ``func`` (written for ``(..., N, D)``) also take one point of shape (D,)."""

    def wrapper(x: np.ndarray, *args: object) -> np.ndarray:
        x = _arr(x)
        if x.ndim == 1:
            return func(x[None, :], *args)[0]
        return func(x, *args)

    wrapper.__name__ = func.__name__
    wrapper.__qualname__ = func.__qualname__
    wrapper.__doc__ = func.__doc__
    wrapper.__wrapped__ = func  # type: ignore[attr-defined]
    return wrapper


@_batched
def sphere(x: np.ndarray) -> np.ndarray:
    """F1, sphere: ``f(x) = sum_i x_i^2`` on ``[-100, 100]^D``; min 0 at x = 0.

    Parameters
    ----------
    x : array, shape (..., D)

    Returns
    -------
    array, shape (...)
    """
    x = _arr(x)
    return np.einsum("...i,...i->...", x, x)


@_batched
def schwefel_222(x: np.ndarray) -> np.ndarray:
    """F2, Schwefel 2.22: ``f(x) = sum_i |x_i| + prod_i |x_i|`` on ``[-10, 10]^D``; min 0 at 0.

    Shapes as :func:`sphere`.
    """
    a = np.abs(_arr(x))
    return a.sum(axis=-1) + a.prod(axis=-1)


@_batched
def schwefel_221(x: np.ndarray) -> np.ndarray:
    """F3, Schwefel 2.21: ``f(x) = max_i |x_i|`` on ``[-100, 100]^D``; min 0 at 0.

    Shapes as :func:`sphere`.
    """
    x = _arr(x)
    # max|x| = max(max x, -min x): no temporary |x| array; + 0.0 turns -0.0 into 0.0
    m = np.maximum(x.max(axis=-1), -x.min(axis=-1))
    m += 0.0
    return m


@_batched
def step(x: np.ndarray) -> np.ndarray:
    """F4, step: ``f(x) = sum_i floor(x_i + 0.5)^2`` on ``[-100, 100]^D``.

    Minimum 0 on the whole cube ``[-0.5, 0.5)^D``.  Shapes as :func:`sphere`.
    """
    t = _arr(x) + 0.5
    np.floor(t, out=t)
    return np.einsum("...i,...i->...", t, t)


@_batched
def quartic_noise(x: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """F5, quartic with noise: ``f(x) = sum_i i*x_i^4 + U[0, 1)`` on ``[-1.28, 1.28]^D``.

    ``i`` runs from 1 to D.  One uniform draw per evaluated point (per
    ``x[..., :]`` row) from ``rng``; with ``rng=None`` the noise term is left
    out (the deterministic part only).  Minimum 0 (+ noise) at x = 0.

    Parameters
    ----------
    x : array, shape (..., D)
    rng : numpy.random.Generator or None
    """
    x = _arr(x)
    d = x.shape[-1]
    x2 = x * x
    x2 *= x2
    f = x2 @ np.arange(1.0, d + 1.0)
    if rng is not None:
        f += rng.random(f.shape)
    return f


@_batched
def ackley(x: np.ndarray) -> np.ndarray:
    """F6, Ackley on ``[-32, 32]^D``; min 0 at x = 0 (4.44e-16 in floats).

    ``f(x) = -20 exp(-0.2 sqrt(sum_i x_i^2 / D)) - exp(sum_i cos(2 pi x_i) / D) + 20 + e``.
    Shapes as :func:`sphere`.
    """
    x = _arr(x)
    d = x.shape[-1]
    s2 = np.einsum("...i,...i->...", x, x)
    c = np.multiply(x, _TWO_PI)
    np.cos(c, out=c)
    sc = c.sum(axis=-1)
    s2 *= 1.0 / d
    np.sqrt(s2, out=s2)
    s2 *= -0.2
    np.exp(s2, out=s2)
    sc *= 1.0 / d
    np.exp(sc, out=sc)
    return -20.0 * s2 - sc + 20.0 + math.e


@_batched
def griewank(x: np.ndarray) -> np.ndarray:
    """F7, Griewank on ``[-600, 600]^D``; min 0 at x = 0.

    ``f(x) = sum_i x_i^2 / 4000 - prod_i cos(x_i / sqrt(i)) + 1``, i = 1..D.
    Shapes as :func:`sphere`.
    """
    x = _arr(x)
    d = x.shape[-1]
    s2 = np.einsum("...i,...i->...", x, x)
    c = x * (1.0 / np.sqrt(np.arange(1.0, d + 1.0)))
    np.cos(c, out=c)
    return s2 * (1.0 / 4000.0) - c.prod(axis=-1) + 1.0


@_batched
def penalty_u(x: np.ndarray, a: float, k: float, m: int) -> np.ndarray:
    """Penalty ``u(x_i, a, k, m)`` summed over the last axis.

    ``u = k (x_i - a)^m`` for ``x_i > a``, ``0`` for ``-a <= x_i <= a``,
    ``k (-x_i - a)^m`` for ``x_i < -a``; returns ``sum_i u(x_i, a, k, m)``.
    ``m`` is a positive integer (evaluated by repeated multiplication).
    """
    t = np.abs(_arr(x)) - a
    np.maximum(t, 0.0, out=t)
    p = t.copy()
    for _ in range(int(m) - 1):
        p *= t
    return k * p.sum(axis=-1)


@_batched
def penalized2(x: np.ndarray) -> np.ndarray:
    """F8, generalized penalized function no. 2 on ``[-50, 50]^D``; min 0 at x = 1.

    ``f(x) = 0.1 { sin^2(3 pi x_1) + sum_{i=1}^{D-1} (x_i - 1)^2 [1 + sin^2(3 pi x_{i+1})]
    + (x_D - 1)^2 [1 + sin^2(2 pi x_D)] } + sum_{i=1}^{D} u(x_i, 5, 100, 4)``.
    Shapes as :func:`sphere`.
    """
    x = _arr(x)
    s = np.multiply(x, _THREE_PI)
    np.sin(s, out=s)
    s *= s  # sin^2(3 pi x_i), i = 1..D
    xm = x - 1.0
    xm *= xm  # (x_i - 1)^2
    xl = x[..., -1]
    sl = np.sin(_TWO_PI * xl)
    sl *= sl  # sin^2(2 pi x_D)
    s1 = s[..., 1:]
    s1 += 1.0
    inner = np.einsum("...i,...i->...", xm[..., :-1], s1)
    inner += s[..., 0]
    sl += 1.0
    inner += xm[..., -1] * sl
    inner *= 0.1
    # u(x, 5, 100, 4), reusing buffers
    t = np.abs(x, out=xm)
    t -= 5.0
    np.maximum(t, 0.0, out=t)
    t *= t
    return inner + 100.0 * np.einsum("...i,...i->...", t, t)


@dataclass(frozen=True)
class Benchmark:
    """One Table 2 function: its callable, search range and known minimum."""

    name: str  # "F1" ... "F8"
    title: str  # human name
    func: Callable[..., np.ndarray]
    lower: float
    upper: float
    minimum: float  # theoretical minimum value
    argmin: float  # the minimiser is argmin * ones(D)
    noisy: bool = False  # F5: takes an ``rng`` argument


BENCHMARKS: dict[str, Benchmark] = {
    "F1": Benchmark("F1", "sphere", sphere, -100.0, 100.0, 0.0, 0.0),
    "F2": Benchmark("F2", "Schwefel 2.22", schwefel_222, -10.0, 10.0, 0.0, 0.0),
    "F3": Benchmark("F3", "Schwefel 2.21", schwefel_221, -100.0, 100.0, 0.0, 0.0),
    "F4": Benchmark("F4", "step", step, -100.0, 100.0, 0.0, 0.0),
    "F5": Benchmark("F5", "quartic with noise", quartic_noise, -1.28, 1.28, 0.0, 0.0, noisy=True),
    "F6": Benchmark("F6", "Ackley", ackley, -32.0, 32.0, 0.0, 0.0),
    "F7": Benchmark("F7", "Griewank", griewank, -600.0, 600.0, 0.0, 0.0),
    "F8": Benchmark("F8", "penalized no. 2", penalized2, -50.0, 50.0, 0.0, 1.0),
}

FUNCTIONS: tuple[str, ...] = tuple(BENCHMARKS)


def make_objective(name: str, rng: np.random.Generator | int | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """Return the batch objective ``X (..., N, D) -> (..., N)`` for ``name``.

    For the noisy F5 the noise comes from ``rng`` (a Generator, or a seed for
    one), drawn per evaluation; the other functions ignore ``rng``.
    """
    try:
        bm = BENCHMARKS[name]
    except KeyError:
        raise ValueError(f"unknown benchmark function {name!r} (known: {', '.join(FUNCTIONS)})") from None
    if not bm.noisy:
        return bm.func
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def noisy(x: np.ndarray) -> np.ndarray:
        return bm.func(x, gen)

    noisy.__name__ = f"{bm.func.__name__}_seeded"
    return noisy
