"""The travel range in every 3-5-3 planner, on tasks whose time-optimal 3-5-3 without it leaves the range.

References (none of them the planners' own output):

* an exhaustive screen of a fine simplex grid of directions, with peaks and
  position extremes from the general companion-root solver of
  ``PiecewisePolynomial`` (not the timing problem's Bernstein filter): the
  best direction without the range leaves the range, no range-feasible grid
  point beats a planner's optimum, and the infeasible task has no
  range-feasible grid point at all;
* the range-constrained IPOPT optimum for the swarms;
* the exact check of every returned plan against the task (``Plan.verify``),
  and dense samples for the position extremes.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from woodctl import load_task, plan
from woodctl.errors import InfeasibleError
from woodctl.base.methods import SWARM_METHODS
from woodctl.spline import PiecewisePolynomial, coeffs_353, peaks_353, poly_min_max
from woodctl.spline.range353 import Range353

ROOT = pathlib.Path(__file__).resolve().parents[1]
FEASIBLE = ["range_x", "range_a", "range_b"]
TASKS = FEASIBLE + ["range_infeasible"]


@pytest.fixture(scope="module")
def tasks():
    return {name: load_task(ROOT / "examples" / f"{name}.toml") for name in TASKS}


def _grid(n: int = 120) -> np.ndarray:
    i, k = np.meshgrid(np.arange(1, n), np.arange(1, n), indexing="ij")
    m = i + k < n
    return np.stack([i[m], k[m], n - i[m] - k[m]], -1) / n


def _position_range(times: np.ndarray, wp: np.ndarray) -> np.ndarray:
    """Exact min/max position per joint of 3-5-3 splines, (N, J, 2), by the general companion roots."""
    C = coeffs_353(times, wp)                                        # (N, J, 3, 6)
    lo, hi = poly_min_max(C, np.broadcast_to(times[:, None, :], C.shape[:3]))
    return np.stack([lo.min(-1), hi.max(-1)], -1)


def _screen(task, with_range: bool):
    """Smallest exactly feasible total over the grid (scaling law for v/a) and its times."""
    D = _grid()
    R = peaks_353(D, task.waypoints) / np.stack([task.v_max, task.a_max], -1)
    sigma = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)
    lo, hi = task.segment_time_bounds
    total = np.maximum(sigma, lo / D.min(-1))
    ok = total * D.max(-1) <= hi
    if with_range:
        rng = np.array([j.range for j in task.joints])
        pos = _position_range(D, task.waypoints)
        ok &= np.all((pos[..., 0] >= rng[:, 0]) & (pos[..., 1] <= rng[:, 1]), axis=-1)
    total = np.where(ok, total, np.inf)
    i = int(np.argmin(total))
    return float(total[i]), D[i] * total[i]


@pytest.mark.parametrize("name", TASKS)
def test_unconstrained_optimum_leaves_the_range(tasks, name):
    task = tasks[name]
    rng = np.array([j.range for j in task.joints])
    _, t = _screen(task, with_range=False)
    pos = _position_range(t[None], task.waypoints)[0]
    over = np.maximum(rng[:, 0] - pos[:, 0], pos[:, 1] - rng[:, 1])
    assert over.max() > 0.02                                          # clearly out, not rounding
    p = plan(task, method="fixed", times=t)
    rep = p.verify(task)
    assert not rep.feasible and any(e.limit.startswith("range") for e in rep.excess)


@pytest.mark.parametrize("name", FEASIBLE)
@pytest.mark.parametrize("mode", ["sync", "per-joint"])
@pytest.mark.parametrize("method", list(SWARM_METHODS))
def test_swarms_keep_to_the_range_or_exit_3(tasks, name, mode, method):
    task = tasks[name]
    try:
        p = plan(task, method=method, mode=mode, seed=2)
    except InfeasibleError as exc:
        assert mode == "per-joint" and "combined the paper's way" in str(exc)
        return
    rep = p.verify(task)
    assert rep.feasible, rep.violations
    best, _ = _screen(task, with_range=True)
    assert p.total_time <= best * 1.02


@pytest.fixture(scope="module")
def ipopt_sync(tasks):
    pytest.importorskip("casadi")
    return {name: plan(tasks[name], method="ipopt", mode="sync") for name in FEASIBLE}


@pytest.mark.parametrize("name", FEASIBLE)
def test_range_constrained_ipopt_and_swarm_agree(tasks, ipopt_sync, name):
    task = tasks[name]
    ref = ipopt_sync[name]
    rep = ref.verify(task)
    assert rep.feasible, rep.violations
    best, _ = _screen(task, with_range=True)
    assert ref.total_time <= best * (1 + 1e-9)                         # no grid direction beats the optimum
    assert ref.total_time >= best * 0.99                               # and the grid comes close
    # the range binds at the optimum: some joint touches an end of its range
    rng = np.array([j.range for j in task.joints])
    gap = np.minimum(rep.position[:, 0] - rng[:, 0], rng[:, 1] - rep.position[:, 1])
    assert gap.min() < 1e-8
    p = plan(task, method="goldspso", mode="sync", seed=1)
    assert p.total_time >= ref.total_time * (1 - 1e-9)
    assert p.total_time == pytest.approx(ref.total_time, rel=5e-4)


def test_no_3_5_3_in_the_box_stays_inside(tasks):
    task = tasks["range_infeasible"]
    assert _screen(task, with_range=True)[0] == np.inf
    for method, mode in [("goldspso", "sync"), ("pso", "per-joint"), ("ipopt", "sync"), ("ipopt", "per-joint")]:
        if method == "ipopt":
            pytest.importorskip("casadi")
        with pytest.raises(InfeasibleError, match=r"joint 1 \(X\) .*above its range's upper end 1 m \(by [0-9.e-]+ m\)"
                                                  r"|joint \d \(\w\) (velocity|acceleration) peak") as ei:
            plan(task, method=method, mode=mode, seed=1)
        assert ei.value.exit_code == 3 and "\n" not in str(ei.value)


def test_cli_range(tmp_path, tasks):
    def run(*args):
        r = subprocess.run([sys.executable, "-m", "woodctl.cli", *args], capture_output=True, text=True, cwd=ROOT)
        return r.returncode, r.stdout, r.stderr

    code, out, err = run("plan", "examples/range_infeasible.toml", "--out", str(tmp_path / "p.json"))
    assert code == 3 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "joint 1 (X) position goes up to" in err and "upper end 1 m (by" in err
    assert not (tmp_path / "p.json").exists()
    _, t = _screen(tasks["range_x"], with_range=False)
    f = tmp_path / "fixed.json"
    code, out, err = run("plan", "examples/range_x.toml", "--method", "fixed", "--times", ",".join(repr(float(x)) for x in t),
                         "--out", str(f))
    assert code == 1 and "range's upper end" in err and len(err.strip().splitlines()) == 1
    assert json.loads(f.read_text())["feasible"] is False
    for args in (["verify", str(f)], ["verify", str(f), "--task", "examples/range_x.toml"]):
        code, out, err = run(*args)
        assert code == 1 and "joint 1 (X) position goes up to" in err
    code, out, err = run("plan", "examples/range_x.toml", "--out", str(tmp_path / "ok.json"))
    assert code == 0, err
    assert run("verify", str(tmp_path / "ok.json"), "--task", "examples/range_x.toml")[0] == 0


# --------------------------------------------------------------------------- Range353 itself
@pytest.mark.parametrize("name", TASKS + ["paper"])
def test_range_check_decides_exactly(tasks, name, paper_task):
    task = paper_task if name == "paper" else tasks[name]
    rng = np.array([j.range for j in task.joints])
    rc = Range353(task.waypoints, rng, task.segment_time_bounds)
    g = np.random.default_rng(5)
    T = np.concatenate([g.uniform(1, 5, (3000, 3)), _grid(60) * g.uniform(3, 12, (1711, 1))])
    e = rc.excess(T)
    pos = _position_range(T, task.waypoints)
    over = np.maximum(rng[:, 0] - pos[..., 0], pos[..., 1] - rng[:, 1])
    ref = np.where(over > 0, over / (rng[:, 1] - rng[:, 0]), 0.0).sum(-1)
    assert np.array_equal(e > 0, ref > 0)                             # inside exactly when the roots say so
    assert np.all(e <= ref * (1 + 1e-9) + 1e-15)                      # a lower bound of the excess (to rounding)
    assert (e > 0).any() and (e == 0).any()                            # both kinds occur
    np.testing.assert_allclose(rc.extremes(T[:500]), pos[:500], rtol=0, atol=1e-12)
    # and the extremes bound dense samples, tightly
    for t in T[:20]:
        pp = PiecewisePolynomial(np.r_[0.0, np.cumsum(t)], coeffs_353(t, task.waypoints))
        q = pp(np.linspace(0.0, pp.duration, 20001))
        ext = rc.extremes(t)
        assert np.all(q.min(0) >= ext[:, 0] - 1e-12) and np.all(q.max(0) <= ext[:, 1] + 1e-12)
        assert np.all(q.min(0) - ext[:, 0] <= 1e-6) and np.all(ext[:, 1] - q.max(0) <= 1e-6)


def test_range_check_skips_joints_that_cannot_leave(paper_task):
    wide = np.array([[-50.0, 50.0]] * 4)
    rc = Range353(paper_task.waypoints, wide, paper_task.segment_time_bounds)
    assert rc.active.size == 0 and not rc.checks_anything
    T = np.random.default_rng(0).uniform(1, 5, (2000, 3))
    pos = _position_range(T, paper_task.waypoints)
    assert pos.min() > -50 and pos.max() < 50                           # the certificate holds
    assert rc.excess_T(T.T) is None
