"""3-5-3 construction and exact peaks against independent references."""

import numpy as np
import pytest

from woodctl.spline import PiecewisePolynomial, coeffs_353, peaks_353, poly_abs_max, real_roots_cubic

Q = np.array([[0.8, 1.2, 3.141, 0.0], [0.578, 0.868, 1.897, 1.047],
              [0.688, 0.567, 1.468, 1.771], [0.459, 0.964, 2.355, 0.754]])


def linear_system_353(t, x):
    """The paper's equations (13)-(15) as the full 14x14 linear system (reference)."""
    t1, t2, t3 = t
    A = np.zeros((14, 14))
    b = np.zeros(14)
    P = lambda tt, n: [tt**k for k in range(n)]  # noqa: E731
    V = lambda tt, n: [k * tt ** (k - 1) if k else 0.0 for k in range(n)]  # noqa: E731
    Acc = lambda tt, n: [k * (k - 1) * tt ** (k - 2) if k > 1 else 0.0 for k in range(n)]  # noqa: E731
    s1, s2, s3 = slice(0, 4), slice(4, 10), slice(10, 14)
    r = 0
    def row(cols_vals, rhs):
        nonlocal r
        for sl, vals, sign in cols_vals:
            A[r, sl] += sign * np.asarray(vals)
        b[r] = rhs
        r += 1
    row([(s1, P(0, 4), 1)], x[0]); row([(s1, V(0, 4), 1)], 0); row([(s1, Acc(0, 4), 1)], 0)
    row([(s1, P(t1, 4), 1)], x[1]); row([(s2, P(0, 6), 1)], x[1])
    row([(s1, V(t1, 4), 1), (s2, V(0, 6), -1)], 0); row([(s1, Acc(t1, 4), 1), (s2, Acc(0, 6), -1)], 0)
    row([(s2, P(t2, 6), 1)], x[2]); row([(s3, P(0, 4), 1)], x[2])
    row([(s2, V(t2, 6), 1), (s3, V(0, 4), -1)], 0); row([(s2, Acc(t2, 6), 1), (s3, Acc(0, 4), -1)], 0)
    row([(s3, P(t3, 4), 1)], x[3]); row([(s3, V(t3, 4), 1)], 0); row([(s3, Acc(t3, 4), 1)], 0)
    return np.linalg.solve(A, b)


def test_coefficients_match_paper_linear_system():
    rng = np.random.default_rng(3)
    T = rng.uniform(1, 5, (20, 3))
    C = coeffs_353(T, Q)  # (20, 4, 3, 6)
    for i in range(20):
        for j in range(4):
            ref = linear_system_353(T[i], Q[:, j])
            got = np.concatenate([C[i, j, 0, :4], C[i, j, 1, :6], C[i, j, 2, :4]])
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11)
            assert np.all(C[i, j, [0, 2], 4:] == 0)


def test_rest_to_rest_continuity_and_waypoints():
    T = np.array([2.3, 3.1, 1.7])
    pp = PiecewisePolynomial(np.r_[0, np.cumsum(T)], coeffs_353(T, Q))
    np.testing.assert_allclose(pp(pp.breaks), Q, atol=1e-12)
    for nu in (1, 2):
        np.testing.assert_allclose(pp(np.array([0.0, pp.breaks[-1]]), nu), 0.0, atol=1e-12)
    assert pp.continuity_defect(2).max() < 1e-12


def test_batched_peaks_equal_general_roots_and_bound_dense_samples():
    rng = np.random.default_rng(7)
    T = rng.uniform(1, 5, (200, 3))
    fast = peaks_353(T, Q, jerk=True)
    C = coeffs_353(T, Q)
    for i in range(0, 200, 10):
        pp = PiecewisePolynomial(np.r_[0, np.cumsum(T[i])], C[i])
        gen = pp.peaks(3)
        np.testing.assert_allclose(fast[i], gen, rtol=1e-11, atol=1e-13)
        tt = np.union1d(np.linspace(0, pp.duration, 40001), pp.breaks)
        for nu in (1, 2):
            sampled = np.abs(pp(tt, nu)).max(axis=0)
            assert np.all(sampled <= gen[:, nu - 1] * (1 + 1e-12))      # exact >= any sample
            assert np.all(gen[:, nu - 1] - sampled <= 1e-5 * gen[:, nu - 1])  # and tight


def test_scaling_law():
    """Times s*t give q(t/s): v/s, a/s^2, j/s^3 (checked against the batched solver)."""
    rng = np.random.default_rng(11)
    T = rng.uniform(1, 3, (50, 3))
    s = rng.uniform(0.5, 2.0, (50, 1))
    base = peaks_353(T, Q, jerk=True)
    scaled = peaks_353(T * s, Q, jerk=True)
    np.testing.assert_allclose(scaled[..., 0], base[..., 0] / s, rtol=1e-10)
    np.testing.assert_allclose(scaled[..., 1], base[..., 1] / s**2, rtol=1e-10)
    np.testing.assert_allclose(scaled[..., 2], base[..., 2] / s**3, rtol=1e-10)
    # and the trajectories themselves: q_s(t) = q(t/s)
    t0 = T[0]
    pa = PiecewisePolynomial(np.r_[0, np.cumsum(t0)], coeffs_353(t0, Q))
    pb = PiecewisePolynomial(np.r_[0, np.cumsum(1.7 * t0)], coeffs_353(1.7 * t0, Q))
    tt = np.linspace(0, pb.duration, 333)
    np.testing.assert_allclose(pb(tt), pa(tt / 1.7), atol=1e-12)


@pytest.mark.parametrize("roots", [(0.2, 0.5, 0.9), (0.3, 0.3, 0.7), (-1.0, 2.0, 0.5)])
def test_cubic_roots_closed_form(roots):
    c = np.poly(roots)  # highest first
    got = real_roots_cubic(*c)
    for r in roots:
        assert np.min(np.abs(got - r)) < 1e-7


def test_cubic_roots_degenerate_leading_coefficient():
    got = real_roots_cubic(1e-18, 1.0, -1.0, 0.21)  # ~ x^2 - x + 0.21 = (x-0.3)(x-0.7)
    for r in (0.3, 0.7):
        assert np.min(np.abs(got - r)) < 1e-9


def test_poly_abs_max_against_numpy_roots():
    rng = np.random.default_rng(5)
    for _ in range(50):
        c = rng.standard_normal(6)
        T = rng.uniform(0.5, 3)
        d = np.polynomial.polynomial.polyder(c)
        crit = [r.real for r in np.roots(d[::-1]) if abs(r.imag) < 1e-9 and 0 <= r.real <= T]
        pts = np.array([0.0, T] + crit)
        ref = np.abs(np.polynomial.polynomial.polyval(pts, c)).max()
        assert poly_abs_max(c, T) == pytest.approx(ref, rel=1e-10)


def test_paper_joint1_times_violate_acceleration():
    """The paper's GoldS-PSO joint-1 times (Table 5) exceed a_max = 0.8 under the exact check."""
    pk = peaks_353(np.array([2.1107, 2.9540, 2.0025]), Q)
    assert pk[0, 1] == pytest.approx(0.8569, abs=5e-4)
    assert pk[0, 1] > 0.8


# --------------------------------------------------------------------------- Peaks353 (the swarm's hot path)
def _general_peaks(T, q):
    """|v|, |a| peaks by the general companion-root path of PiecewisePolynomial.peaks, batched over samples."""
    from woodctl.spline import polyder
    C = coeffs_353(T, q)                                      # (n, J, 3, 6)
    dur = np.broadcast_to(T[:, None, :], C.shape[:3])
    return np.stack([poly_abs_max(polyder(C, nu), dur).max(axis=-1) for nu in (1, 2)], axis=-1)


def _near_degenerate_times(q, n, rng):
    """Times at which some joint's quintic top coefficient c5 (nearly) vanishes.

    c5 = 6 D2 - 9 D1 r1 - 3 D1 r1^2 - 9 D3 r3 - 3 D3 r3^2 with r1 = t2/t1, r3 = t2/t3
    (D_k the joint's displacement over segment k): pick r1, solve for r3, perturb
    it by a relative 0 .. 1e-2, so the acceleration cubic is nearly quadratic.
    """
    D1, D2, D3 = q[1] - q[0], q[2] - q[1], q[3] - q[2]
    out = []
    while len(out) < n:
        j = rng.integers(q.shape[1])
        r1 = rng.uniform(0.2, 5.0)
        a, b, c = -3 * D3[j], -9 * D3[j], 6 * D2[j] - 9 * D1[j] * r1 - 3 * D1[j] * r1 ** 2
        disc = b * b - 4 * a * c
        if a == 0 or disc < 0:
            continue
        for r3 in ((-b + np.sqrt(disc)) / (2 * a), (-b - np.sqrt(disc)) / (2 * a)):
            if 0.05 < r3 < 20:
                eps = rng.choice([0.0, 1e-16, 1e-14, 1e-12, 1e-10, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2])
                r3 *= 1 + eps * rng.choice([-1, 1])
                t2 = rng.uniform(0.5, 5.0)
                out.append([t2 / r1, t2, t2 / r3])
    return np.array(out[:n])


@pytest.mark.parametrize("case", range(4))
def test_peaks353_equals_general_companion_roots(case, monkeypatch):
    from woodctl.spline import Peaks353
    rng = np.random.default_rng(100 + case)
    q = Q if case == 0 else rng.normal(size=(4, 5)) * [0.01, 1.0, 100.0][case - 1]
    fast = Peaks353(q)
    calls = []
    orig = Peaks353._fix_degenerate
    monkeypatch.setattr(Peaks353, "_fix_degenerate", lambda self, *a: (calls.append(1), orig(self, *a)))
    for T in (rng.uniform(0.3, 6.0, (1500, 3)), _near_degenerate_times(q, 1500, rng)):
        ref = _general_peaks(T, q)
        for batch in (T, T[:50], T[:1]):                      # batch sizes use separate scratch arrays
            got = fast(batch)
            assert got.shape == (len(batch), q.shape[1], 2)
            np.testing.assert_allclose(got, ref[: len(batch)], rtol=1e-12, atol=0)
    assert calls                                              # the near-degenerate path was exercised
    # and literally PiecewisePolynomial.peaks on a subset
    T = np.concatenate([rng.uniform(0.3, 6.0, (40, 3)), _near_degenerate_times(q, 40, rng)])
    C = coeffs_353(T, q)
    got = fast(T)
    for i in range(len(T)):
        pp = PiecewisePolynomial(np.r_[0, np.cumsum(T[i])], C[i])
        np.testing.assert_allclose(got[i], pp.peaks(2), rtol=1e-12, atol=0)


def test_peaks353_limits_scale_and_special_joints():
    from woodctl.spline import Peaks353
    rng = np.random.default_rng(8)
    q = np.column_stack([Q, np.full(4, 0.7)])                 # a joint that does not move: peaks 0
    q[:, 1] = [0.0, 1.0, 2.0, 3.0]                            # equal steps
    vm, am = rng.uniform(0.3, 2.0, 5), rng.uniform(0.3, 2.0, 5)
    T = rng.uniform(1.0, 5.0, (2, 7, 3))                      # any leading batch shape
    pk = Peaks353(q)(T)
    assert pk.shape == (2, 7, 5, 2) and np.all(pk[..., 4, :] == 0.0)
    np.testing.assert_allclose(pk, _general_peaks(T.reshape(-1, 3), q).reshape(pk.shape), rtol=1e-12, atol=1e-15)
    r = Peaks353(q, vm, am)(T)
    np.testing.assert_allclose(r, pk / np.stack([vm, am], -1), rtol=1e-13)
    s = Peaks353(q, vm, am).scale(T)
    assert s.shape == (2, 7)
    np.testing.assert_allclose(s, np.maximum(r[..., 0], np.sqrt(r[..., 1])).max(axis=-1), rtol=1e-14)
    lo = float(np.median(s * T.min(axis=-1)))                 # binds for about half the candidates
    sl = Peaks353(q, vm, am, lower=lo).scale(T)               # kept inside a lower bound on the times
    np.testing.assert_allclose(sl, np.maximum(s, lo / T.min(axis=-1)), rtol=1e-15)
    assert np.any(sl > s) and np.any(sl == s)
    assert Peaks353(q)(np.empty((0, 3))).shape == (0, 5, 2)
    assert np.all(np.isnan(Peaks353(q)(np.array([[np.nan, 2.0, 2.0]]))[:, :4]))
