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
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import UsageError
from .stopping import StallRule

__all__ = ["SwarmResult", "Method", "SwarmState", "run", "make_seed_sequence"]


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
        self.V: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.Pf: np.ndarray | None = None
        self.G = np.empty((R, 1, D))
        self.Gf = np.empty(R)
        self.vmax: Any = None
        self.vmax_lo: Any = None
        self.x1 = np.empty((R, 1, 1))
        self.x2 = np.empty((R, 1, 1))
        self.buf = [np.empty((R, N, D)) for _ in range(3)]


class Method:
    """An optimizer: defaults, initialiser and in-place position update.

    Subclasses set ``name``, ``defaults`` (parameter -> value), ``n_random``
    (uniform arrays of shape (R, N, D) consumed per iteration), and the flags
    ``uses_pbest``, ``uses_velocity``, ``uses_golden``.
    """

    name: str = ""
    defaults: dict[str, Any] = {}
    #: string-valued parameters and their allowed values
    choices: dict[str, tuple[str, ...]] = {}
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


# --------------------------------------------------------------------------- golden section
TAU = (math.sqrt(5.0) - 1.0) / 2.0          # eq. (28)
ONE_MINUS_TAU = 1.0 - TAU
_EPS = float(np.finfo(float).eps)


def cognitive_social(st: "SwarmState", rnd: np.ndarray) -> np.ndarray:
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


class GoldenSection:
    """Golden-section coefficients x1, x2 of Gold-SA (eq. 26–28), one interval per run.

    The interval ``[a, b]`` (stored as ``a`` and its length ``L``) starts at
    ``[a0, b0] = [-pi, pi]``; ``x1 = a(1 - tau) + b tau`` and
    ``x2 = a tau + b(1 - tau)`` (eq. 26, 27).  After **each** evaluated point,
    as in Tanyildizi & Demir's reference code, the interval narrows by the
    factor tau: when the point improved the best so far, ``a <- x2`` (then
    ``x2 <- x1`` and x1 is recomputed), otherwise ``b <- x1`` (``x1 <- x2``,
    x2 recomputed).  When x1 and x2 have run together the interval is reset
    to ``a = -pi U``, ``b = pi U'`` (U, U' uniform).

    This is the reference code's rule written for eq. 26–27's labels (which
    swap x1 and x2 relative to that code): its mirror image x -> -x, and since
    only ``|x1 G - x2 X|`` is used, the search is the same.

    The reference code resets when ``x1 == x2`` in floating point.  Here the
    reset comes after the narrowing step at which ``x1 - x2 = (2 tau - 1) L``
    first drops to one ulp of the interval's magnitude, ``eps * max(|a|, |b|)``
    at its start: the same event up to a few steps, and, because both branches
    shrink L by tau, known in advance.  So an iteration's N sequential
    narrowings are a masked sum of ``tau**j`` per run (array operations), split
    only where a reset falls (about every 70 points).
    """

    def __init__(self, R: int, N: int, rng: np.random.Generator, a0: float = -math.pi, b0: float = math.pi):
        self.rng = rng
        self.a = np.full(R, float(a0))
        self.L = np.full(R, float(b0) - float(a0))
        self.left = self.steps_to_reset(self.a, self.L)
        self.tau_pow = np.cumprod(np.concatenate(([1.0], np.full(N, TAU))))   # tau**j, j = 0..N
        self._j = np.arange(N)
        self._zeros = np.zeros(N)                    # scratch of narrow_one, kept all zero between calls
        self._tpl = self.tau_pow.tolist()

    @staticmethod
    def steps_to_reset(a: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Narrowing steps an interval ``[a, a + L]`` lasts before its reset (>= 1)."""
        M = np.maximum(np.abs(a), np.abs(a + L))
        ok = (L > 0) & (M > 0)                       # a degenerate interval resets at once
        ratio = np.where(ok, (2.0 * TAU - 1.0) * L / (_EPS * np.where(ok, M, 1.0)), 1.0)
        n = np.ceil(np.log(np.maximum(ratio, 1.0)) / -math.log(TAU))
        return np.maximum(n, 1.0).astype(np.int64)

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Current ``(x1, x2)``, each of shape (R,)."""
        return self.a + TAU * self.L, self.a + ONE_MINUS_TAU * self.L

    def coefficients_one(self) -> tuple[float, float]:
        """:meth:`coefficients` of run 0 as Python floats (same arithmetic)."""
        a, L = float(self.a[0]), float(self.L[0])
        return a + TAU * L, a + ONE_MINUS_TAU * L

    def narrow(self, improved: np.ndarray) -> None:
        """Apply the sequential narrowing for flags ``improved`` of shape (R, N) (True = new best)."""
        R, N = improved.shape
        if R == 1:
            self.narrow_one(improved[0])
            return
        tp = self.tau_pow
        if (self.left > N).all():                    # no reset inside these N points
            S = (improved * tp[:N]).sum(axis=1)
            self.a += (ONE_MINUS_TAU * self.L) * S
            self.L *= tp[N]
            self.left -= N
            return
        a, L, left = self.a, self.L, self.left
        start = np.zeros(R, dtype=np.int64)          # first flag of the current interval
        while True:
            e = self._j[None, :] - start[:, None]    # exponent of tau inside the current interval
            seg = (e >= 0) & (e < left[:, None]) & improved
            np.maximum(e, 0, out=e)
            S = np.where(seg, tp[e], 0.0).sum(axis=1)
            used = np.minimum(left, N - start)
            a += (ONE_MINUS_TAU * L) * S
            L *= tp[used]
            left -= used
            reset = left == 0
            if not reset.any():
                return
            k = np.nonzero(reset)[0]
            u = self.rng.random((k.size, 2))
            a[k] = -math.pi * u[:, 0]
            L[k] = math.pi * (u[:, 0] + u[:, 1])
            left[k] = self.steps_to_reset(a[k], L[k])
            start = np.where(reset, start + used, N)   # rows without a reset are done
            if (start >= N).all():
                return

    def narrow_one(self, improved: np.ndarray | None, N: int | None = None) -> None:
        """:meth:`narrow` for one run, in Python scalars; bit-identical to the batched path.

        ``improved`` of shape (N,), or None for N points none of which
        improved.  A masked sum with at most two nonzero terms is exact in
        any order, so it is done in Python; with more, it runs over a
        length-N array with the same element positions as the batched path
        (numpy's pairwise summation depends on them).  A reset draws the same
        two uniforms and counts its steps with the same ``np.log``.
        """
        if improved is None:
            pos: list[int] = []
        else:
            N = improved.size
            pos = np.flatnonzero(improved).tolist()
        assert N is not None
        tp = self._tpl
        a, L, left = float(self.a[0]), float(self.L[0]), int(self.left[0])
        start = 0
        while True:
            used = min(left, N - start)
            end = start + used
            seg = [p - start for p in pos if start <= p < end]
            if not seg:
                S = 0.0
            elif len(seg) == 1:
                S = tp[seg[0]]
            elif len(seg) == 2:
                S = tp[seg[0]] + tp[seg[1]]
            else:
                buf = self._zeros if self._zeros.size == N else np.zeros(N)
                np.multiply(improved[start:end], self.tau_pow[:used], out=buf[start:end])  # type: ignore[index]
                S = float(buf.sum())
                buf[start:end] = 0.0
            a += (ONE_MINUS_TAU * L) * S
            L *= tp[used]
            left -= used
            if left:
                break
            u = self.rng.random((1, 2))
            a = -math.pi * float(u[0, 0])
            L = math.pi * (float(u[0, 0]) + float(u[0, 1]))
            left = self._steps_to_reset_one(a, L)
            start = end
            if start >= N:
                break
        self.a[0], self.L[0], self.left[0] = a, L, left

    @staticmethod
    def _steps_to_reset_one(a: float, L: float) -> int:
        """:meth:`steps_to_reset` for one interval (same arithmetic, same ``np.log``)."""
        M = max(abs(a), abs(a + L))
        ratio = (2.0 * TAU - 1.0) * L / (_EPS * M) if (L > 0 and M > 0) else 1.0
        n = math.ceil(float(np.log(max(ratio, 1.0))) / -math.log(TAU))
        return max(int(n), 1)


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

    def __init__(self, rng: np.random.Generator, per_iter: tuple[int, ...], iterations: int,
                 prepared: tuple[int, ...] | None = None,
                 prepare: Callable[[np.ndarray, np.ndarray], None] | None = None):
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


def _evaluator(objective: Callable[[np.ndarray], Any], st: SwarmState, cs: _Coords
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
    half, mid, up_x, lo_x = cs.half, cs.mid, cs.up_x, cs.lo_x

    def evaluate(threshold: np.ndarray | None = None) -> np.ndarray:
        if xbuf is not st.Z:
            np.multiply(st.Z, half, out=xbuf)
            if mid is not None:                      # rounding may step an ulp outside
                np.add(xbuf, mid, out=xbuf)
                np.minimum(xbuf, up_x, out=xbuf)
                np.maximum(xbuf, lo_x, out=xbuf)
        F = _clean(objective(xview), R, N)
        if refine is not None:                       # a lower bound, made exact where it could matter
            need = None if threshold is None else F < threshold
            if need is None or need.any():
                refine(xview, F, need)
        return F

    return evaluate


def _start(method: Method, st: SwarmState, cs: _Coords, init_rng: np.random.Generator,
           evaluate: Callable[[np.ndarray | None], np.ndarray]) -> None:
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
    if st.R == 1:                                    # plain floats: cheaper than (1, 1, 1) broadcasting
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
    gold.narrow(F < prev)
    x1, x2 = gold.coefficients()
    st.x1[:, 0, 0] = x1
    st.x2[:, 0, 0] = x2


def run(method: Method, objective: Callable[[np.ndarray], Any], lower: np.ndarray, upper: np.ndarray,
        R: int, N: int, T: int, ss: np.random.SeedSequence, coords: str, params: dict[str, Any],
        stop: StallRule | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``R`` batched optimisations; return ``(x (R, D), f (R,), history (R, T'+1))``.

    ``T' = T`` unless ``stop`` ends the run earlier (every run stalled).
    """
    # children derived without ss.spawn(), which would advance ss: the same
    # SeedSequence passed twice gives the same result
    init_ss, step_ss, gold_ss = (np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (k,),
                                                        pool_size=ss.pool_size) for k in range(3))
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
        blocks = _RandomBlocks(np.random.Generator(np.random.PCG64(step_ss)), method.random_shape(st), T,
                               method.prepared_shape(st), lambda drawn, out: method.prepare_block(st, drawn, out))
    rows = np.arange(R)
    prev = np.empty((R, N))
    prev1, imp1 = prev[0], np.empty(N, dtype=bool)
    better = np.empty((R, N), dtype=bool)
    better3 = better[:, :, None]
    Z, Gf, G = st.Z, st.Gf, st.G
    one = R == 1
    for it in range(1, T + 1):
        method.step(st, it, blocks.next())          # type: ignore[union-attr]
        np.maximum(Z, lo, out=Z)                     # Step 5: clamp to the box (= np.clip)
        np.minimum(Z, hi, out=Z)
        F = evaluate(st.Pf if method.uses_pbest else Gf[:, None])
        if one:
            f = F[0]
            i0 = int(f.argmin())
            fmin = float(f[i0])
            if fmin != fmin:                         # NaN somewhere (argmin finds the first): counts as +inf
                F = _nan_to_inf(F)
                f = F[0]
                i0 = int(f.argmin())
                fmin = float(f[i0])
            if gold is not None:                     # improved[n]: point n beats everything evaluated before it
                if fmin < Gf[0]:
                    prev1[0] = Gf[0]
                    prev1[1:] = f[:-1]
                    np.minimum.accumulate(prev1, out=prev1)
                    np.less(f, prev1, out=imp1)
                    gold.narrow_one(imp1)
                else:                                # nothing beat the best so far
                    gold.narrow_one(None, N)
                st.x1, st.x2 = gold.coefficients_one()
        else:
            if np.isnan(F).any():
                F = _nan_to_inf(F)
            if gold is not None:
                _narrow_batch(gold, st, F, prev)
        if method.uses_pbest:                        # eq. (19)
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
            hist = hist[:, :it + 1]
            break
    return cs.problem_point(st.G[:, 0, :]), st.Gf.copy(), hist
