"""The jerk-limited planner against references, not against its own earlier output.

References
----------
* Closed forms of the 1-D time-optimal rest-to-rest jerk-limited motion (all phases of equal
  length, so the K-interval grid holds the continuous optimum exactly): jerk-bound only,
  ``T = (32 d / j)^(1/3)``; acceleration reached, ``d = 6 a^3 / j^2``, ``T = 6 a / j``.
* The scaling law: limits ``(lam v, lam^2 a, lam^3 j)`` give the same motion ``lam`` times faster.
* The global NLP (the ``"global"`` strategy, K = 20) on small tasks: the default (Ruckig segments
  between searched path-point states) and the windowed NLP are no more than 0.2 % slower.
* The paper's task: the issue's bounds (2 a_max: <= 4.06 s, 10 a_max: <= 3.48 s); never below the
  bang-bang (unbounded jerk) lower bound 3.359 s; shorter than the 3-5-3 optimum 7.4756 s; at
  10 a_max not longer than TOPP-RA (jerk unbounded) on the same points.
* One segment rest to rest: no joint faster than its own 1-D bang-bang time.
* Feasibility only from the plan's coefficients (``Plan.verify(task)``: v, a, j and the range), plus a
  dense sampled cross-check of |v| and |a| that shares no code with it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("casadi")

from woodctl.errors import InfeasibleError, TaskError, UsageError
from woodctl.planner import plan_jerk
from woodctl.reference import _casadi, _jerk_nlp, _jerk_ruckig, _jerk_states
from woodctl.reference import jerk as jerk_mod
from woodctl.reference.jerk import solve_jerk
from woodctl.task import load_task
from woodctl.base.tolerance import REL_TOL

ROOT = pathlib.Path(__file__).resolve().parents[1]
SYNC_OPT = 7.4756  # the 3-5-3 synchronized optimum of the paper task
BANG_BANG_LOWER = 3.359  # v/a limits only, same points (lower bound for any jerk limit)


def _plan(task, K=20, strategy=None):
    """The planner's jerk Plan with the given strategy (None: the default)."""
    return plan_jerk(task, K=K, strategy=strategy)


def _check(p, task, K=None):
    P, J = task.waypoints.shape
    if K is not None:  # the NLP strategies: K equal intervals per segment
        assert p.coefficients.shape == (J, (P - 1) * K, 4)
        np.testing.assert_array_equal(p.waypoint_times, p.breaks[::K])
    else:  # Ruckig: the path points are among the breaks, at least 3 pieces per segment
        assert np.all(np.isin(p.waypoint_times, p.breaks))
        assert p.coefficients.shape[1] >= 3 * (P - 1)
    assert (p.method, p.mode) == ("jerk", "sync") and p.waypoint_times.shape == (P,)
    rep = p.verify(task)
    assert rep.feasible, rep.violations
    assert np.all(rep.ratios <= 1 + REL_TOL)
    lo, hi = np.array([j.range for j in task.joints]).T
    assert np.all(rep.position[:, 0] >= lo - 1e-12) and np.all(rep.position[:, 1] <= hi + 1e-12)
    np.testing.assert_allclose(p.pp(p.waypoint_times, 0), task.waypoints, atol=1e-9)
    assert p.pp.continuity_defect(2).max() <= 1e-9
    for t in (0.0, p.total_time):
        np.testing.assert_allclose(p.pp(t, 1), 0.0, atol=1e-9)
        np.testing.assert_allclose(p.pp(t, 2), 0.0, atol=1e-9)
    t = np.union1d(np.linspace(0.0, p.total_time, 20001), p.breaks)  # sampled cross-check, not the contract
    sampled = np.stack([np.abs(p.pp(t, 1)).max(0), np.abs(p.pp(t, 2)).max(0)], axis=-1)
    assert np.all(sampled <= np.array([[j.v_max, j.a_max] for j in task.joints]) * (1 + 1e-9))


def _one_axis(paper_task, d, v, a, j):
    """Joint 1 (X) moves by d from 0.1 with limits (v, a, j); the others stand still."""
    wp = np.tile(paper_task.waypoints[0], (2, 1))
    wp[:, 0] = [0.1, 0.1 + d]
    joints = (dataclasses.replace(paper_task.joints[0], v_max=v, a_max=a, j_max=j),) + tuple(
        dataclasses.replace(jt, j_max=5 * jt.a_max) for jt in paper_task.joints[1:]
    )
    return dataclasses.replace(paper_task, joints=joints, waypoints=wp)


@pytest.mark.parametrize("strategy", ["ruckig", "global"])
def test_closed_form_jerk_bound_only(paper_task, strategy):
    # four phases +j, -j, -j, +j of length t: d = 2 j t^3, peaks a = j t, v = j t^2 (below the limits)
    j, d = 2.0, 0.2
    T = (32 * d / j) ** (1 / 3)
    task = _one_axis(paper_task, d, v=0.6, a=0.8, j=j)
    assert j * (T / 4) < 0.8 and j * (T / 4) ** 2 < 0.6
    K = 8 if strategy == "global" else None
    p = _plan(task, K=8, strategy=strategy)
    _check(p, task, K)
    assert p.total_time == pytest.approx(T, rel=1e-7)


@pytest.mark.parametrize("strategy", ["ruckig", "global"])
def test_closed_form_acceleration_reached(paper_task, strategy):
    # six phases of length t = a / j (+j, 0, -j, -j, 0, +j): d = 6 a^3 / j^2, T = 6 a / j, v peak 2 a^2 / j
    a, j = 0.5, 1.6
    d, T = 6 * a**3 / j**2, 6 * a / j
    task = _one_axis(paper_task, d, v=0.9, a=a, j=j)
    assert 2 * a * a / j < 0.9
    K = 12 if strategy == "global" else None
    p = _plan(task, K=12, strategy=strategy)
    _check(p, task, K)
    assert p.total_time == pytest.approx(T, rel=1e-7)
    assert p.peaks[0]["acceleration"] == pytest.approx(a, rel=1e-6)


def test_closed_form_velocity_reached(paper_task):
    # seven phases: jerk t1 = a / j, constant a for t2, -j for t1, cruise at v, mirrored:
    # v = a t1 + a t2 (t1 + t2 = v / a), d = v (v / a + a / j) + v tc, T = 2 (v / a + a / j) - ... closed form:
    # T = d / v + v / a + a / j when the cruise exists (d >= v (v / a + a / j))
    v, a, j = 0.3, 0.6, 2.4
    d = 0.6
    assert d >= v * (v / a + a / j)
    T = d / v + v / a + a / j
    task = _one_axis(paper_task, d, v=v, a=a, j=j)
    p = plan_jerk(task)
    _check(p, task)
    assert p.total_time == pytest.approx(T, rel=1e-9)
    assert p.peaks[0]["velocity"] == pytest.approx(v, rel=1e-9)


def test_scaling_law(paper_task):
    lam = 2.0
    base = paper_task.with_jerk_scale(2.0)
    fast = dataclasses.replace(
        base,
        joints=tuple(
            dataclasses.replace(jt, v_max=lam * jt.v_max, a_max=lam**2 * jt.a_max, j_max=lam**3 * jt.j_max)
            for jt in base.joints
        ),
    )
    for strategy in ("ruckig", "global"):
        s1, s2 = solve_jerk(base, K=10, strategy=strategy), solve_jerk(fast, K=10, strategy=strategy)
        assert s2.waypoint_times[-1] == pytest.approx(s1.waypoint_times[-1] / lam, rel=1e-6)


def _random_task(paper_task, n, seed, scale=2.0):
    """``n`` random path points inside the paper's ranges (as bench/bench_scale.py draws them)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.1, 0.1, -1.4, -1.4]), np.array([0.9, 1.4, 1.4, 1.4])
    return dataclasses.replace(paper_task.with_jerk_scale(scale), waypoints=lo + rng.random((n, 4)) * (hi - lo))


def test_range_kept_where_the_unconstrained_optimum_leaves_it(paper_task):
    task = _random_task(paper_task, 8, 1)
    wp = task.waypoints
    lim = np.vstack([task.v_max, task.a_max, task.j_max] + list(np.array([j.range for j in task.joints]).T))
    K = 10
    # the global NLP without the range certificate (positions bounded at the nodes only) leaves X's range
    solver, _ = _jerk_nlp.jerk_solver(4, 7, K, with_range=False)
    guess = jerk_mod._quintic_rest_guess(wp, task.v_max, task.a_max, task.j_max, K)
    out = _jerk_nlp.solve_segments(solver, guess, wp, (np.zeros(4), np.zeros(4)), lim, K, jerk_mod.T_MIN, False)
    assert out["ok"]
    with pytest.raises(InfeasibleError, match=r"joint 1 \(X\) leaves its range \[0, 1\]") as ei:
        jerk_mod._exact_result(task, wp, lim, {**out, "log": []}, K)
    assert ei.value.exit_code == 3
    # both strategies keep to the range, exactly from the coefficients, using the certificate
    for strategy in ("window", "global"):
        sol = solve_jerk(task, K=K, strategy=strategy)
        assert any(a.get("range_certificate") for a in sol.info["attempts"])
        assert sol.waypoint_times[-1] >= out["T"].sum() * (1 - 1e-9)  # the range costs time, never gains it
    p = plan_jerk(task, K=K)
    _check(p, task)
    assert p.verify(task).position[0, 1] <= 1.0 + 1e-12


def test_range_repair_when_ruckig_leaves_the_range(paper_task, monkeypatch):
    # states searched without the range (the search itself rejects out-of-range segments): at them,
    # Ruckig's segment between path points 3 and 4 takes Z out of its range (Ruckig ignores ranges)
    task = _random_task(paper_task, 5, 15, scale=10.0)
    wp = task.waypoints
    lim = np.vstack([task.v_max, task.a_max, task.j_max] + list(np.array([j.range for j in task.joints]).T))
    free = _jerk_states.Otg(*lim[:3], np.full(4, -1e3), np.full(4, 1e3))
    V, A, T = _jerk_states.initial_states(wp, free)
    with _casadi.interruptible("test") as mon:
        _jerk_states.refine_states(wp, free, V, A, T, mon)
    otg = _jerk_states.Otg(*lim)
    names = [j.name for j in task.joints]
    out = _jerk_ruckig.ruckig_plan(wp, V.copy(), A.copy(), otg, lim, names, "t")
    assert [2, 1] in [list(r) for r in out["repairs"]]
    lo, hi = jerk_mod.poly_min_max(out["coeffs"], np.broadcast_to(np.diff(out["breaks"]), out["coeffs"].shape[:2]))
    assert np.all(lo.min(axis=1) >= lim[3]) and np.all(hi.max(axis=1) <= lim[4])
    assert out["T"].sum() >= T.sum()  # the repair costs time, never gains it
    p = plan_jerk(task)  # the default keeps to the range
    _check(p, task)
    monkeypatch.setattr(_jerk_ruckig, "REPAIR_FACTORS", ())  # no repair: the exact check refuses
    with pytest.raises(
        InfeasibleError,
        match=r"t: jerk planner: joint 2 \(Z\) leaves its range bound (0|1\.5) by "
        r".* between path points 3 and 4, even at rest at both",
    ) as ei:
        _jerk_ruckig.ruckig_plan(wp, V.copy(), A.copy(), otg, lim, names, "t")
    assert ei.value.exit_code == 3


@pytest.mark.parametrize("scale", [2.0, 10.0])
def test_default_against_global_on_random_tasks(paper_task, scale):
    task = _random_task(paper_task, 8, 1, scale=scale)
    p = plan_jerk(task)
    _check(p, task)
    ref = solve_jerk(task, K=20, strategy="global")
    assert p.total_time <= ref.waypoint_times[-1] * (1 + 2e-3)


def test_window_against_global_on_a_random_task(paper_task):
    task = _random_task(paper_task, 11, 3)
    p = _plan(task, K=10, strategy="window")
    _check(p, task, 10)
    assert p.info["strategy"] == "window" and p.info["windows"] == len(p.info["window_iterations"]) >= 2
    ref = solve_jerk(task, K=10, strategy="global")
    assert p.total_time <= ref.waypoint_times[-1] * (1 + 2e-3)


def test_memory_cap_names_the_flag_before_building(paper_task):
    with pytest.raises(UsageError, match=r"--jerk-intervals: 10000000 intervals per segment .* GiB") as ei:
        solve_jerk(paper_task.with_jerk_scale(2.0), K=10_000_000)
    assert ei.value.exit_code == 2
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "woodctl.cli",
            "plan",
            str(ROOT / "examples" / "paper.toml"),
            "--method",
            "jerk",
            "--jerk-scale",
            "2",
            "--jerk-intervals",
            "10000000",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2
    # the command line refuses it first (its own cap), the library by the memory estimate: both name flag and value
    assert r.stderr.count("\n") == 1 and "--jerk-intervals" in r.stderr and "10000000" in r.stderr


def test_bad_strategy_and_k(paper_task):
    with pytest.raises(UsageError, match="strategy"):
        solve_jerk(paper_task.with_jerk_scale(2.0), strategy="fast")
    with pytest.raises(UsageError, match="--jerk-intervals"):
        solve_jerk(paper_task.with_jerk_scale(2.0), K=0)


# the paper's task and the examples (moved from tests/test_reference.py)


@pytest.fixture(scope="module")
def jerk2(paper_task):
    return plan_jerk(paper_task, jerk_scale=2.0)


@pytest.fixture(scope="module")
def jerk10(paper_task):
    return plan_jerk(paper_task, jerk_scale=10.0)


def test_jerk_scale_2(paper_task, jerk2):
    _check(jerk2, paper_task.with_jerk_scale(2.0))
    assert jerk2.info["strategy"] == "ruckig"
    assert BANG_BANG_LOWER <= jerk2.total_time <= 4.06
    assert jerk2.total_time < SYNC_OPT
    np.testing.assert_allclose([j.j_max for j in jerk2.joints], 2.0 * paper_task.a_max)
    # the jerk limit binds somewhere
    assert jerk2.verify().ratios[:, 2].max() == pytest.approx(1.0, abs=1e-6)


def test_jerk_scale_10(paper_task, jerk10, jerk2):
    _check(jerk10, paper_task.with_jerk_scale(10.0))
    assert BANG_BANG_LOWER <= jerk10.total_time <= 3.48
    assert jerk10.total_time < jerk2.total_time


def test_jerk_scale_10_not_longer_than_toppra(paper_task, jerk10):
    pytest.importorskip("toppra")
    spec = importlib.util.spec_from_file_location("toppra_ref", ROOT / "bench" / "toppra_ref.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    duration, _, _ = mod.toppra_plan(paper_task, gridpoints=1001)
    assert 3.47 <= duration <= 3.51
    assert jerk10.total_time <= duration


@pytest.mark.parametrize("scale", [2.0, 10.0])
def test_global_nlp_structure_and_default_against_it(paper_task, jerk2, jerk10, scale):
    task = paper_task.with_jerk_scale(scale)
    ref = _plan(task, 20, "global")
    _check(ref, task, 20)
    assert ref.info["strategy"] == "global"
    assert BANG_BANG_LOWER <= ref.total_time <= (4.08 if scale == 2.0 else 3.49)
    default = jerk2 if scale == 2.0 else jerk10
    assert default.total_time <= ref.total_time * (1 + 2e-3)


def test_jerk_warm_starts_agree(paper_task, jerk10):
    task = paper_task.with_jerk_scale(10.0)
    # the global NLP from the rest-at-every-point profile instead of the 3-5-3 optimum: same optimum
    ref = _plan(task, 20, "global")
    p = solve_jerk(task, K=20, warm_start=[2.0, 2.0, 2.0], strategy="global")
    assert p.info["warm_start"] == "segment times"
    assert p.waypoint_times[-1] == pytest.approx(ref.total_time, rel=1e-6)
    # the default takes segment durations as one more start (the best refined start is kept): never worse
    d = solve_jerk(task, warm_start=[2.0, 2.0, 2.0])
    assert len(d.info["initial_totals"]) == len(jerk10.info["initial_totals"]) + 1
    assert d.waypoint_times[-1] <= jerk10.total_time * (1 + 1e-9)


@pytest.mark.parametrize("name, points", [("two_points.toml", 2), ("six_points.toml", 6)])
def test_jerk_examples(name, points):
    task = load_task(ROOT / "examples" / name)
    assert task.waypoints.shape == (points, 4)
    assert task.j_max is not None
    p = plan_jerk(task)
    _check(p, task)
    np.testing.assert_allclose([j.j_max for j in p.joints], task.j_max)
    ref = _plan(task, 10, "global")
    _check(ref, task, 10)
    assert p.total_time <= ref.total_time * (1 + 2e-3)


def test_two_points_lower_bound():
    # one segment, rest to rest: no joint can be faster than its own 1-D bang-bang time
    task = load_task(ROOT / "examples" / "two_points.toml")
    d = np.abs(task.waypoints[1] - task.waypoints[0])
    v, a = task.v_max, task.a_max
    t_bb = np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    for p in (plan_jerk(task), _plan(task, 10, "global")):
        assert p.total_time >= t_bb.max() * (1 - 1e-9)


def test_missing_j_max_is_a_task_error(paper_task):
    assert paper_task.j_max is None
    with pytest.raises(
        TaskError, match=r"robot\.joints\[0\]\.j_max: missing; needed by --method jerk, or pass --jerk-scale"
    ) as ei:
        plan_jerk(paper_task)
    assert ei.value.exit_code == 2


def test_bad_jerk_arguments(paper_task):
    with pytest.raises(UsageError, match="K"):
        plan_jerk(paper_task, K=0, jerk_scale=2.0)
    with pytest.raises(UsageError, match="--jerk-scale"):
        plan_jerk(paper_task, jerk_scale=-1.0)


def test_no_start_with_finite_times_falls_back_to_the_fixed_point(paper_task, monkeypatch):
    # the lean NLP's states leave a range in some segment even after the fixes (seen at 128 points with
    # the lean K = 6): the search then starts from the spline/Ruckig fixed point instead of failing
    task = _random_task(paper_task, 8, 1)
    real, calls = _jerk_ruckig.finite_times, []

    def first_infinite(wp, otg, V, A):
        calls.append(1)
        T = real(wp, otg, V, A)
        return np.full_like(T, np.inf) if len(calls) == 1 else T

    monkeypatch.setattr(_jerk_ruckig, "finite_times", first_infinite)
    p = plan_jerk(task)
    _check(p, task)
    assert p.info["warm_start"] == "spline/Ruckig fixed point"
    assert len(calls) == 2 and len(p.info["initial_totals"]) == 1
