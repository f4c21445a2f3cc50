"""The jerk-limited planner against references, not against its own earlier output.

References
----------
* Closed forms of the 1-D time-optimal rest-to-rest jerk-limited motion (all phases of equal
  length, so the K-interval grid holds the continuous optimum exactly): jerk-bound only,
  ``T = (32 d / j)^(1/3)``; acceleration reached, ``d = 6 a^3 / j^2``, ``T = 6 a / j``.
* The scaling law: limits ``(lam v, lam^2 a, lam^3 j)`` give the same motion ``lam`` times faster.
* The global NLP (the ``"global"`` strategy, K = 20) on small tasks: the default (Ruckig segments
  between searched path-point states) and the windowed NLP are no more than 0.2 % slower.
* The paper's task: the issue's bounds (2 a_max: <= 4.06 s, 10 a_max: <= 3.48 s).
* Feasibility only from the plan's coefficients (``Plan.verify(task)``: v, a, j and the range).
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("casadi")

from woodctl.errors import InfeasibleError, UsageError  # noqa: E402
from woodctl.planner import plan_jerk  # noqa: E402
from woodctl.reference import _casadi, _jerk_nlp, _jerk_ruckig, _jerk_states, jerk as jerk_mod  # noqa: E402
from woodctl.reference.jerk import solve_jerk  # noqa: E402
from woodctl.spline import PiecewisePolynomial  # noqa: E402
from woodctl.trajectory import Plan, limits_of  # noqa: E402
from woodctl.tolerance import REL_TOL  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _plan(task, K=20, strategy=None):
    """A Plan from solve_jerk with the given strategy (plan_jerk takes the default)."""
    sol = solve_jerk(task, K=K, strategy=strategy)
    return Plan(PiecewisePolynomial(sol.breaks, sol.coeffs), limits_of(task.joints), task.waypoints.copy(),
                sol.waypoint_times, method="jerk", mode="sync", info=sol.info)


def _check(p, task, K=None):
    P, J = task.waypoints.shape
    if K is not None:                                   # the NLP strategies: K equal intervals per segment
        assert p.coefficients.shape == (J, (P - 1) * K, 4)
        np.testing.assert_array_equal(p.waypoint_times, p.breaks[::K])
    else:
        assert np.all(np.isin(p.waypoint_times, p.breaks))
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


def _one_axis(paper_task, d, v, a, j):
    """Joint 1 (X) moves by d from 0.1 with limits (v, a, j); the others stand still."""
    wp = np.tile(paper_task.waypoints[0], (2, 1))
    wp[:, 0] = [0.1, 0.1 + d]
    joints = (dataclasses.replace(paper_task.joints[0], v_max=v, a_max=a, j_max=j),) + tuple(
        dataclasses.replace(jt, j_max=5 * jt.a_max) for jt in paper_task.joints[1:])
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
    d, T = 6 * a ** 3 / j ** 2, 6 * a / j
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
    fast = dataclasses.replace(base, joints=tuple(
        dataclasses.replace(jt, v_max=lam * jt.v_max, a_max=lam ** 2 * jt.a_max, j_max=lam ** 3 * jt.j_max)
        for jt in base.joints))
    for strategy in ("ruckig", "global"):
        s1, s2 = solve_jerk(base, K=10, strategy=strategy), solve_jerk(fast, K=10, strategy=strategy)
        assert s2.waypoint_times[-1] == pytest.approx(s1.waypoint_times[-1] / lam, rel=1e-6)


@pytest.mark.parametrize("scale, bound", [(2.0, 4.06), (10.0, 3.48)])
def test_paper_task_bounds_and_global_reference(paper_task, scale, bound):
    p = plan_jerk(paper_task, K=20, jerk_scale=scale)
    _check(p, paper_task.with_jerk_scale(scale))
    assert p.info["strategy"] == "ruckig"
    assert p.total_time <= bound
    ref = solve_jerk(paper_task.with_jerk_scale(scale), K=20, strategy="global")
    assert p.total_time <= ref.waypoint_times[-1] * (1 + 2e-3)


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
        assert sol.waypoint_times[-1] >= out["T"].sum() * (1 - 1e-9)     # the range costs time, never gains it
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
    assert out["T"].sum() >= T.sum()                                 # the repair costs time, never gains it
    p = plan_jerk(task)                                              # the default keeps to the range
    _check(p, task)
    monkeypatch.setattr(_jerk_ruckig, "REPAIR_FACTORS", ())          # no repair: the exact check refuses
    with pytest.raises(InfeasibleError, match=r"t: jerk planner: joint 2 \(Z\) leaves its range bound (0|1\.5) by "
                                              r".* between path points 3 and 4, even at rest at both") as ei:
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
    r = subprocess.run([sys.executable, "-m", "woodctl.cli", "plan", str(ROOT / "examples" / "paper.toml"),
                        "--method", "jerk", "--jerk-scale", "2", "--jerk-intervals", "10000000"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2
    # the command line refuses it first (its own cap), the library by the memory estimate: both name flag and value
    assert r.stderr.count("\n") == 1 and "--jerk-intervals" in r.stderr and "10000000" in r.stderr


def test_bad_strategy_and_k(paper_task):
    with pytest.raises(UsageError, match="strategy"):
        solve_jerk(paper_task.with_jerk_scale(2.0), strategy="fast")
    with pytest.raises(UsageError, match="--jerk-intervals"):
        solve_jerk(paper_task.with_jerk_scale(2.0), K=0)
