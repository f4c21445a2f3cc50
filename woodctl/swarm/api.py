"""``minimize``: the public entry point of :mod:`woodctl.swarm`."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from ..base.methods import COORDS, SWARM_METHODS
from ..errors import UsageError
from ._core import Method, SwarmResult, make_seed_sequence, run
from .goldsa import GoldSA
from .goldspso import GoldSPSO
from .pso import CFPSO, BasicPSO
from .spso import SPSO
from .stopping import StallRule

__all__ = ["minimize", "METHODS", "get_method", "default_params"]

_IMPL: dict[str, type[Method]] = {
    "pso": BasicPSO,
    "spso": SPSO,
    "cfpso": CFPSO,
    "goldsa": GoldSA,
    "goldspso": GoldSPSO,
}

#: Method names accepted by :func:`minimize` (:data:`woodctl.base.methods.SWARM_METHODS`).
METHODS: tuple[str, ...] = SWARM_METHODS
assert set(_IMPL) == set(METHODS)


def get_method(name: str) -> Method:
    """The :class:`Method` object for ``name``."""
    try:
        return _IMPL[name]()
    except (KeyError, TypeError):
        raise UsageError(f"unknown swarm method {name!r} (known: {', '.join(METHODS)})") from None


def default_params(method: str) -> dict[str, Any]:
    """Default parameter values of ``method`` (a copy)."""
    return dict(get_method(method).defaults)


def _positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise UsageError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _bounds(lower: Any, upper: Any, dim: int | None) -> tuple[np.ndarray, np.ndarray]:
    try:
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f"lower/upper must be numbers or 1-D arrays, got {lower!r}, {upper!r}") from None
    if lo.ndim > 1 or hi.ndim > 1:
        raise UsageError(f"lower/upper must be scalars or (D,) arrays, got shapes {lo.shape}, {hi.shape}")
    sizes = {a.size for a in (lo, hi) if a.ndim == 1}
    if dim is not None:
        dim = _positive_int("dim", dim)
        sizes.add(dim)
    if len(sizes) > 1:
        raise UsageError(f"lower/upper/dim disagree on the dimension: {sorted(sizes)}")
    D = sizes.pop() if sizes else 1
    if D < 1:
        raise UsageError("lower/upper must not be empty")
    lo = np.broadcast_to(lo, (D,)).astype(float)
    hi = np.broadcast_to(hi, (D,)).astype(float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise UsageError(f"bounds must be finite, got lower={lo.tolist()}, upper={hi.tolist()}")
    if not np.all(lo < hi):
        j = int(np.argmin(hi - lo))
        raise UsageError(f"lower must be < upper in every dimension, got lower[{j}]={lo[j]} upper[{j}]={hi[j]}")
    return lo, hi


def _params(m: Method, params: dict[str, Any] | None) -> dict[str, Any]:
    p: dict[str, Any] = dict(m.defaults)
    if params is not None and not isinstance(params, dict):
        raise UsageError(f"params must be a dict, got {type(params).__name__}")
    for key, value in (params or {}).items():
        if key not in m.defaults and not (m.name == "cfpso" and key == "chi"):
            raise UsageError(f"unknown parameter {key!r} for method {m.name!r} (known: {', '.join(m.defaults)})")
        if key in m.choices:
            if value not in m.choices[key]:
                raise UsageError(
                    f"parameter {key} of {m.name!r} must be one of {', '.join(m.choices[key])}, got {value!r}"
                )
            p[key] = value
            continue
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise UsageError(f"parameter {key} of {m.name!r} must be a number, got {value!r}") from None
        if not math.isfinite(v):
            raise UsageError(f"parameter {key} of {m.name!r} must be finite, got {value!r}")
        p[key] = v
    return m.resolve(p)


def minimize(
    objective: Callable[[np.ndarray], Any],
    lower: Any,
    upper: Any,
    method: str = "goldspso",
    particles: int = 50,
    iterations: int = 300,
    seed: Any = 1,
    runs: int | None = None,
    coords: str = "centered",
    params: dict[str, Any] | None = None,
    *,
    dim: int | None = None,
    patience: int | None = None,
    stall_tol: float = 1e-9,
) -> SwarmResult:
    """Minimise a batch objective over a box with a swarm optimizer.

    Parameters
    ----------
    objective : callable
        ``objective(X) -> F`` with ``X`` of shape (R, N, D) (R runs, N
        particles, D dimensions, problem coordinates, read-only) and ``F`` of
        shape (R, N).  NaN counts as +inf.
    lower, upper : float or array, shape (D,)
        The box.  When both are scalars the dimension is ``dim`` (default 1).
    method : {"pso", "spso", "cfpso", "goldsa", "goldspso"}
    particles : int
        N, particles per run.
    iterations : int
        Iterations after initialisation (>= 0).
    seed : int, numpy.random.Generator or numpy.random.SeedSequence
        Same seed, same arguments -> bit-for-bit the same result.  A Generator
        is advanced (four draws) to seed the run.
    runs : int or None
        None: one run, result squeezed (``x`` (D,), ``f`` float, ``history``
        (iterations+1,)).  R: R independent runs advancing together
        (``x`` (R, D), ``f`` (R,), ``history`` (R, iterations+1)).  The runs of
        one call share random streams, so run r of a batch is *not* the result
        of a separate call.
    coords : {"centered", "native"}
        "centered": the update equations run in u in [-1, 1]^D with
        ``x = mid + half * u``; "native": literally in x.
    params : dict, optional
        Overrides of the method's parameters (see the package docstring).
    dim : int, optional (keyword)
        Dimension when ``lower`` and ``upper`` are both scalars.
    patience : int, optional (keyword)
        Stop early once no run's best has improved by more than ``stall_tol``
        for this many iterations (:class:`~woodctl.swarm.stopping.StallRule`);
        None (default) runs every iteration.  ``history`` then ends at the
        iteration the rule fired.
    stall_tol : float (keyword)
        Smallest improvement that counts, in units of the objective.

    Notes
    -----
    An objective may offer ``objective.refine(X, F, need)``: then ``F`` is a
    lower bound, made exact in place where ``need`` (R, N) is True.  The
    swarm asks only for candidates whose bound beats their personal best
    (the global best for Gold-SA); every other decision is the same for bound
    and exact value, so the result is that of the exact objective.

    Returns
    -------
    SwarmResult
    """
    m = get_method(method) if isinstance(method, str) else get_method(str(method))
    if coords not in COORDS:
        raise UsageError(f"coords must be one of {', '.join(COORDS)}, got {coords!r}")
    N = _positive_int("particles", particles)
    T = _positive_int("iterations", iterations, minimum=0)
    R = 1 if runs is None else _positive_int("runs", runs)
    lo, hi = _bounds(lower, upper, dim)
    p = _params(m, params)
    ss = make_seed_sequence(seed)
    stop = None
    if patience is not None:
        stop = StallRule(_positive_int("patience", patience), float(stall_tol))
    x, f, hist = run(m, objective, lo, hi, R, N, T, ss, coords, p, stop)
    evals = N * hist.shape[1]
    if runs is None:
        return SwarmResult(
            x=x[0], f=float(f[0]), history=hist[0], evaluations=evals, method=m.name, params=p, coords=coords
        )
    return SwarmResult(x=x, f=f, history=hist, evaluations=evals, method=m.name, params=p, coords=coords)
