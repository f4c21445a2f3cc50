"""woodctl.swarm: convergence, bounds, seeding, the paper's formulas, coords bias, and ``woodctl bench``."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from woodctl.errors import UsageError
from woodctl.swarm import (METHODS, SwarmResult, circle_map, circle_sequence, constriction, default_params,
                           minimize, s_curve_inertia)
from woodctl.base.methods import SWARM_METHODS
from woodctl.swarm.golden import TAU, GoldenSection


def quadratic(c, w=None):
    c = np.asarray(c, float)
    w = np.ones_like(c) if w is None else np.asarray(w, float)

    def f(X):
        d = X - c
        return (w * d * d).sum(axis=-1)
    return f


# --------------------------------------------------------------------------- API
def test_methods_and_result_shapes():
    assert METHODS == SWARM_METHODS and set(METHODS) == {"pso", "spso", "cfpso", "goldsa", "goldspso"}
    f = quadratic([0.1, 0.2])
    r = minimize(f, -1, 1, method="pso", particles=6, iterations=7, dim=2, seed=0)
    assert isinstance(r, SwarmResult)
    assert r.x.shape == (2,) and isinstance(r.f, float) and r.history.shape == (8,)
    assert r.evaluations == 6 * 8 and r.method == "pso" and r.coords == "centered"
    assert r.params == default_params("pso")
    rr = minimize(f, [-1, -1], [1, 1], method="goldspso", particles=6, iterations=7, seed=0, runs=4)
    assert rr.x.shape == (4, 2) and rr.f.shape == (4,) and rr.history.shape == (4, 8)
    r0 = minimize(f, -1, 1, particles=6, iterations=0, dim=2, seed=0)      # initialisation only
    assert r0.history.shape == (1,) and r0.history[0] == r0.f and r0.evaluations == 6


@pytest.mark.parametrize("method", METHODS)
def test_history_is_best_so_far_and_f_is_the_value_at_x(method):
    f = quadratic([0.3, -0.4, 0.1])
    calls = []

    def counted(X):
        calls.append(X.shape)
        return f(X)
    r = minimize(counted, -2, 3, method=method, particles=9, iterations=25, dim=3, seed=4, runs=3)
    assert len(calls) == 26 and all(s == (3, 9, 3) for s in calls)
    assert r.evaluations == 9 * 26
    assert np.all(np.diff(r.history, axis=1) <= 0)
    np.testing.assert_array_equal(r.history[:, -1], r.f)
    np.testing.assert_allclose(f(r.x[:, None, :])[:, 0], r.f, rtol=1e-12, atol=1e-300)


# --------------------------------------------------------------------------- convergence
# Minimum at the centre of an asymmetric box: minimiser = mid, value 0 (closed
# form).  Tolerance on |x - mid| / (upper - lower).
CENTRE_TOL = {"pso": 2e-2, "spso": 1e-6, "cfpso": 1e-6, "goldsa": 1e-6, "goldspso": 1e-6}


@pytest.mark.parametrize("method", METHODS)
def test_converges_to_the_minimum_at_the_box_centre(method):
    lo, hi = np.array([1.0, -2.0, 10.0]), np.array([5.0, 0.0, 20.0])
    mid = 0.5 * (lo + hi)
    r = minimize(quadratic(mid, [1.0, 3.0, 0.5]), lo, hi, method=method, particles=20, iterations=300,
                 seed=2, runs=4)
    assert (np.abs(r.x - mid) / (hi - lo)).max() < CENTRE_TOL[method]


# Off-centre minimum in [-1, 1]^3: value 0 at c.  The velocity-based PSOs
# converge; the origin-contracting updates (SPSO's omega X, Gold-SA's
# X |sin R1|, eq. 30's lam omega X) have no fixed point away from the centre
# of their coordinates and only get near c (see docs/results.md, section 2).
OFF_TOL = {"pso": 1e-2, "spso": 1e-2, "cfpso": 1e-10, "goldsa": 1e-1, "goldspso": 1e-1}


@pytest.mark.parametrize("method", METHODS)
def test_converges_near_an_off_centre_minimum(method):
    c = np.array([0.3, -0.2, 0.5])
    f = quadratic(c)
    r = minimize(f, -1, 1, method=method, particles=20, iterations=300, dim=3, seed=7, runs=8)
    assert r.f.max() < OFF_TOL[method]


@pytest.mark.parametrize("coords", ["centered", "native"])
@pytest.mark.parametrize("method", METHODS)
def test_respects_bounds_and_finds_the_corner_minimum(method, coords):
    lo, hi = np.array([1.0, 1.0, 1.0]), np.array([5.0, 5.0, 5.0])
    seen = []

    def linear(X):                 # minimum of sum(x) over the box: the corner `lo`
        seen.append(X.copy())
        return X.sum(axis=-1)
    r = minimize(linear, lo, hi, method=method, particles=10, iterations=100, seed=1, runs=3, coords=coords)
    allx = np.concatenate(seen)
    assert np.all(allx >= lo) and np.all(allx <= hi)
    assert np.all((r.x >= lo) & (r.x <= hi))
    assert np.abs(r.x - lo).max() < 0.2


# --------------------------------------------------------------------------- seeding
@pytest.mark.parametrize("method", METHODS)
def test_reproducible_by_seed(method):
    f = quadratic([0.5, -0.5, 0.25, 0.0])
    kw = dict(method=method, particles=8, iterations=40, dim=4, runs=3)
    a = minimize(f, -1, 1, seed=123, **kw)
    b = minimize(f, -1, 1, seed=123, **kw)
    c = minimize(f, -1, 1, seed=124, **kw)
    for field in ("x", "f", "history"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.history, c.history)
    g = minimize(f, -1, 1, seed=np.random.default_rng(9), **kw)
    h = minimize(f, -1, 1, seed=np.random.default_rng(9), **kw)
    assert np.array_equal(g.history, h.history)
    ss = np.random.SeedSequence(77)
    assert np.array_equal(minimize(f, -1, 1, seed=ss, **kw).history, minimize(f, -1, 1, seed=ss, **kw).history)
    # the runs of a batch are independent runs, not copies
    assert len({tuple(row) for row in a.x}) == 3


def test_results_do_not_depend_on_the_random_block_size(monkeypatch):
    from woodctl.swarm import _core
    f = quadratic([0.2, 0.1])
    kw = dict(method="goldspso", particles=5, iterations=30, dim=2, seed=5, runs=2)
    a = minimize(f, -1, 1, **kw)
    monkeypatch.setattr(_core, "RANDOM_BLOCK_BYTES", 1)          # one iteration per block
    b = minimize(f, -1, 1, **kw)
    assert np.array_equal(a.history, b.history) and np.array_equal(a.x, b.x)


# --------------------------------------------------------------------------- the paper's formulas
def test_circle_map_matches_eq_23_by_hand():
    # k2 = mod(k1 + 0.2 - (0.5 / 2 pi) sin(2 pi k1), 1)
    assert circle_map(0.3) == pytest.approx(0.4243173271359343, abs=1e-15)   # 0.5 - 0.0795775*0.9510565
    assert circle_map(0.9) == pytest.approx(0.14677446418943196, abs=1e-15)  # 1.1 + 0.0795775*0.5877853 - 1
    assert circle_map(0.0) == pytest.approx(0.2, abs=1e-15)
    seq = circle_sequence(np.array([0.3, 0.9]), 3)
    assert seq.shape == (3, 2)
    np.testing.assert_allclose(seq[1], [0.4243173271359343, 0.14677446418943196], atol=1e-15)
    k3 = 0.4243173271359343 + 0.2 - 0.5 / (2 * math.pi) * math.sin(2 * math.pi * 0.4243173271359343)
    assert seq[2, 0] == pytest.approx(k3 % 1.0, abs=1e-14)


def test_goldspso_initial_population_is_a_circle_sequence_over_particles():
    lo, hi = np.array([1.0, -3.0]), np.array([5.0, 7.0])
    first = []

    def f(X):
        if not first:
            first.append(X.copy())
        return X.sum(axis=-1)
    minimize(f, lo, hi, method="goldspso", particles=12, iterations=1, seed=3, runs=2)
    k = (first[0] - lo) / (hi - lo)                           # (R, N, D) in [0, 1)
    nxt = circle_map(k[:, :-1, :])
    d = np.abs(nxt - k[:, 1:, :])
    np.testing.assert_allclose(np.minimum(d, 1 - d), 0, atol=1e-12)   # mod 1
    assert not np.allclose(k[0], k[1])                        # k(1) random per run


def test_s_curve_inertia_matches_eq_24():
    w = lambda it: s_curve_inertia(it, 100, 0.4, 0.9)       # noqa: E731
    assert w(0) == pytest.approx(0.4 + 0.5 * (1 + math.tanh(2)) / 2, abs=1e-15)
    assert w(0) == pytest.approx(0.8910068950189542, abs=1e-15)
    assert w(50) == pytest.approx(0.65, abs=1e-15)            # tanh(0) = 0: the midpoint
    assert w(100) == pytest.approx(0.4089931049810458, abs=1e-15)


def test_constriction_coefficient():
    assert constriction(4.1) == pytest.approx(2 / (2.1 + math.sqrt(0.41)), rel=1e-15)
    assert minimize(quadratic([0]), -1, 1, method="cfpso", particles=3, iterations=1).params["chi"] == \
        pytest.approx(0.7298437881283576, rel=1e-15)
    with pytest.raises(UsageError):
        constriction(4.0)


def _reference_narrowing(flags):
    """Tanyildizi & Demir's reference code, literally, for one run (no reset reached)."""
    a, b = -math.pi, math.pi
    x1 = a + (1 - TAU) * (b - a)
    x2 = a + TAU * (b - a)
    for improved in flags:
        if improved:
            b, x2 = x2, x1
            x1 = a + (1 - TAU) * (b - a)
        else:
            a, x1 = x1, x2
            x2 = a + TAU * (b - a)
        assert x1 != x2
    return x1, x2


def test_golden_section_is_the_reference_rule_mirrored():
    rng = np.random.default_rng(0)
    flags = rng.random((5, 40)) < 0.3
    gs = GoldenSection(5, 40, np.random.default_rng(1))
    x1, x2 = gs.coefficients()
    assert x1[0] == pytest.approx(-math.pi * (1 - TAU) + math.pi * TAU)        # eq. (26)
    assert x2[0] == pytest.approx(-math.pi * TAU + math.pi * (1 - TAU))        # eq. (27)
    gs.narrow(flags[:, :25])
    gs.narrow(flags[:, 25:])
    x1, x2 = gs.coefficients()
    for r in range(5):
        y1, y2 = _reference_narrowing(flags[r])
        # eq. 26-27 label the points the other way round: ours = -(reference),
        # so |x1 G - x2 X| is the same
        assert x1[r] == pytest.approx(-y1, abs=1e-12) and x2[r] == pytest.approx(-y2, abs=1e-12)


def test_golden_section_resets_when_the_interval_collapses():
    gs = GoldenSection(3, 100, np.random.default_rng(2))
    gs.narrow(np.zeros((3, 100), bool))       # 100 misses: 2 pi tau^100 would be 1e-20
    x1, x2 = gs.coefficients()
    assert np.all(gs.L > 1e-9)                # so it was reset on the way
    assert np.all(x1 != x2)
    assert np.all((-math.pi <= gs.a) & (gs.a + gs.L <= math.pi))


# --------------------------------------------------------------------------- coordinates
@pytest.mark.parametrize("method", ["goldsa", "goldspso", "spso"])
def test_native_coords_drift_to_the_lower_corner_centered_do_not(method):
    lo, hi = np.full(3, 1.0), np.full(3, 5.0)
    last = []

    def flat(X):                              # constant objective: no pull but the update's own
        last[:] = [X.copy()]
        return np.zeros(X.shape[:2])
    means = {}
    for coords in ("native", "centered"):
        minimize(flat, lo, hi, method=method, particles=20, iterations=50, seed=3, runs=10, coords=coords)
        means[coords] = last[0].mean()
    assert means["native"] < 2.6                # pulled toward x = 0, i.e. the corner (1, 1, 1)
    assert abs(means["centered"] - 3.0) < 0.2   # box centre
    # and on a problem whose optimum is the box centre, native is the less accurate
    f = quadratic([3.0, 3.0, 3.0])
    rn = minimize(f, lo, hi, method=method, particles=10, iterations=30, seed=3, runs=50, coords="native")
    rc = minimize(f, lo, hi, method=method, particles=10, iterations=30, seed=3, runs=50, coords="centered")
    assert rc.f.mean() < 1e-3 * rn.f.mean()


def test_coords_coincide_on_a_box_symmetric_about_zero():
    f = quadratic([10.0, -20.0, 5.0])
    kw = dict(method="goldspso", particles=8, iterations=60, dim=3, seed=5, runs=3)
    a = minimize(f, -100, 100, coords="native", **kw)
    b = minimize(f, -100, 100, coords="centered", **kw)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("kwargs, match", [
    (dict(method="nope"), "nope"),
    (dict(particles=0), "particles"),
    (dict(iterations=-1), "iterations"),
    (dict(runs=0), "runs"),
    (dict(coords="polar"), "polar"),
    (dict(params={"c9": 1}), "c9"),
    (dict(params={"random_per": "galaxy"}), "galaxy"),
    (dict(seed=-3), "seed"),
    (dict(seed=1.5), "seed"),
])
def test_bad_arguments_raise_usage_error(kwargs, match):
    args = dict(method="goldspso", particles=4, iterations=2, dim=2)
    args.update(kwargs)
    with pytest.raises(UsageError, match=match):
        minimize(quadratic([0, 0]), -1, 1, **args)


def test_bad_bounds_and_objective_shape():
    with pytest.raises(UsageError, match="lower"):
        minimize(quadratic([0, 0]), [1, 1], [1, 2], particles=3, iterations=1)
    with pytest.raises(UsageError, match="shape"):
        minimize(lambda X: X.sum(), -1, 1, particles=3, iterations=1, dim=2)
    with pytest.raises(ValueError):                           # UsageError is a ValueError
        minimize(quadratic([0, 0]), [0, 0, 0], [1, 1], particles=3, iterations=1)


# --------------------------------------------------------------------------- woodctl bench
TINY = ["--runs", "2", "--iters", "20", "--particles", "5", "--dim", "3"]


def _bench(tmp_path, name, *extra):
    from woodctl.cli import main
    out = tmp_path / name
    assert main(["bench", *TINY, "--out", str(out), *extra]) == 0
    return out


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_bench_writes_table_figure_and_is_reproducible(tmp_path, capsys):
    a = _bench(tmp_path, "a", "--seed", "4")
    rows = _rows(a / "table3.csv")
    assert len(rows) == 40 and list(rows[0]) == ["function", "algorithm", "mean", "best", "std"]
    assert {r["function"] for r in rows} == {f"F{i}" for i in range(1, 9)}
    assert {r["algorithm"] for r in rows} == set(METHODS)
    for r in rows:
        assert float(r["best"]) <= float(r["mean"]) and float(r["std"]) >= 0
    md = (a / "table3.md").read_text()
    assert "GoldS-PSO" in md and "(3.7325e+01)" in md             # paper's F1/PSO mean beside ours
    assert (a / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out, err = capsys.readouterr()
    assert "F8" in out and "40/40" in err
    b = _bench(tmp_path, "b", "--seed", "4")
    assert (a / "table3.csv").read_bytes() == (b / "table3.csv").read_bytes()
    c = _bench(tmp_path, "c", "--seed", "5")
    assert (a / "table3.csv").read_bytes() != (c / "table3.csv").read_bytes()


def test_bench_workers_do_not_change_the_numbers(tmp_path):
    one = _bench(tmp_path, "w1", "--workers", "1")
    two = _bench(tmp_path, "w2", "--workers", "2")
    assert (one / "table3.csv").read_bytes() == (two / "table3.csv").read_bytes()
    # a pair's numbers do not depend on which other pairs run
    sub = _bench(tmp_path, "sub", "--algorithms", "goldsa", "--functions", "F3")
    row = _rows(sub / "table3.csv")
    full = [r for r in _rows(one / "table3.csv") if (r["function"], r["algorithm"]) == ("F3", "goldsa")]
    assert row == full


def test_bench_statistics_do_not_underflow():
    from woodctl.commands.bench import stats
    mean, best, std = stats(np.array([1e-197, 3e-197]))
    assert mean == pytest.approx(2e-197) and best == 1e-197
    assert std == pytest.approx(math.sqrt(2) * 1e-197, rel=1e-12)     # sample std of {1, 3} is sqrt 2
    assert stats(np.array([0.0, 0.0])) == (0.0, 0.0, 0.0)
    assert stats(np.array([5.0])) == (5.0, 5.0, 0.0)


@pytest.mark.parametrize("flag, value", [
    ("--runs", "0"), ("--iters", "-5"), ("--particles", "x"), ("--dim", "0"), ("--workers", "0"),
    ("--algorithms", "pso,zzz"), ("--functions", "F1,F9"), ("--seed", "-1"), ("--coords", "polar"),
])
def test_bench_bad_flags(tmp_path, capsys, flag, value):
    import argparse
    from woodctl.cli import main
    from woodctl.commands import bench
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    ns = p.parse_args([flag, value, "--out", str(tmp_path / "o")])
    with pytest.raises(UsageError, match=flag):
        bench.run(ns)
    assert main(["bench", flag, value, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert flag in err and value in err


def test_golden_section_one_run_path_is_bit_identical_to_the_batched_path():
    # R = 1 runs in Python scalars (GoldenSection.narrow_one); the batched path must give the same bits,
    # through resets and with 0, 1, 2 and many improvements per call
    rng = np.random.default_rng(4)
    for N, p in [(50, 0.0), (50, 0.02), (50, 0.05), (7, 0.3), (200, 0.5), (1, 0.5)]:
        one = GoldenSection(1, N, np.random.default_rng(9))
        two = GoldenSection(2, N, np.random.default_rng(9))
        two.a[1], two.L[1], two.left[1] = 1e300, 1.0, 10 ** 9     # a second run that never resets
        for _ in range(60):
            flags = rng.random(N) < p
            if flags.any() or rng.random() < 0.5:
                one.narrow(flags[None])
            else:
                one.narrow_one(None, N)
            two.narrow(np.stack([flags, np.zeros(N, bool)]))
            assert (one.a[0], one.L[0], one.left[0]) == (two.a[0], two.L[0], two.left[0])
            assert one.coefficients_one() == (one.coefficients()[0][0], one.coefficients()[1][0])


# --------------------------------------------------------------------------- stopping rule and lazy objectives
def _stop_iteration(hist: np.ndarray, patience: int, tol: float) -> int | None:
    """First iteration at which every run went ``patience`` iterations without a > tol improvement (by hand)."""
    hist = np.atleast_2d(hist)
    ref, last = hist[:, 0].copy(), np.zeros(hist.shape[0], dtype=int)
    for it in range(1, hist.shape[1]):
        for r in range(hist.shape[0]):
            if hist[r, it] < ref[r] - tol:
                ref[r], last[r] = hist[r, it], it
        if np.all(it - last >= patience):
            return it
    return None


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("runs", [None, 3])
def test_stall_rule_stops_where_the_fixed_run_stalls(method, runs):
    f = quadratic([0.3, -0.2, 0.1])
    kw = dict(method=method, particles=20, iterations=400, seed=4, runs=runs, dim=3)
    full = minimize(f, -1.0, 1.0, **kw)
    for patience, tol in ((5, 1e-9), (15, 1e-6), (40, 0.0)):
        early = minimize(f, -1.0, 1.0, patience=patience, stall_tol=tol, **kw)
        k = _stop_iteration(full.history, patience, tol)
        k = 400 if k is None else k
        h = np.atleast_2d(early.history)
        assert h.shape[1] == k + 1
        np.testing.assert_array_equal(h, np.atleast_2d(full.history)[:, :k + 1])   # same run up to the stop
        assert early.evaluations == 20 * (k + 1)
        np.testing.assert_array_equal(np.atleast_1d(early.f), h[:, -1])


def test_patience_is_checked():
    with pytest.raises(UsageError, match="patience"):
        minimize(quadratic([0.0]), -1.0, 1.0, patience=0)


@pytest.mark.parametrize("method", ["goldspso", "goldsa", "cfpso"])
def test_lazy_range_refinement_gives_the_exact_objective_result(paper_task, method):
    """The swarm with bound + refine is bit for bit the swarm with the exact (range-including) objective."""
    from woodctl import load_task
    from woodctl.planner import timing_problem

    task = load_task(paper_task.source.replace("paper.toml", "range_b.toml"))
    prob = timing_problem(task)
    lazy = prob.objective()
    calls = []
    refine = lazy.refine
    lazy.refine = lambda X, F, need: (calls.append(None if need is None else int(need.sum())), refine(X, F, need))
    kw = dict(method=method, particles=30, iterations=120, seed=7)
    a = minimize(lazy, 1.0, 5.0, dim=3, **kw)
    b = minimize(lambda X: prob.evaluate(X[0])[None], 1.0, 5.0, dim=3, **kw)
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.x, b.x)
    assert calls[0] is None and sum(c for c in calls[1:]) < 30 * 120          # not every candidate is refined
    pj = prob.per_joint_batch()
    a = minimize(pj, 1.0, 5.0, dim=3, runs=4, **kw)
    b = minimize(lambda X: np.stack([s.evaluate(X[i]) for i, s in enumerate(prob.per_joint())]), 1.0, 5.0, dim=3,
                 runs=4, **kw)
    np.testing.assert_array_equal(a.history, b.history)
