"""Shared, population-batched run loop of the swarm optimizers.

All optimizers advance ``R`` independent runs of ``N`` particles in ``D``
dimensions together as arrays of shape ``(R, N, D)``; the only Python loop is
over iterations.  A method supplies an initialiser and an in-place position
update (:class:`Method`); this module owns everything else: seeding, random
number blocks, the coordinate map, the boundary clamp, personal/global bests
(eq. 19), the golden-section state of Gold-SA/GoldS-PSO and the history.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import UsageError
from .golden import TAU, GoldenSection
from .stopping import StallRule

__all__ = ["SwarmResult", "Method", "SwarmState", "run", "make_seed_sequence", "TAU", "GoldenSection"]


#: Target size (bytes) of one block of pre-drawn uniform numbers.
RANDOM_BLOCK_BYTES = 4 << 20


@dataclass(frozen=True)
class SwarmResult:
    """Result of :func:`woodctl.swarm.minimize`.

    Attributes
    ----------
    x : ndarray, shape (D,) or (R, D)
        Best point found (problem coordinates), per run when ``runs`` was given.
    f : float or ndarray, shape (R,)
        Objective value at ``x``.
    history : ndarray, shape (iterations + 1,) or (R, iterations + 1)
        Best-so-far value after initialisation (index 0) and after each iteration.
    evaluations : int
        Objective evaluations per run, ``particles * (iterations + 1)`` (iterations actually run).
    method : str
        One of :data:`woodctl.swarm.METHODS`.
    params : dict
        Every parameter value used (defaults merged with the caller's, plus
        derived values such as CFPSO's ``chi``).
    coords : str
        ``"centered"`` or ``"native"``.
    """

    x: np.ndarray
    f: float | np.ndarray
    history: np.ndarray
    evaluations: int
    method: str
    params: dict[str, Any] = field(default_factory=dict)
    coords: str = "centered"


class SwarmState:
    """Mutable arrays of one batched optimisation (internal coordinates).

    ``Z`` positions (R, N, D); ``V`` velocities or None; ``P``/``Pf`` personal
    bests (R, N, D)/(R, N) or None; ``G`` global best position (R, 1, D);
    ``Gf`` its value (R,); ``lo``/``hi`` the box (scalars or (D,)); ``vmax``
    the velocity limit; ``x1``/``x2`` golden-section coefficients (R, 1, 1), plain
    floats when R = 1;
    ``buf`` scratch arrays of shape (R, N, D).
    """

    def __init__(self, R: int, N: int, D: int, T: int, lo: Any, hi: Any, params: dict[str, Any]):
        self.R, self.N, self.D, self.T = R, N, D, T
        self.lo, self.hi = lo, hi
        self.params = params
        self.Z = np.empty((R, N, D))
        # velocities and personal bests: set by the methods that use them (empty otherwise)
        self.V: np.ndarray = np.empty((0, 0, 0))
        self.P: np.ndarray = np.empty((0, 0, 0))
        self.Pf: np.ndarray = np.empty((0, 0))
        self.G = np.empty((R, 1, D))
        self.Gf = np.empty(R)
        self.vmax: Any = None
        self.vmax_lo: Any = None
        self.x1: Any = np.empty((R, 1, 1))  # plain floats when R = 1
        self.x2: Any = np.empty((R, 1, 1))
        self.buf = [np.empty((R, N, D)) for _ in range(3)]


class Method:
    """An optimizer: defaults, initialiser and in-place position update.

    Subclasses set ``name``, ``defaults`` (parameter -> value), ``n_random``
    (uniform arrays of shape (R, N, D) consumed per iteration), and the flags
    ``uses_pbest``, ``uses_velocity``, ``uses_golden``.
    """

    name: str = ""
    defaults: ClassVar[dict[str, Any]] = {}
    #: string-valued parameters and their allowed values
    choices: ClassVar[dict[str, tuple[str, ...]]] = {}
    n_random: int = 2
    uses_pbest: bool = True
    uses_velocity: bool = False
    uses_golden: bool = False

    def resolve(self, params: dict[str, Any]) -> dict[str, Any]:
        """Check and complete the parameters (derived values); return the dict used."""
        return params

    def random_shape(self, st: SwarmState) -> tuple[int, ...]:
        """Shape of the uniforms one iteration consumes: ``(n_random, R, N, D)`` by default."""
        return (self.n_random, st.R, st.N, st.D)

    def prepared_shape(self, st: SwarmState) -> tuple[int, ...] | None:
        """Shape of the per-iteration array :meth:`step` gets, when :meth:`prepare_block` derives one."""
        return None

    def prepare_block(self, st: SwarmState, drawn: np.ndarray, out: np.ndarray) -> None:
        """Derive ``out`` (K, *prepared_shape) from a block of uniforms ``drawn`` (K, *random_shape).

        Called once per block of ``K`` iterations, so per-iteration work on
        the random numbers (sines, broadcasting to full shape) is paid once
        per block.  Must act element by element, so that results do not
        depend on the block size.
        """

    def init_positions(self, st: SwarmState, rng: np.random.Generator) -> None:
        """Fill ``st.Z`` (and ``st.V``): uniform random in the box by default."""
        u = rng.random(st.Z.shape)
        span = np.subtract(st.hi, st.lo)
        np.multiply(u, span, out=st.Z)
        st.Z += st.lo

    def init_velocity(self, st: SwarmState, rng: np.random.Generator) -> None:
        """Velocities uniform in ``[-vmax, vmax]`` (velocity methods only)."""
        v = rng.random(st.Z.shape)
        v *= 2.0
        v -= 1.0
        v *= st.vmax
        st.V = v

    def step(self, st: SwarmState, it: int, rnd: np.ndarray) -> None:  # pragma: no cover - abstract
        """Update ``st.Z`` in place for iteration ``it`` (1-based); ``rnd``: U[0,1) of :meth:`random_shape`."""
        raise NotImplementedError


# --------------------------------------------------------------------------- shared update term
def cognitive_social(st: SwarmState, rnd: np.ndarray) -> np.ndarray:
    """``c1 r1 (P - X) + c2 r2 (G - X)`` into a scratch buffer (PSO, CFPSO, SPSO).

    ``rnd[0]``, ``rnd[1]`` are the uniforms r1, r2 of this iteration.
    """
    c1, c2 = st.params["c1"], st.params["c2"]
    r1, r2 = rnd[0], rnd[1]
    t, u = st.buf[0], st.buf[1]
    np.subtract(st.P, st.Z, out=t)
    t *= r1
    np.subtract(st.G, st.Z, out=u)
    u *= r2
    if c1 == c2:
        t += u
        t *= c1
    else:
        t *= c1
        u *= c2
        t += u
    return t


# --------------------------------------------------------------------------- seeding
def make_seed_sequence(seed: Any) -> np.random.SeedSequence:
    """A SeedSequence from an int, a SeedSequence or a Generator (which is advanced)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(seed.integers(0, 2**32, size=4, dtype=np.uint64).tolist())
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise UsageError(f"seed must be a non-negative integer or a numpy Generator, got {seed!r}")
    if seed < 0:
        raise UsageError(f"seed must be a non-negative integer, got {seed}")
    return np.random.SeedSequence(int(seed))


class _RandomBlocks:
    """Uniform numbers drawn ``K`` iterations at a time, handed out per iteration.

    The block layout is iteration-major, so the numbers an iteration gets do
    not depend on ``K`` (results are independent of the block size).  With
    ``prepare`` the iteration gets ``prepare``'s array of shape ``prepared``
    (derived once per block) instead of the uniforms.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        per_iter: tuple[int, ...],
        iterations: int,
        prepared: tuple[int, ...] | None = None,
        prepare: Callable[[np.ndarray, np.ndarray], None] | None = None,
    ):
        self.rng = rng
        size = max(int(np.prod(per_iter)), int(np.prod(prepared)) if prepared else 0) * 8
        self.K = max(1, min(iterations, RANDOM_BLOCK_BYTES // max(size, 1)))
        self.draw = np.empty((self.K,) + tuple(per_iter))
        self.buf = self.draw if prepared is None else np.empty((self.K,) + tuple(prepared))
        self.prepare = prepare if prepared is not None else None
        self.left = iterations
        self.i = self.n = 0

    def next(self) -> np.ndarray:
        """The uniforms (or prepared array) of the next iteration (a view into the block)."""
        if self.i >= self.n:
            self.n = min(self.K, self.left)
            self.rng.random(out=self.draw[: self.n])
            if self.prepare is not None:
                self.prepare(self.draw[: self.n], self.buf[: self.n])
            self.left -= self.n
            self.i = 0
        out = self.buf[self.i]
        self.i += 1
        return out


# --------------------------------------------------------------------------- the loop
def _clean(F: Any, R: int, N: int) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    if F.shape != (R, N):
        raise UsageError(f"objective must return shape {(R, N)} for X of shape (R, N, D), got {F.shape}")
    return F


def _uniform(v: np.ndarray) -> Any:
    """``v[0]`` (a numpy scalar) when every entry of the (D,) array ``v`` equals it, else ``v``."""
    return v[0] if np.all(v == v[0]) else v


def _nan_to_inf(F: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(F), np.inf, F)


class _Coords:
    """The coordinates the update runs in: native ``z = x``, or centered ``x = mid + half z``, ``z in [-1, 1]``.

    Box values are scalars when the box is the same in every dimension (cheaper broadcasting, same values).
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, coords: str):
        D = lower.size
        self.lower, self.upper = lower, upper
        if coords == "native":
            self.lo_i, self.hi_i = lower.copy(), upper.copy()
            mid = half = None
        else:
            self.lo_i, self.hi_i = np.full(D, -1.0), np.full(D, 1.0)
            mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
            if not mid.any():
                mid = None
        self.lo, self.hi = _uniform(self.lo_i), _uniform(self.hi_i)
        self.up_x, self.lo_x = _uniform(upper), _uniform(lower)
        self.half = None if half is None else _uniform(half)
        self.mid = None if mid is None else _uniform(mid)

    def problem_point(self, G: np.ndarray) -> np.ndarray:
        """Points ``G`` (R, D) of the update's coordinates in the problem's (a new array)."""
        if self.half is None:
            return G.copy()
        gx = G * self.half
        return np.clip(gx + self.mid, self.lower, self.upper) if self.mid is not None else gx


def _evaluator(
    objective: Callable[[np.ndarray], Any], st: SwarmState, cs: _Coords
) -> Callable[[np.ndarray | None], np.ndarray]:
    """``evaluate(threshold)``: the objective at the current positions (problem coordinates), shape (R, N).

    With a lazy objective (``objective.refine``), the bound is made exact where it is below ``threshold``
    (everywhere for None).
    """
    R, N = st.R, st.N
    xbuf = st.Z if (cs.mid is None and cs.half is None) else np.empty_like(st.Z)
    xview = xbuf.view()
    xview.flags.writeable = False
    refine = getattr(objective, "refine", None)
    half: Any = cs.half
    mid, up_x, lo_x = cs.mid, cs.up_x, cs.lo_x

    def evaluate(threshold: np.ndarray | None = None) -> np.ndarray:
        if xbuf is not st.Z:
            np.multiply(st.Z, half, out=xbuf)
            if mid is not None:  # rounding may step an ulp outside
                np.add(xbuf, mid, out=xbuf)
                np.minimum(xbuf, up_x, out=xbuf)
                np.maximum(xbuf, lo_x, out=xbuf)
        F = _clean(objective(xview), R, N)
        if refine is not None:  # a lower bound, made exact where it could matter
            need = None if threshold is None else threshold > F
            if need is None or need.any():
                refine(xview, F, need)
        return F

    return evaluate


def _start(
    method: Method,
    st: SwarmState,
    cs: _Coords,
    init_rng: np.random.Generator,
    evaluate: Callable[[np.ndarray | None], np.ndarray],
) -> None:
    """Initial positions (and velocities), clamped; their values; personal and global bests."""
    params = st.params
    if method.uses_velocity:
        vmax = params["vmax_frac"] * (cs.hi_i - cs.lo_i)
        st.vmax = vmax[0] if np.all(vmax == vmax[0]) else vmax
    method.init_positions(st, init_rng)
    if method.uses_velocity:
        method.init_velocity(st, init_rng)
    np.minimum(st.Z, cs.hi, out=st.Z)
    np.maximum(st.Z, cs.lo, out=st.Z)
    rows = np.arange(st.R)
    F = evaluate(None)
    if np.isnan(F).any():
        F = _nan_to_inf(F)
    if method.uses_pbest:
        st.P = st.Z.copy()
        st.Pf = F.copy()
    i = F.argmin(axis=1)
    st.Gf[:] = F[rows, i]
    st.G[:, 0, :] = st.Z[rows, i, :]


def _golden(st: SwarmState, gold_rng: np.random.Generator) -> GoldenSection:
    """The golden-section state of Gold-SA / GoldS-PSO, and its first coefficients in ``st``."""
    gold = GoldenSection(st.R, st.N, gold_rng, st.params.get("a0", -math.pi), st.params.get("b0", math.pi))
    if st.R == 1:  # plain floats: cheaper than (1, 1, 1) broadcasting
        st.x1, st.x2 = gold.coefficients_one()
    else:
        x1, x2 = gold.coefficients()
        st.x1[:, 0, 0] = x1
        st.x2[:, 0, 0] = x2
    return gold


def _narrow_batch(gold: GoldenSection, st: SwarmState, F: np.ndarray, prev: np.ndarray) -> None:
    """Golden-section narrowing for R > 1 runs: point n improved when it beats everything before it."""
    Gf, N = st.Gf, st.N
    prev[:, 0] = Gf
    if N > 1:
        np.minimum.accumulate(F[:, :-1], axis=1, out=prev[:, 1:])
        np.minimum(prev[:, 1:], Gf[:, None], out=prev[:, 1:])
    gold.narrow(prev > F)
    x1, x2 = gold.coefficients()
    st.x1[:, 0, 0] = x1
    st.x2[:, 0, 0] = x2


def run(
    method: Method,
    objective: Callable[[np.ndarray], Any],
    lower: np.ndarray,
    upper: np.ndarray,
    R: int,
    N: int,
    T: int,
    ss: np.random.SeedSequence,
    coords: str,
    params: dict[str, Any],
    stop: StallRule | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``R`` batched optimisations; return ``(x (R, D), f (R,), history (R, T'+1))``.

    ``T' = T`` unless ``stop`` ends the run earlier (every run stalled).
    """
    # children derived without ss.spawn(), which would advance ss: the same
    # SeedSequence passed twice gives the same result
    init_ss, step_ss, gold_ss = (
        np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (k,), pool_size=ss.pool_size)
        for k in range(3)
    )
    cs = _Coords(lower, upper, coords)
    lo, hi = cs.lo, cs.hi
    st = SwarmState(R, N, lower.size, T, lo, hi, params)
    evaluate = _evaluator(objective, st, cs)
    _start(method, st, cs, np.random.Generator(np.random.PCG64(init_ss)), evaluate)
    hist = np.empty((R, T + 1))
    hist[:, 0] = st.Gf
    if stop is not None:
        stop.start(st.Gf)
    gold = _golden(st, np.random.Generator(np.random.PCG64(gold_ss))) if method.uses_golden else None
    blocks = None
    if T > 0:
        blocks = _RandomBlocks(
            np.random.Generator(np.random.PCG64(step_ss)),
            method.random_shape(st),
            T,
            method.prepared_shape(st),
            lambda drawn, out: method.prepare_block(st, drawn, out),
        )
    rows = np.arange(R)
    prev = np.empty((R, N))
    prev1, imp1 = prev[0], np.empty(N, dtype=bool)
    better = np.empty((R, N), dtype=bool)
    better3 = better[:, :, None]
    Z, Gf, G = st.Z, st.Gf, st.G
    one = R == 1
    for it in range(1, T + 1):
        method.step(st, it, blocks.next())  # type: ignore[union-attr]
        np.maximum(Z, lo, out=Z)  # Step 5: clamp to the box (= np.clip)
        np.minimum(Z, hi, out=Z)
        F = evaluate(st.Pf if method.uses_pbest else Gf[:, None])
        if one:
            f = F[0]
            i0 = int(f.argmin())
            fmin = float(f[i0])
            if fmin != fmin:  # NaN somewhere (argmin finds the first): counts as +inf
                F = _nan_to_inf(F)
                f = F[0]
                i0 = int(f.argmin())
                fmin = float(f[i0])
            if gold is not None:  # improved[n]: point n beats everything evaluated before it
                if fmin < Gf[0]:
                    prev1[0] = Gf[0]
                    prev1[1:] = f[:-1]
                    np.minimum.accumulate(prev1, out=prev1)
                    np.less(f, prev1, out=imp1)
                    gold.narrow_one(imp1)
                else:  # nothing beat the best so far
                    gold.narrow_one(None, N)
                st.x1, st.x2 = gold.coefficients_one()
        else:
            if np.isnan(F).any():
                F = _nan_to_inf(F)
            if gold is not None:
                _narrow_batch(gold, st, F, prev)
        if method.uses_pbest:  # eq. (19)
            np.less(F, st.Pf, out=better)
            if better.any():
                np.copyto(st.Pf, F, where=better)
                np.copyto(st.P, Z, where=better3)
        if one:
            if fmin < Gf[0]:
                Gf[0] = fmin
                G[0, 0, :] = Z[0, i0, :]
            hist[0, it] = Gf[0]
        else:
            i = F.argmin(axis=1)
            fmin_r = F[rows, i]
            imp = fmin_r < Gf
            if imp.any():
                Gf[imp] = fmin_r[imp]
                G[imp, 0, :] = Z[rows[imp], i[imp], :]
            hist[:, it] = Gf
        if stop is not None and stop.stalled(it, Gf):
            hist = hist[:, : it + 1]
            break
    return cs.problem_point(st.G[:, 0, :]), st.Gf.copy(), hist
