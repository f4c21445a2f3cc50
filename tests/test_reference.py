"""CasADi/IPOPT references against outside numbers, not against their own output.

References
----------
* 3-5-3 optima of the paper task from an independent exact checker: per-joint
  7.2401, 7.1906, 6.8804, 6.8672 s, synchronized 7.4756 s (each +-0.001 s;
  we require 0.05 %).
* An exhaustive exact screen: on a fine simplex grid of directions, the
  smallest feasible total of each direction follows from the scaling law
  and the closed-form peaks; no grid point may beat the IPOPT optimum.
* Jerk planner on the paper task: j_max = 2 a_max -> <= 4.08 s;
  j_max = 10 a_max -> <= 3.49 s and not longer than TOPP-RA on the same
  points; never below the bang-bang (unbounded jerk) lower bound 3.359 s;
  shorter than the 3-5-3 optimum.
* Feasibility always by the exact root-based check (``Plan.verify``), plus
  a dense sampled cross-check for the jerk plans that does not share code
  with it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import pathlib

import numpy as np
import pytest

from woodctl.errors import InfeasibleError, TaskError, UsageError
from woodctl.trajectory import REL_TOL, Plan
from woodctl.spline import PiecewisePolynomial, coeffs_353, peaks_353
from woodctl.task import load_task

reference = pytest.importorskip("woodctl.reference.ipopt353")
from woodctl.planner import plan_ipopt, plan_jerk  # noqa: E402
from woodctl.reference import ReferenceResult, solve_353  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
SYNC_OPT = 7.4756
PER_JOINT_OPT = np.array([7.2401, 7.1906, 6.8804, 6.8672])
RTOL = 5e-4                     # 0.05 %
BANG_BANG_LOWER = 3.359         # v/a limits only, same points (lower bound for any jerk limit)
K = 20


# ---------------------------------------------------------------------------
# fixtures: solve once per session
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sync_res(paper_task):
    return solve_353(paper_task, "sync")


@pytest.fixture(scope="module")
def pj_res(paper_task):
    return solve_353(paper_task, "per-joint")


@pytest.fixture(scope="module")
def jerk2(paper_task):
    return plan_jerk(paper_task, K=K, jerk_scale=2.0)


@pytest.fixture(scope="module")
def jerk10(paper_task):
    return plan_jerk(paper_task, K=K, jerk_scale=10.0)


def _sampled_peaks(p: Plan, n: int = 20001) -> np.ndarray:
    """|v|, |a| maxima on a dense grid plus the breaks (a cross-check, not the contract)."""
    t = np.union1d(np.linspace(0.0, p.total_time, n), p.breaks)
    return np.stack([np.abs(p.pp(t, 1)).max(0), np.abs(p.pp(t, 2)).max(0)], axis=-1)


# ---------------------------------------------------------------------------
# 3-5-3 exact optimum
# ---------------------------------------------------------------------------

def test_sync_optimum_matches_reference(sync_res):
    assert isinstance(sync_res, ReferenceResult)
    assert sync_res.mode == "sync"
    assert sync_res.times.shape == (3,)
    assert sync_res.totals == pytest.approx(SYNC_OPT, rel=RTOL)
    assert sync_res.totals == pytest.approx(sync_res.times.sum(), abs=1e-12)
    assert sync_res.local_optima and sync_res.local_optima[0][1] == pytest.approx(sync_res.totals)
    assert [o[1] for o in sync_res.local_optima] == sorted(o[1] for o in sync_res.local_optima)
    assert sync_res.iterations > 0 and sync_res.solve_seconds > 0


def test_per_joint_optima_match_reference(pj_res):
    assert pj_res.times.shape == (4, 3)
    np.testing.assert_allclose(pj_res.totals, PER_JOINT_OPT, rtol=RTOL)
    assert len(pj_res.local_optima) == 4


def test_optima_are_exact_feasible_and_active(paper_task, sync_res, pj_res):
    lim = np.stack([paper_task.v_max, paper_task.a_max], -1)
    lo, hi = paper_task.segment_time_bounds
    R = peaks_353(sync_res.times, paper_task.waypoints) / lim
    assert np.all(R <= 1 + REL_TOL)
    assert np.all((sync_res.times >= lo) & (sync_res.times <= hi))
    # time-optimal: some limit is active (else a uniform time scaling would be shorter)
    eff = np.maximum(R[:, 0], np.sqrt(R[:, 1]))
    assert eff.max() == pytest.approx(1.0, abs=1e-8)
    for j in range(4):
        Rj = peaks_353(pj_res.times[j], paper_task.waypoints[:, [j]]) / lim[[j]]
        assert np.all(Rj <= 1 + REL_TOL)
        assert np.maximum(Rj[:, 0], np.sqrt(Rj[:, 1])).max() == pytest.approx(1.0, abs=1e-8)


def _screen_best(task, joints, n=150):
    """Smallest exactly feasible total over a fine simplex grid of directions (independent of IPOPT)."""
    i, k = np.meshgrid(np.arange(1, n), np.arange(1, n), indexing="ij")
    m = i + k < n
    D = np.stack([i[m], k[m], n - i[m] - k[m]], -1) / n
    wp = task.waypoints[:, joints]
    R = peaks_353(D, wp) / np.stack([task.v_max[joints], task.a_max[joints]], -1)
    sigma = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)
    lo, hi = task.segment_time_bounds
    total = np.maximum(sigma, lo / D.min(-1))
    total = np.where(total * D.max(-1) <= hi, total, np.inf)
    return total.min()


def test_no_grid_direction_beats_the_optimum(paper_task, sync_res, pj_res):
    assert _screen_best(paper_task, [0, 1, 2, 3]) >= sync_res.totals * (1 - 1e-9)
    for j in range(4):
        assert _screen_best(paper_task, [j]) >= pj_res.totals[j] * (1 - 1e-9)
    # and the grid comes close (the optimum is not an artefact of a too-tight model)
    assert _screen_best(paper_task, [0, 1, 2, 3]) <= sync_res.totals * 1.01


def test_plan_ipopt_sync(paper_task, sync_res):
    p = plan_ipopt(paper_task, mode="sync")
    assert (p.method, p.mode) == ("ipopt", "sync")
    np.testing.assert_allclose(p.segment_times, sync_res.times, rtol=1e-9)
    np.testing.assert_allclose(p.breaks, np.r_[0.0, np.cumsum(sync_res.times)], atol=1e-12)
    assert p.coefficients.shape == (4, 3, 6)
    rep = p.verify()
    assert rep.feasible, rep.violations
    assert rep.waypoint_error <= 1e-9
    assert rep.continuity_defect <= 1e-9
    assert p.total_time == pytest.approx(SYNC_OPT, rel=RTOL)


def test_plan_ipopt_per_joint_is_the_papers_combination(paper_task, pj_res):
    p = plan_ipopt(paper_task, mode="per-joint")
    assert (p.method, p.mode) == ("ipopt", "per-joint")
    assert len(p.per_joint) == 4
    for j, pj in enumerate(p.per_joint):
        assert pj["total_time"] == pytest.approx(PER_JOINT_OPT[j], rel=RTOL)
        assert sum(pj["segment_times"]) == pytest.approx(pj["total_time"], abs=1e-12)
    comb = np.max([pj["segment_times"] for pj in p.per_joint], axis=0)
    np.testing.assert_allclose(p.segment_times, comb, rtol=1e-12)
    rep = p.verify()
    assert p.info["combination_feasible"] == rep.feasible
    assert rep.feasible           # holds for the paper task (not by construction in general)
    assert p.total_time >= SYNC_OPT * (1 - RTOL)      # a feasible time vector is never below the sync optimum


def test_refinement_recovers_the_optimum_from_a_coarse_grid(paper_task, monkeypatch):
    # two grid points on the quintic: the relaxed optimum violates, refinement must repair it exactly
    monkeypatch.setattr(reference, "U_GRID", 2)
    res = solve_353(paper_task, "sync")
    assert res.totals == pytest.approx(SYNC_OPT, rel=RTOL)
    assert np.all(peaks_353(res.times, paper_task.waypoints)
                  <= np.stack([paper_task.v_max, paper_task.a_max], -1) * (1 + REL_TOL))
    assert res.info["solves"] >= 2


def test_scaling_law_of_the_353_spline(paper_task):
    t = np.array([2.1, 2.9, 2.4])
    s = 1.37
    wp = paper_task.waypoints
    pp = PiecewisePolynomial(np.r_[0.0, np.cumsum(t)], coeffs_353(t, wp))
    ps = PiecewisePolynomial(np.r_[0.0, np.cumsum(s * t)], coeffs_353(s * t, wp))
    tt = np.linspace(0.0, t.sum(), 777)
    np.testing.assert_allclose(ps(s * tt, 0), pp(tt, 0), atol=1e-12)
    np.testing.assert_allclose(ps(s * tt, 1), pp(tt, 1) / s, atol=1e-12)
    np.testing.assert_allclose(ps(s * tt, 2), pp(tt, 2) / s**2, atol=1e-11)
    pk, pks = peaks_353(t, wp), peaks_353(s * t, wp)
    np.testing.assert_allclose(pks[:, 0], pk[:, 0] / s, rtol=1e-12)
    np.testing.assert_allclose(pks[:, 1], pk[:, 1] / s**2, rtol=1e-12)


def test_too_small_upper_bound_is_infeasible_naming_a_joint(paper_task):
    task = dataclasses.replace(paper_task, segment_time_bounds=(0.5, 1.2))
    for mode in ("sync", "per-joint"):
        with pytest.raises(InfeasibleError, match=r"joint \d \((X|Z|A|B)\) (velocity|acceleration) peak [0-9.]+ "
                                                  r"\S+ exceeds limit [0-9.]+ \S+ \([0-9.]+ % over\)") as ei:
            plan_ipopt(task, mode=mode)
        assert ei.value.exit_code == 3
        assert "\n" not in str(ei.value)


def test_infeasible_by_the_quintic_names_a_joint(paper_task):
    # the cubic bounds fit (t1 >= 2.07, t3 >= 1.99) but no quintic fits in 2.2 s
    task = dataclasses.replace(paper_task, segment_time_bounds=(1.0, 2.2))
    with pytest.raises(InfeasibleError, match=r"least-violating times .* joint \d \((X|Z|A|B)\) "
                                              r"(velocity|acceleration) peak [0-9.]+ \S+ exceeds limit"):
        solve_353(task, "sync")


def test_353_needs_four_points_and_a_known_mode(paper_task):
    task = dataclasses.replace(paper_task, waypoints=paper_task.waypoints[:3])
    with pytest.raises(TaskError, match="exactly 4 path points"):
        solve_353(task, "sync")
    with pytest.raises(UsageError, match="--mode"):
        solve_353(paper_task, "both")


# ---------------------------------------------------------------------------
# jerk-limited planner
# ---------------------------------------------------------------------------

def _check_jerk_plan(p: Plan, task, K_: int) -> None:
    P, J = task.waypoints.shape
    assert (p.method, p.mode) == ("jerk", "sync")
    assert p.coefficients.shape == (J, (P - 1) * K_, 4)
    assert p.breaks.size == (P - 1) * K_ + 1
    np.testing.assert_array_equal(p.waypoint_times, p.breaks[::K_])
    assert all(j.j_max is not None for j in p.joints)
    rep = p.verify()
    assert rep.feasible, rep.violations
    assert np.all(rep.ratios <= 1 + REL_TOL)          # jerk included
    assert rep.waypoint_error <= 1e-9
    np.testing.assert_allclose(p.pp(p.waypoint_times, 0), task.waypoints, atol=1e-9)
    assert p.pp.continuity_defect(2).max() <= 1e-9    # C2
    for t in (0.0, p.total_time):                     # rest to rest
        np.testing.assert_allclose(p.pp(t, 1), 0.0, atol=1e-9)
        np.testing.assert_allclose(p.pp(t, 2), 0.0, atol=1e-9)
    lim = np.array([[j.v_max, j.a_max] for j in p.joints])
    assert np.all(_sampled_peaks(p) <= lim * (1 + 1e-9))


def test_jerk_scale_2(paper_task, jerk2):
    _check_jerk_plan(jerk2, paper_task, K)
    assert BANG_BANG_LOWER <= jerk2.total_time <= 4.08
    assert jerk2.total_time < SYNC_OPT
    np.testing.assert_allclose([j.j_max for j in jerk2.joints], 2.0 * paper_task.a_max)
    # the jerk limit binds somewhere
    assert jerk2.verify().ratios[:, 2].max() == pytest.approx(1.0, abs=1e-6)


def test_jerk_scale_10(paper_task, jerk10, jerk2):
    _check_jerk_plan(jerk10, paper_task, K)
    assert BANG_BANG_LOWER <= jerk10.total_time <= 3.49
    assert jerk10.total_time < jerk2.total_time


def test_jerk_scale_10_not_longer_than_toppra(paper_task, jerk10):
    pytest.importorskip("toppra")
    spec = importlib.util.spec_from_file_location("toppra_ref", ROOT / "bench" / "toppra_ref.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    duration, _, _ = mod.toppra_plan(paper_task, gridpoints=1001)
    assert 3.47 <= duration <= 3.51
    assert jerk10.total_time <= duration


def test_jerk_warm_starts_agree(paper_task, jerk10):
    # from the rest-at-every-point profile instead of the 3-5-3 optimum: same optimum
    p = plan_jerk(paper_task, K=K, jerk_scale=10.0, warm_start=[2.0, 2.0, 2.0])
    assert p.info["warm_start"] == "segment times"
    assert p.total_time == pytest.approx(jerk10.total_time, rel=1e-6)


@pytest.mark.parametrize("name, points", [("two_points.toml", 2), ("six_points.toml", 6)])
def test_jerk_examples(name, points):
    task = load_task(ROOT / "examples" / name)
    assert task.waypoints.shape == (points, 4)
    assert task.j_max is not None
    p = plan_jerk(task, K=10)
    _check_jerk_plan(p, task, 10)
    np.testing.assert_allclose([j.j_max for j in p.joints], task.j_max)


def test_two_points_lower_bound():
    # one segment, rest to rest: no joint can be faster than its own 1-D bang-bang time
    task = load_task(ROOT / "examples" / "two_points.toml")
    p = plan_jerk(task, K=10)
    d = np.abs(task.waypoints[1] - task.waypoints[0])
    v, a = task.v_max, task.a_max
    t_bb = np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
    assert p.total_time >= t_bb.max() * (1 - 1e-9)


def test_missing_j_max_is_a_task_error(paper_task):
    assert paper_task.j_max is None
    with pytest.raises(TaskError, match=r"robot\.joints\[0\]\.j_max: missing; needed by --method jerk, "
                                        r"or pass --jerk-scale") as ei:
        plan_jerk(paper_task)
    assert ei.value.exit_code == 2


def test_bad_jerk_arguments(paper_task):
    with pytest.raises(UsageError, match="K"):
        plan_jerk(paper_task, K=0, jerk_scale=2.0)
    with pytest.raises(UsageError, match="--jerk-scale"):
        plan_jerk(paper_task, jerk_scale=-1.0)
