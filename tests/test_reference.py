"""CasADi/IPOPT references against outside numbers, not against their own output.

References
----------
* 3-5-3 optima of the paper task from an independent exact checker: per-joint
  7.2401, 7.1906, 6.8804, 6.8672 s, synchronized 7.4756 s (each +-0.001 s;
  we require 0.05 %).
* An exhaustive exact screen: on a fine simplex grid of directions, the
  smallest feasible total of each direction follows from the scaling law
  and the closed-form peaks; no grid point may beat the IPOPT optimum.
* Feasibility always by the exact root-based check.

The jerk-limited planner's tests are in tests/test_jerk*.py.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from woodctl.errors import InfeasibleError, TaskError, UsageError
from woodctl.trajectory import REL_TOL
from woodctl.spline import PiecewisePolynomial, coeffs_353, peaks_353

reference = pytest.importorskip("woodctl.reference.ipopt353")
from woodctl.planner import plan_ipopt  # noqa: E402
from woodctl.reference import ReferenceResult, solve_353  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
SYNC_OPT = 7.4756
PER_JOINT_OPT = np.array([7.2401, 7.1906, 6.8804, 6.8672])
RTOL = 5e-4                     # 0.05 %


# ---------------------------------------------------------------------------
# fixtures: solve once per session
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sync_res(paper_task):
    return solve_353(paper_task, "sync")


@pytest.fixture(scope="module")
def pj_res(paper_task):
    return solve_353(paper_task, "per-joint")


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
