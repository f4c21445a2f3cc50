"""Swarm planning of the 3-5-3 timing problem against the exact optimum.

References: the synchronized optimum 7.4756 s and the per-joint optima
7.2401, 7.1906, 6.8804, 6.8672 s (an independent exact checker; the
IPOPT reference in test_reference.py reproduces them), the paper's
"before optimization" plan (15 s) and its Table 5 times.
"""

import dataclasses

import numpy as np
import pytest

from woodctl import plan
from woodctl.errors import InfeasibleError, TaskError, UsageError
from woodctl.planner import plan_from_times, timing_problem
from woodctl.spline import PiecewisePolynomial, coeffs_353, peaks_353

SYNC_OPT = 7.4756
PER_JOINT_OPT = [7.2401, 7.1906, 6.8804, 6.8672]


def test_api_contract(paper_task):
    p = plan(paper_task, method="goldspso", mode="sync", seed=1)
    assert p.feasible
    assert p.total_time <= 7.483
    assert p.total_time == pytest.approx(SYNC_OPT, abs=1e-3)
    assert p.segment_times.shape == (3,)
    q, qd, qdd = p.sample(np.array([0.0, p.total_time]))
    np.testing.assert_allclose(q, paper_task.waypoints[[0, 3]], atol=1e-12)
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    assert {"velocity", "acceleration", "jerk"} <= set(p.peaks[0])


@pytest.mark.parametrize("method", ["goldspso", "pso", "spso", "cfpso", "goldsa"])
def test_every_swarm_reaches_sync_optimum_polished(paper_task, method):
    p = plan(paper_task, method=method, mode="sync", seed=3)
    assert p.feasible
    assert p.total_time == pytest.approx(SYNC_OPT, abs=1e-3)
    # exact check by an independent path: the general companion-root peaks
    pk = p.pp.peaks(2)
    assert np.all(pk[:, 0] <= paper_task.v_max * (1 + 1e-9))
    assert np.all(pk[:, 1] <= paper_task.a_max * (1 + 1e-9))


def test_per_joint_mode_matches_exact_per_joint_optima(paper_task):
    p = plan(paper_task, method="goldspso", mode="per-joint", seed=1)
    totals = [r["total_time"] for r in p.per_joint]
    for got, ref in zip(totals, PER_JOINT_OPT):
        assert got == pytest.approx(ref, rel=2e-3)
        assert got >= ref - 1e-3          # nothing beats the exact optimum
    np.testing.assert_allclose(p.segment_times, np.max([r["segment_times"] for r in p.per_joint], axis=0))
    assert p.feasible
    assert p.mode == "per-joint" and len(p.per_joint) == 4


def test_fixed_before_optimization(paper_task):
    p = plan(paper_task, method="fixed", times=[5, 5, 5])
    assert p.total_time == 15.0 and p.feasible


def test_paper_table5_joint1_times_infeasible(paper_task):
    p = plan(paper_task, method="fixed", times=[2.1107, 2.9540, 2.0025])
    rep = p.verify()
    assert not rep.feasible
    assert any("joint 1" in v and "acceleration" in v for v in rep.violations)


def test_scale_objective_candidates_are_exactly_feasible(paper_task):
    prob = timing_problem(paper_task, "scale")
    t = np.random.default_rng(0).uniform(1, 5, (2000, 3))
    f = prob.evaluate(t)
    rep = prob.repair(t)
    ok = rep.max(axis=1) <= 5.0 * (1 + 1e-12)
    pk = peaks_353(rep[ok], paper_task.waypoints)
    assert np.all(pk[..., 0] <= paper_task.v_max * (1 + 1e-9))
    assert np.all(pk[..., 1] <= paper_task.a_max * (1 + 1e-9))
    # and tight: some joint is exactly at a limit on each ray
    r = np.maximum(pk[..., 0] / paper_task.v_max, pk[..., 1] / paper_task.a_max).max(axis=1)
    r = r[rep[ok].min(axis=1) > 1.0 + 1e-9]
    np.testing.assert_allclose(r, 1.0, rtol=1e-9)
    # the travel range, by the general piecewise-polynomial roots (independent of the timing problem's check)
    rng = np.array([j.range for j in paper_task.joints])
    inside = np.array([np.all((p := PiecewisePolynomial(np.r_[0, np.cumsum(x)],
                                                         coeffs_353(x, paper_task.waypoints)).position_range())[:, 0]
                              >= rng[:, 0]) and np.all(p[:, 1] <= rng[:, 1]) for x in t])
    assert 0.1 < (~inside).mean() < 0.9            # the range binds for a part of the box on this task
    good = ok & inside
    np.testing.assert_allclose(f[good], rep[good].sum(axis=1), rtol=1e-12)
    assert np.all(f[~good] > 15.0)                 # worse than any feasible plan
    assert np.array_equal(prob.feasible(rep), good)


def test_penalty_orders_infeasible_after_feasible(paper_task):
    prob = timing_problem(paper_task, "penalty")
    t = np.random.default_rng(1).uniform(1, 5, (3000, 3))
    f = prob.evaluate(t)
    feas = prob.feasible(t)
    assert feas.any() and (~feas).any()
    assert f[~feas].min() > f[feas].max()
    np.testing.assert_allclose(f[feas], t[feas].sum(axis=1))


def test_penalty_mode_plans_are_feasible(paper_task):
    p = plan(paper_task, method="goldspso", mode="sync", constraints="penalty", seed=2)
    assert p.feasible and p.total_time >= SYNC_OPT - 1e-3


def test_unpolished_is_not_better_than_optimum(paper_task):
    p = plan(paper_task, method="pso", mode="sync", seed=5, polish=False)
    assert p.feasible and p.total_time >= SYNC_OPT - 1e-3


def test_infeasible_bounds_exit_3_names_joint(paper_task):
    t = dataclasses.replace(paper_task, segment_time_bounds=(0.5, 1.2))
    with pytest.raises(InfeasibleError, match=r"joint \d") as ei:
        plan(t, method="goldspso", mode="sync", seed=1, iterations=30)
    assert ei.value.exit_code == 3


def test_bad_arguments(paper_task):
    with pytest.raises(UsageError, match="--method"):
        plan(paper_task, method="nope")
    with pytest.raises(UsageError, match="--mode"):
        plan(paper_task, mode="both")
    with pytest.raises(UsageError, match="--times"):
        plan(paper_task, method="fixed")
    with pytest.raises(UsageError, match="--times"):
        plan(paper_task, method="fixed", times=[1, 2])
    five = dataclasses.replace(paper_task, waypoints=np.vstack([paper_task.waypoints, paper_task.waypoints[:1]]))
    with pytest.raises(TaskError, match="exactly 4 path points"):
        plan_from_times(five, [1, 1, 1])
    with pytest.raises(TaskError, match="exactly 4 path points"):
        plan(five, method="goldspso")


def test_plan_json_round_trip(tmp_path, paper_task):
    from woodctl.trajectory import Plan

    p = plan(paper_task, method="fixed", times=[2.3189, 2.9540, 2.6047])
    f = tmp_path / "p.json"
    p.to_json(f)
    q = Plan.from_json(f)
    np.testing.assert_array_equal(q.coefficients, p.coefficients)
    assert q.total_time == pytest.approx(7.8776)
    assert q.feasible  # the paper's final plan is within limits
