"""The pieces of the jerk planner's default strategy that its end-to-end tests do not isolate.

References
----------
* The lean NLP's assembled derivatives (one interval's Jacobian and Lagrangian Hessian mapped over
  all intervals and scattered by index tables) against CasADi's own symbolic differentiation of the
  same rows as one SX graph, at random points: equal to rounding.
* A window whose decelerating start state lies a hair outside the state domain (as a committed state
  from the previous window can, to IPOPT's tolerance) still solves: the start's rows are data.
* The start fix on a constructed chain whose two adjacent segments leave the range, each fixable only at
  its outer end (the former one-segment-at-a-time fix left both infinite): finite, in range
  (Ruckig's synchronized profiles checked by the same exact rules the search uses), and no longer
  than rest at every fixed point, the candidate that is always finite.
"""

from __future__ import annotations

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from woodctl.reference import _jerk_nlp, _jerk_states  # noqa: E402


def _reference_rows(J: int, S: int, K: int):
    """The lean rows as one SX graph (the interval function inlined per joint), for CasADi's AD."""
    N = S * K
    nb = 4 * N + 3
    x, p = ca.SX.sym("x", S + J * nb), ca.SX.sym("p", 5 * J + 1)
    w, pi, rows = _jerk_nlp._lean_interval(K)
    F = ca.Function("F", [w, pi], [rows])
    T = ca.vertcat(*[ca.repmat(x[s], K, 1) for s in range(S)])
    g = []
    for j in range(J):
        b = x[S + j * nb : S + (j + 1) * nb]
        q, v, a, u = b[: N + 1], b[N + 1 : 2 * N + 2], b[2 * N + 2 : 3 * N + 3], b[3 * N + 3 :]
        W = ca.horzcat(q[:N], v[:N], a[:N], q[1:], v[1:], a[1:], u, T).T
        P = ca.repmat(ca.vertcat(*[p[k * J + j] for k in range(5)], p[5 * J]), 1, N)
        g.append(ca.vec(F.map(N)(W, P).T))
    return x, p, ca.vertcat(*g)


@pytest.mark.parametrize("J, S, K", [(4, 3, 6), (2, 5, 4), (3, 4, 5)])
def test_lean_derivatives_equal_casadi_ad(J, S, K):
    nlp, funcs = _jerk_nlp._lean_nlp(J, S, K)
    x, p, g = _reference_rows(J, S, K)
    assert nlp["x"].numel() == x.numel() and nlp["g"].numel() == g.numel() == J * S * K * _jerk_nlp.LEAN_ROWS
    lam = ca.SX.sym("lam", g.numel())
    ref_g = ca.Function("g", [x, p], [g])
    ref_jac = ca.Function("j", [x, p], [ca.jacobian(g, x)])
    ref_hes = ca.Function("h", [x, p, lam], [ca.triu(ca.hessian(ca.dot(lam, g), x)[0])])
    rng = np.random.default_rng(J * 100 + S * 10 + K)
    for _ in range(3):
        x0 = rng.uniform(-1.0, 1.0, x.numel())
        x0[:S] = rng.uniform(0.5, 2.0, S)  # durations (units of tau)
        p0 = np.concatenate(
            [rng.uniform(0.3, 1.0, J), rng.uniform(0.5, 2.0, J), rng.uniform(1.0, 20.0, J)]
            + [rng.uniform(-2.0, -0.5, J), rng.uniform(0.5, 2.0, J), [rng.uniform(0.2, 3.0)]]
        )
        l0 = rng.normal(size=g.numel())
        g1, jac1 = funcs["jac_g"](x0, p0)
        hes1 = funcs["hess_lag"](x0, p0, 1.0, l0)
        jr = ca.densify(ref_jac(x0, p0)).full()
        scale = 1.0 + float(np.abs(jr).max())
        np.testing.assert_allclose(g1.full().ravel(), ref_g(x0, p0).full().ravel(), atol=1e-14 * scale)
        np.testing.assert_allclose(ca.densify(jac1).full(), jr, atol=1e-14 * scale)
        hr = ca.densify(ref_hes(x0, p0, l0)).full()
        np.testing.assert_allclose(ca.densify(hes1).full(), hr, atol=1e-13 * (1.0 + float(np.abs(hr).max())))
        f1, gf1 = funcs["grad_f"](x0, p0)
        assert float(f1) == pytest.approx(x0[:S].sum(), rel=1e-15)
        np.testing.assert_array_equal(ca.densify(gf1).full().ravel(), np.r_[np.ones(S), np.zeros(x.numel() - S)])


def test_window_from_a_start_just_outside_the_state_domain_solves():
    # one joint, three segments; the start decelerates (a < 0 < v) on the domain's edge |v| + a^2 / (2 j) =
    # v_max, a hair outside: feasible (the velocity falls from there), but as rows of the window the start's
    # domain rows could not be met (IPOPT: 200 iterations, then Maximum_Iterations_Exceeded)
    vmax, amax, jmax = 0.6, 0.8, 1.6
    a0 = -0.5 * amax
    v0 = (vmax - a0**2 / (2 * jmax)) * (1 + 1e-9)
    lim = np.array([[vmax], [amax], [jmax], [0.0], [3.0]])
    wp = np.array([[0.2], [0.9], [1.6], [2.4]])
    K = 5
    solver, _ = _jerk_nlp.jerk_solver(1, 3, K, lean=True)
    T0 = np.full(3, 2.0)
    t = np.linspace(0.0, 1.0, 3 * K + 1)
    guess = (T0, 0.2 + 2.2 * t[None, :], np.zeros((1, t.size)), np.zeros((1, t.size)))
    out = _jerk_nlp.solve_segments(solver, guess, wp, (np.array([v0]), np.array([a0])), lim, K, 1e-3, lean=True)
    assert out["ok"], out["status"]
    assert np.all(out["T"] > 0.0)
    assert out["v_end"][0, -1] == 0.0 and out["a_end"][0, -1] == 0.0


def test_start_fix_with_two_adjacent_bad_segments():
    # one joint near the top of its range: it leaves point 1 upward fast and arrives at point 3 downward
    # fast, so segment 1 can only be fixed at point 1 and segment 2 only at point 3; fixing one segment at a
    # time (the former fix) left both infinite, since every option for one kept the other infinite
    lo, hi = np.array([0.0]), np.array([1.5])
    otg = _jerk_states.Otg(np.array([0.6]), np.array([0.8]), np.array([1.6]), lo, hi)
    wp = np.array([[0.5], [1.45], [0.8], [1.45], [0.5]])
    V = np.array([[0.0], [0.5], [0.0], [-0.5], [0.0]])
    A = np.zeros_like(V)
    before = otg.times(wp, V, A)
    assert np.isfinite(before[[0, 3]]).all() and not np.isfinite(before[[1, 2]]).any()
    T = _jerk_states.finite_times(wp, otg, V, A)
    assert np.all(np.isfinite(T))
    np.testing.assert_array_equal(T, otg.times(wp, V, A))  # the durations of the states that were set
    rest = otg.times(wp, np.zeros_like(V), np.zeros_like(A))
    assert np.all(np.isfinite(rest)) and T.sum() <= rest.sum() + 1e-12
