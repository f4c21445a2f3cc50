"""The jerk planner's NLP over ``S`` segments: multiple shooting, exact interval certificates, one IPOPT solve.

Piecewise-constant jerk on ``K`` equal intervals per segment, segment durations free; the start
state (position, velocity, acceleration) is given, the end is at rest.  ``|v|`` and the travel range
are certified on whole intervals by Lukacs certificates (a nonnegative quadratic, a nonnegative
cubic); ``|a|`` and ``|j|`` are exact at the nodes.  The whole task is one such problem (the
global strategy) or a sequence of fixed-size windows.  The lean variant (states for the Ruckig
strategy) has no certificates and is assembled from one interval's rows and derivatives mapped over
all intervals.  Derivation: ``docs/reference.md``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ._casadi import CACHE, IPOPT_BASE, OK_STATUS, ca, ipopt_call, nlpsol

__all__ = ["jerk_solver", "solve_segments", "NB", "RANGE_MARGIN", "LEAN_TOL", "LEAN_MAX_ITER"]

#: Variables per joint and interval (q, v, a at nodes; jerk, 2 velocity and 4 range multipliers).
NB = 10
OPTS_OVERRIDE: dict = {}
#: The range is shrunk by this fraction of its width in the NLP (IPOPT's residual stays inside).
RANGE_MARGIN = 1e-9
#: Tolerance and iteration limit of the lean NLP (states only; no certificates; median 21, max 27 iterations
#: per window over the bench tasks, docs/results.md).
LEAN_TOL = 1e-4
LEAN_MAX_ITER = 200
#: IPOPT settings of the lean NLP (half the time per solve against the adaptive barrier update, measured in
#: docs/results.md): monotone barrier from mu = 0.01, no forced iterative refinement, no gradient scaling.
LEAN_IPOPT: dict[str, Any] = {
    "ipopt.mu_strategy": "monotone",
    "ipopt.mu_init": 0.01,
    "ipopt.min_refinement_steps": 0,
    "ipopt.nlp_scaling_method": "none",
}
#: Where the lean NLP bounds the position inside each interval (shares of its length).
LEAN_RANGE_SAMPLES = (0.5,)
#: Rows of the lean NLP per joint and interval.
LEAN_ROWS = 5 + 2 * len(LEAN_RANGE_SAMPLES)


def _offsets(N: int, lean: bool = False) -> dict[str, slice]:
    """Slices of one joint's block: q, v, a (N+1 each), u, mp, mm, ub01, ub11, lb01, lb11 (N each); the lean
    NLP has only q, v, a, u."""
    names = ["q", "v", "a", "u"] + ([] if lean else ["mp", "mm", "ub01", "ub11", "lb01", "lb11"])
    sizes = [N + 1] * 3 + [N] * (len(names) - 3)
    out, o = {}, 0
    for n, s in zip(names, sizes, strict=True):
        out[n] = slice(o, o + s)
        o += s
    return out


def _range_rows(d0, d1, d2, d3, b01, b11) -> list:
    """Lukacs rows of ``d0 + d1 s + d2 s^2 + d3 s^3 >= 0`` on ``s in [0, 1]`` (all ``>= 0``).

    ``p = s [1 s] A [1 s]^T + (1 - s) [1 s] B [1 s]^T`` with ``A, B`` PSD, free ``B01, B11``:
    ``B00 = d0``, ``A00 = d1 - 2 B01 + d0``, ``A01 = (d2 - B11) / 2 + B01``, ``A11 = d3 + B11``.
    ``B00 >= 0`` and ``B11 >= 0`` are bounds; rows: ``det B``, ``A00``, ``A11``, ``det A``.
    """
    a00 = d1 - 2.0 * b01 + d0
    a01 = (d2 - b11) / 2.0 + b01
    a11 = d3 + b11
    return [d0 * b11 - b01**2, a00, a11, a00 * a11 - a01**2]


def jerk_solver(J: int, S: int, K: int, with_range: bool = True, lean: bool = False) -> tuple[Any, float]:
    """Cached NLP for ``J`` joints, ``S`` segments, ``K`` intervals per segment; returns (solver, build s).

    Variables ``x = [T_1..T_S, then per joint the block of _offsets(S K)]`` with ``v, a, u`` as ratios
    to ``v_max, a_max, j_max``; parameters ``[v_max, a_max, j_max, q_lo, q_hi]`` (each (J,)).
    Rows per joint, in blocks of ``N = S K``: the exact cubic update of q, v, a (``= 0``); the
    velocity certificate (4 rows, see ``docs/reference.md``); the range certificate, upper then lower
    side (4 rows each, :func:`_range_rows` on ``(q_hi - q(tau)) / w`` and ``(q(tau) - q_lo) / w``
    with ``tau = s h`` and ``w`` the range's width).  Without ``with_range`` the range rows are
    left out (their multipliers are then fixed to 0 by :func:`solve_segments`): the range is only
    bounded at the nodes.  ``lean`` (variables q, v, a, u only) replaces the velocity certificate by
    the state domain at the nodes (``|v| + a^2 / (2 j_max) <= v_max``, 2 rows) and the range
    certificate by the range at :data:`LEAN_RANGE_SAMPLES` inside every interval (2 linear rows each,
    always), and solves to :data:`LEAN_TOL`: path-point states for the Ruckig strategy, not a plan.
    """
    with_range = with_range or lean
    key = ("jerk", J, S, K, with_range, lean)
    if key in CACHE:
        return CACHE[key], 0.0
    t0 = time.perf_counter()
    nlp, opts = _lean_nlp(J, S, K) if lean else (_full_nlp(J, S, K, with_range), {})
    opts.update(IPOPT_BASE)
    opts.update({"ipopt.tol": 1e-10, "ipopt.max_iter": 3000, "ipopt.mu_strategy": "adaptive"})
    if lean:
        opts.update({"ipopt.tol": LEAN_TOL, "ipopt.constr_viol_tol": 1e-8, "ipopt.max_iter": LEAN_MAX_ITER})
        opts.update(LEAN_IPOPT)
    opts.update(OPTS_OVERRIDE)
    solver = nlpsol(f"woodctl_jerk_{S}x{K}{'r' if with_range else ''}{'l' if lean else ''}", nlp, opts)
    CACHE[key] = solver
    return solver, time.perf_counter() - t0


def _full_nlp(J: int, S: int, K: int, with_range: bool) -> dict[str, Any]:
    """The certified NLP (SX): variables, parameters, objective and rows as :func:`jerk_solver` describes."""
    N = S * K
    o = _offsets(N)
    nb = _block(N, False)
    x = ca.SX.sym("x", S + J * nb)
    p = ca.SX.sym("p", 5 * J)
    T = x[:S]
    h = ca.vertcat(*[ca.repmat(T[s] / K, K, 1) for s in range(S)])  # (N, 1)
    g = []
    for j in range(J):
        b = x[S + j * nb : S + (j + 1) * nb]
        q, v, a, u = b[o["q"]], b[o["v"]], b[o["a"]], b[o["u"]]
        vm, am, jm, lo, hi = (p[k * J + j] for k in range(5))
        c = jm / (2.0 * vm)
        V, A, Jk = vm * v[:N], am * a[:N], jm * u
        g.append((q[1:] - (q[:N] + h * (V + h * (A / 2 + h * Jk / 6)))) / vm)
        g.append(v[1:] - (V + h * (A + h * Jk / 2)) / vm)
        g.append(a[1:] - (A + h * Jk) / am)
        mp, mm = b[o["mp"]], b[o["mm"]]
        alpha = A / vm
        g.append((1.0 - v[:N]) * (mp - u) - (alpha + c * mp * h) ** 2 / (4.0 * c))
        g.append(mp - u)
        g.append((1.0 + v[:N]) * (mm + u) - (alpha - c * mm * h) ** 2 / (4.0 * c))
        g.append(mm + u)
        w = hi - lo
        d1, d2, d3 = V * h / w, A * h**2 / (2 * w), Jk * h**3 / (6 * w)
        if with_range:
            g.extend(_range_rows((hi - q[:N]) / w, -d1, -d2, -d3, b[o["ub01"]], b[o["ub11"]]))
            g.extend(_range_rows((q[:N] - lo) / w, d1, d2, d3, b[o["lb01"]], b[o["lb11"]]))
    return {"x": x, "p": p, "f": ca.sum1(T), "g": ca.vertcat(*g)}


def _lean_interval(K: int) -> tuple[Any, Any, Any]:
    """The lean NLP's rows of one interval of one joint: symbols ``w = (q, v, a at both ends, u, T)``
    (ratios; ``T`` the segment's duration in units of ``tau``, ``h = tau T / K``), ``p = (v_max, a_max,
    j_max, q_lo, q_hi, tau)`` (``tau``: the mean guessed duration, so that a task with limits scaled by
    ``lambda, lambda^2, lambda^3`` is the same NLP) and the rows (:data:`LEAN_ROWS`: the q, v, a updates;
    the state domain, 2; the range at each sample, 2)."""
    w, p = ca.SX.sym("w", 8), ca.SX.sym("p", 6)
    q0, v0, a0, q1, v1, a1, u, T = (w[i] for i in range(8))
    vm, am, jm, lo, hi, tau = (p[i] for i in range(6))
    h = tau * T / K
    V, A, Jk = vm * v0, am * a0, jm * u
    rows = [(q1 - (q0 + h * (V + h * (A / 2 + h * Jk / 6)))) / vm, v1 - (V + h * (A + h * Jk / 2)) / vm]
    rows.append(a1 - (A + h * Jk) / am)
    dom = (am * a0) ** 2 / (2.0 * jm * vm)
    rows += [1.0 - v0 - dom, 1.0 + v0 - dom]
    wd = hi - lo
    d1, d2, d3 = V * h / wd, A * h**2 / (2 * wd), Jk * h**3 / (6 * wd)
    for r in LEAN_RANGE_SAMPLES:
        qr = (q0 - lo) / wd + r * (d1 + r * (d2 + r * d3))
        rows += [qr, 1.0 - qr]
    return w, p, ca.vertcat(*rows)


def _ccs(nrow: int, ncol: int, r: np.ndarray, c: np.ndarray) -> tuple[Any, np.ndarray]:
    """Sparsity of the unique entries ``(r, c)`` and the permutation that puts them in its (CCS) order."""
    order = np.lexsort((r, c))
    colind = np.searchsorted(c[order], np.arange(ncol + 1))
    return ca.Sparsity(nrow, ncol, colind.tolist(), r[order].tolist()), order


def _lean_nlp(J: int, S: int, K: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """The lean NLP (variables as :func:`jerk_solver`, rows per joint kind by kind) and its derivative
    functions (``grad_f``, ``jac_g``, ``hess_lag`` solver options).

    Rows, Jacobian and Lagrangian Hessian are the interval's (:func:`_lean_interval`, SX, a few dozen
    operations) mapped over all ``J S K`` intervals and scattered into the global sparse matrices by
    fixed index tables: building does not grow with the task (no symbolic differentiation of the whole
    NLP), evaluation runs at SX speed.  ``docs/reference.md`` has the layout.
    """
    N = S * K
    M, nb, nr = J * N, _block(N, True), LEAN_ROWS
    nx, ng = S + J * nb, J * nr * N
    n = np.arange(N)
    local = [
        np.c_[b + n, b + N + 1 + n, b + 2 * N + 2 + n, b + n + 1, b + N + 2 + n, b + 2 * N + 3 + n]
        for b in (S + j * nb for j in range(J))
    ]
    idx = np.vstack([np.c_[loc, loc[:, 0] + 3 * N + 3, n // K] for loc in local])  # (M, 8) variables of interval m
    gidx = np.vstack([j * nr * N + np.arange(nr)[None, :] * N + n[:, None] for j in range(J)])  # (M, nr) its rows
    pidx = np.c_[np.repeat(np.arange(J), N)[:, None] + J * np.arange(5)[None, :], np.full(M, 5 * J)]  # (M, 6)
    w, p, rows = _lean_interval(K)
    lam = ca.SX.sym("lam", nr)
    jac = ca.jacobian(rows, w)
    hes = ca.triu(ca.hessian(ca.dot(lam, rows), w)[0])
    x, pp = ca.MX.sym("x", nx), ca.MX.sym("p", 5 * J + 1)
    lf, lg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    W = ca.reshape(x[idx.T.ravel().tolist()], M, 8).T  # (8, M)
    P = ca.reshape(pp[pidx.T.ravel().tolist()], M, 6).T
    pos = np.empty(ng, int)
    pos[gidx.ravel()] = (np.arange(nr)[None, :] + nr * np.arange(M)[:, None]).ravel()
    g = ca.vec(ca.Function("lean_g", [w, p], [rows]).map(M)(W, P))[pos.tolist()]
    f = ca.sum1(x[:S])
    jr, jc = (np.asarray(t) for t in jac.sparsity().get_triplet())
    spJ, oJ = _ccs(ng, nx, gidx[:, jr].ravel(), idx[:, jc].ravel())  # no duplicates: a row is one interval's
    JV = ca.vec(ca.Function("lean_jac", [w, p], [jac.nz[:]]).map(M)(W, P))
    hr, hc = (np.asarray(t) for t in hes.sparsity().get_triplet())
    a, b = idx[:, hr].ravel(), idx[:, hc].ravel()
    key = np.maximum(a, b) * nx + np.minimum(a, b)  # upper triangle; entries shared by intervals are summed
    uk, inv = np.unique(key, return_inverse=True)
    spH, oH = _ccs(nx, nx, uk % nx, uk // nx)
    agg = ca.DM(ca.Sparsity.triplet(uk.size, key.size, inv.tolist(), list(range(key.size))), 1.0)
    L = ca.reshape(lg[gidx.T.ravel().tolist()], M, nr).T
    HV = ca.mtimes(agg, ca.vec(ca.Function("lean_hess", [w, p, lam], [hes.nz[:]]).map(M)(W, P, L)))
    funcs = {
        "grad_f": ca.Function("nlp_grad_f", [x, pp], [f, ca.gradient(f, x)], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [x, pp], [g, ca.MX(spJ, JV[oJ.tolist()])], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [x, pp, lf, lg],
            [ca.MX(spH, HV[oH.tolist()])],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }
    return {"x": x, "p": pp, "f": f, "g": g}, funcs


def _block(N: int, lean: bool) -> int:
    """Variables per joint for ``N`` intervals."""
    return (4 if lean else NB) * N + 3


def _start_point(guess: tuple, lim: np.ndarray, K: int, lean: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """Initial point: durations (S,) and per joint the block (:func:`_block`,) from node states (J, N+1)."""
    T0, q0, v0, a0 = guess
    vmax, amax, jmax, lo, hi = lim
    h0 = np.repeat(T0 / K, K)
    c = jmax / (2.0 * vmax)
    blocks = []
    for j in range(q0.shape[0]):
        vh = np.clip(v0[j] / vmax[j], -1, 1)
        ah = np.clip(a0[j] / amax[j], -1, 1)
        uh = np.clip(np.diff(a0[j]) / h0 / jmax[j], -1, 1)
        if lean:  # no certificate multipliers
            blocks.append(np.concatenate([q0[j], vh, ah, uh]))
            continue
        alpha = ah[:-1] * amax[j] / vmax[j]
        # Lukacs multipliers of |v|: the maximiser of each determinant, clipped to G11 >= 0
        mp = np.maximum((2.0 * (1.0 - vh[:-1]) / h0 - alpha) / (c[j] * h0), np.maximum(uh, 0.0))
        mm = np.maximum((2.0 * (1.0 + vh[:-1]) / h0 + alpha) / (c[j] * h0), np.maximum(-uh, 0.0))
        w = hi[j] - lo[j]
        d3 = uh * jmax[j] * h0**3 / (6 * w)
        qn = np.clip(q0[j, :-1], lo[j], hi[j])
        ub11 = np.maximum(0.0, d3) + (hi[j] - qn) / w  # B01 = 0: det B >= 0, A11 >= 0
        lb11 = np.maximum(0.0, -d3) + (qn - lo[j]) / w
        z = np.zeros_like(uh)
        blocks.append(np.concatenate([q0[j], vh, ah, uh, mp, mm, z, ub11, z, lb11]))
    return np.asarray(T0, float), blocks


def solve_segments(
    solver: Any,
    guess: tuple,
    wp: np.ndarray,
    start: tuple[np.ndarray, np.ndarray],
    lim: np.ndarray,
    K: int,
    t_min: float,
    with_range: bool = True,
    lean: bool = False,
) -> dict[str, Any]:
    """One IPOPT solve through the path points ``wp`` (S+1, J) from ``start = (v0, a0)`` to rest.

    Parameters
    ----------
    guess : (T (S,), q, v, a (J, S K + 1))
        Initial point (node states in SI units).
    lim : ndarray, shape (5, J)
        ``v_max, a_max, j_max``, lower and upper range ends.
    t_min : float
        Smallest segment duration, s.
    with_range, lean : bool
        How ``solver`` was built (:func:`jerk_solver`).

    Returns
    -------
    dict
        ``ok``, ``status``, ``iters``; when ok: ``T`` (S,), ``jerk`` (J, S K), ``v_end``, ``a_end`` (J, S:
        the NLP's node states at the segment ends) in SI units; else ``peak`` ((joint, limit name,
        value/limit) nearest to binding).
    """
    P, J = wp.shape
    S = P - 1
    N = S * K
    o = _offsets(N, lean)
    nb = _block(N, lean)
    vmax, amax, jmax, lo, hi = lim
    marg = RANGE_MARGIN * (hi - lo)
    T0, blocks = _start_point(guess, lim, K, lean)
    tau = float(np.mean(T0)) if lean else 1.0  # the lean NLP's durations are in this unit: scale-free
    T0 = T0 / tau
    x = np.concatenate([T0] + blocks)
    lbx = np.full_like(x, -np.inf)
    ubx = np.full_like(x, np.inf)
    lbx[:S] = t_min / tau
    for j in range(J):
        base = S + j * nb
        sl = {k: slice(base + s.start, base + s.stop) for k, s in o.items()}
        lbx[sl["q"]], ubx[sl["q"]] = lo[j] + marg[j], hi[j] - marg[j]
        for k in ("v", "a", "u"):
            lbx[sl[k]], ubx[sl[k]] = -1.0, 1.0
        for k in () if lean else ("mp", "mm", "ub11", "lb11"):
            lbx[sl[k]] = 0.0
        if not with_range and not lean:
            for k in ("ub01", "ub11", "lb01", "lb11"):
                lbx[sl[k]] = ubx[sl[k]] = 0.0
        qi = base + o["q"].start + K * np.arange(P)
        lbx[qi] = ubx[qi] = wp[:, j]  # path points: fixed
        fixed = {"v": (start[0][j] / vmax[j], 0.0), "a": (start[1][j] / amax[j], 0.0)}
        for k, (first, last) in fixed.items():  # start state given, rest at the end
            lbx[sl[k].start] = ubx[sl[k].start] = first
            lbx[sl[k].stop - 1] = ubx[sl[k].stop - 1] = last
    x = np.clip(x, lbx, ubx)
    n_rows = LEAN_ROWS if lean else 7 + (8 if with_range else 0)  # per joint and interval, 3 equalities first
    rows = np.r_[np.zeros(3 * N), np.full((n_rows - 3) * N, np.inf)]
    lbg = np.zeros(J * rows.size)
    ubg = np.tile(rows, J)
    if lean:  # the start state is data: its domain rows are not constraints (a start on the domain's edge
        # to IPOPT's tolerance would make the window infeasible)
        first = np.arange(J)[:, None] * rows.size + np.array([3 * N, 4 * N])
        lbg[first.ravel()] = -np.inf
    p = np.concatenate([vmax, amax, jmax, lo + marg, hi - marg] + ([[tau]] if lean else []))
    r, st = ipopt_call(solver, x0=x, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    status = st.get("return_status", "unknown")
    iters = int(st.get("iter_count", 0))
    xs = r["x"]
    if status not in OK_STATUS:
        return {"ok": False, "status": status, "iters": iters, "peak": _nearest_limit(xs, S, N, J, lean)}
    xs = np.clip(xs, lbx, ubx)
    blk = [xs[S + j * nb : S + (j + 1) * nb] for j in range(J)]
    jerk = np.stack([b[o["u"]] for b in blk]) * jmax[:, None]
    ends = K * np.arange(1, S + 1)
    v_end = np.stack([b[o["v"]][ends] for b in blk]) * vmax[:, None]
    a_end = np.stack([b[o["a"]][ends] for b in blk]) * amax[:, None]
    return {
        "ok": True,
        "status": status,
        "iters": iters,
        "T": xs[:S] * tau,
        "jerk": jerk,
        "v_end": v_end,
        "a_end": a_end,
    }


def _nearest_limit(x: np.ndarray, S: int, N: int, J: int, lean: bool = False) -> tuple[int, str, float]:
    """The joint and limit (v_max, a_max, j_max) nearest to binding at an iterate."""
    o = _offsets(N, lean)
    nb = _block(N, lean)
    best = (0, "v_max", -1.0)
    for j in range(J):
        for k, name in (("v", "v_max"), ("a", "a_max"), ("u", "j_max")):
            seg = x[S + j * nb + o[k].start : S + j * nb + o[k].stop]
            m = float(np.abs(seg).max()) if seg.size else 0.0
            if m > best[2]:
                best = (j, name, m)
    return best
