"""Benchmark of the CasADi/IPOPT references against TOPP-RA (a script, not a test).

Side by side, in one run, on the paper task (``examples/paper.toml``):

* TOPP-RA (cubic spline through the points, v/a limits, 1001 grid points):
  duration, solve time (``compute_trajectory``) and total time (with setup);
* the exact 3-5-3 optimum with IPOPT, synchronized and per-joint: optimum,
  local optima found, IPOPT iterations/solves, solve time (screen + every
  IPOPT call + exact checks; the one-time NLP construction separately);
* the jerk-limited planner's NLP (the ``"global"`` strategy, the reference of
  the default Ruckig strategy; ``bench_scale.py --paper`` measures the default):
  total time against ``K`` for ``j_max = 2 a_max`` and ``10 a_max``, IPOPT
  iterations and solve time (the 3-5-3 warm start and the NLP construction
  separately); and the 2- and 6-point examples.

Timing on a shared 2-core machine is noisy: every time is the median of
``--repeat`` runs (first, cache-building call excluded).  Writes the tables
to ``bench-out/results_reference.md`` (``--out``) with the command line (collected in docs/results.md, section 3).

    .venv/bin/python bench/bench_reference.py [--repeat 7] [--out bench-out/results_reference.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from toppra_ref import toppra_plan  # noqa: E402

import woodctl.reference.jerk  # noqa: E402
from woodctl.planner import plan_ipopt, plan_jerk  # noqa: E402

woodctl.reference.jerk.DEFAULT_STRATEGY = "global"  # the K tables are the NLP's (the default ignores K)
from woodctl.errors import InfeasibleError  # noqa: E402
from woodctl.reference import SCREEN_LOG, SCREEN_N, U_GRID, solve_353  # noqa: E402
from woodctl.reference.ipopt353 import local_optima  # noqa: E402
from woodctl.spline import peaks_353  # noqa: E402
from woodctl.task import load_task  # noqa: E402

BANG_BANG_LOWER = 3.359  # v/a limits only, same points: lower bound for any jerk limit (outside figure)
SYNC_REF = 7.4756
PER_JOINT_REF = [7.2401, 7.1906, 6.8804, 6.8672]

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--repeat 1 --ks 5,10 --sweep 2 --landscape 2 --out bench-out/quick/results_reference.md"


def med(xs):
    return statistics.median(xs)


def _screen_best(task, wp, joints, lo, hi, n=240):
    """Smallest exactly feasible total over a fine simplex grid (independent of the IPOPT code)."""
    i, k = np.meshgrid(np.arange(1, n), np.arange(1, n), indexing="ij")
    m = i + k < n
    D = np.stack([i[m], k[m], n - i[m] - k[m]], -1) / n
    R = peaks_353(D, wp[:, joints]) / np.stack([task.v_max[joints], task.a_max[joints]], -1)
    sig = np.maximum(R[..., 0], np.sqrt(R[..., 1])).max(-1)
    tot = np.maximum(sig, lo / D.min(-1))
    return float(np.where(tot * D.max(-1) <= hi, tot, np.inf).min())


def landscape(task, out, m: int = 6) -> None:
    """IPOPT + exact refinement from every point of an m^3 grid of the bound box (no screen)."""
    lo, hi = (float(x) for x in task.segment_time_bounds)
    g = np.linspace(lo, hi, m)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    out(f"### Landscape check (paper task): IPOPT from all {m**3} points of a {m}x{m}x{m} grid of the box")
    out()
    out("| problem | distinct local optima (total, s) | starts accepted | starts failed |")
    out("|---|---|---|---|")
    for name, idx in [("sync", [0, 1, 2, 3])] + [(f"joint {j + 1}", [j]) for j in range(4)]:
        opt, ok, bad = local_optima(task, idx, grid)
        out(f"| {name} | {', '.join(f'{o.sum():.5f}' for o in sorted(opt, key=np.sum))} | {ok} | {bad} |")
    out()


def sweep(task, n: int, seed: int, out) -> None:
    """Global-search check: random path points, three bound boxes, sync and per-joint problems."""
    rng = np.random.default_rng(seed)
    lo_r = np.array([0.0, 0.0, -1.5, -1.5])
    hi_r = np.array([1.0, 1.5, 1.5, 1.5])
    boxes = [(1.0, 5.0), (0.3, 10.0), (0.1, 3.0)]
    rows: dict[tuple[float, float], dict[str, Any]] = {
        b: {
            "problems": 0,
            "solved": 0,
            "infeasible_agreed": 0,
            "worse": 0,
            "missed_feasible": 0,
            "solves": [],
            "secs": [],
        }
        for b in boxes
    }
    for trial in range(n):
        wp = lo_r + rng.random((4, 4)) * (hi_r - lo_r)
        b = boxes[trial % 3]
        for jj in [[0, 1, 2, 3], [0], [1], [2], [3]]:
            t = dataclasses.replace(
                task, joints=tuple(task.joints[j] for j in jj), waypoints=wp[:, jj], segment_time_bounds=b
            )
            g = _screen_best(task, wp, jj, *b)
            row = rows[b]
            row["problems"] += 1
            try:
                r = solve_353(t, "sync")
            except InfeasibleError:
                row["infeasible_agreed" if not np.isfinite(g) else "missed_feasible"] += 1
                continue
            row["solved"] += 1
            row["solves"].append(r.info["solves"])
            row["secs"].append(r.solve_seconds)
            if r.totals > g * (1 + 1e-9):
                row["worse"] += 1
    out("### Global-search check on random tasks")
    out()
    out(
        f"{n} random 4-point tasks (seed {seed}; X, Z in their ranges, A, B in [-1.5, 1.5] rad; paper robot "
        f"and limits), each as one synchronized and four single-joint problems, bound boxes in turn. "
        f"Reference: a 240-division simplex screen with exact peaks (28 441 directions, independent of the "
        f"IPOPT code); 'worse' counts optima above the screen's best, 'missed' problems the screen finds "
        f"feasible but `solve_353` declares infeasible."
    )
    out()
    out(
        "| segment_time_bounds | problems | solved | infeasible (agreed) | worse than screen | missed feasible | "
        "IPOPT solves (median, max) | solve ms (median) |"
    )
    out("|---|---|---|---|---|---|---|---|")
    for b, row in rows.items():
        sv = row["solves"] or [0]
        out(
            f"| [{b[0]:g}, {b[1]:g}] | {row['problems']} | {row['solved']} | {row['infeasible_agreed']} | "
            f"{row['worse']} | {row['missed_feasible']} | {med(sv):g}, {max(sv)} | "
            f"{med(row['secs'] or [0]) * 1e3:.1f} |"
        )
    out()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--ks", default="5,10,15,20,30,40", help="K values of the jerk table")
    ap.add_argument("--out", default=str(ROOT / "bench-out" / "results_reference.md"))
    ap.add_argument("--sweep", type=int, default=60, help="random 4-point tasks for the global-search check (0: skip)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random tasks")
    ap.add_argument("--landscape", type=int, default=6, help="grid points per axis of the landscape check (0: skip)")
    ns = ap.parse_args(argv)
    R = max(1, ns.repeat)
    ks = [int(k) for k in ns.ks.split(",")]
    task = load_task(ROOT / "examples" / "paper.toml")
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s)
        lines.append(s)

    # ---------------- TOPP-RA and IPOPT 3-5-3, interleaved so that both see the same machine load
    toppra_plan(task)  # warm-up (imports, cython)
    t0 = time.perf_counter()
    solve_353(task, "sync")
    first_wall = time.perf_counter() - t0  # includes the NLP construction
    t0 = time.perf_counter()
    solve_353(task, "per-joint")
    pj_first_wall = time.perf_counter() - t0
    tp, sync, pj = [], [], []
    for _ in range(R):
        tp.append(toppra_plan(task))
        sync.append(solve_353(task, "sync"))
        pj.append(solve_353(task, "per-joint"))
    tp_dur = tp[0][0]
    tp_solve = med([x[1] for x in tp])
    tp_total = med([x[2]["total_seconds"] for x in tp])
    sync_solve = med([r.solve_seconds for r in sync])
    pj_solve = med([r.solve_seconds for r in pj])
    ratios = [r.solve_seconds / x[1] for r, x in zip(sync, tp, strict=True)]
    s, p = sync[0], pj[0]

    out("## CasADi/IPOPT references and TOPP-RA (paper task)")
    out()
    args = list(argv if argv is not None else sys.argv[1:])
    out(f"Command: `.venv/bin/python bench/bench_reference.py{''.join(' ' + a for a in args)}`")
    out()
    out(
        f"Machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
        f"2 shared cores; every time is the median of {R} runs after a first (cache-building) run."
    )
    out()
    out("### Exact 3-5-3 optimum (IPOPT + exact refinement)")
    out()
    out(
        f"Model: {U_GRID} fixed points on the quintic, cubic peaks as exact bounds; where the exact peak "
        f"(polynomial roots) exceeds its limit by > 1e-9, a fixed point and a peak tracker are added and IPOPT "
        f"re-solves.  Global search: exact screen of a {SCREEN_N}-division simplex grid and a "
        f"{SCREEN_LOG}x{SCREEN_LOG} log-ratio grid of directions, IPOPT from the grid-local minima best "
        f"first, skipping starts whose exact screen value is not below the best optimum found."
    )
    out()
    out(
        "| problem | optimum t1, t2, t3 (s) | total (s) | reference (s) | rel. diff | local optima | "
        "IPOPT solves | iterations |"
    )
    out("|---|---|---|---|---|---|---|---|")
    out(
        f"| sync | {', '.join(f'{x:.5f}' for x in s.times)} | {s.totals:.5f} | {SYNC_REF} | "
        f"{(s.totals / SYNC_REF - 1) * 100:+.4f} % | {len(s.local_optima)} | {s.info['solves']} | {s.iterations} |"
    )
    for j in range(4):
        nsol = "" if j else f"{p.info['solves']} (all joints)"
        it = "" if j else str(p.iterations)
        out(
            f"| joint {j + 1} ({task.joints[j].name}) | {', '.join(f'{x:.5f}' for x in p.times[j])} | "
            f"{p.totals[j]:.5f} | {PER_JOINT_REF[j]} | {(p.totals[j] / PER_JOINT_REF[j] - 1) * 100:+.4f} % | "
            f"{len(p.local_optima[j])} | {nsol} | {it} |"
        )
    pc = plan_ipopt(task, "per-joint")
    comb = pc.segment_times
    out()
    out(
        f"Paper's per-joint combination (max of each segment over the joints): "
        f"{', '.join(f'{x:.5f}' for x in comb)} s, total {pc.total_time:.5f} s; exact-feasible: "
        f"{pc.info['combination_feasible']} (largest peak/limit {pc.info['combination_max_ratio']:.4f})."
    )
    out()

    # ---------------- jerk planner
    out("### Jerk-limited planner's NLP (global strategy, paper task), total time against K")
    out()
    out(
        "| j_max | K | total (s) | segment times (s) | IPOPT iterations | solve (s) | NLP build (s) | "
        "3-5-3 warm start (s) |"
    )
    out("|---|---|---|---|---|---|---|---|")
    jerk_rows = {}
    for js in (2.0, 10.0):
        for K in ks:
            first_p = plan_jerk(task, K=K, jerk_scale=js)
            build = first_p.info["setup_seconds"]
            runs = [plan_jerk(task, K=K, jerk_scale=js) for _ in range(max(1, R // 2))]
            pl = runs[0]
            rep = pl.verify()
            assert rep.feasible and rep.waypoint_error <= 1e-9, rep.violations
            solve = med([r.info["solve_seconds"] for r in runs])
            ws = med([r.info["warm_start_seconds"] for r in runs])
            jerk_rows[(js, K)] = (pl.total_time, solve)
            out(
                f"| {js:g} a_max | {K} | {pl.total_time:.4f} | {', '.join(f'{x:.4f}' for x in pl.segment_times)} | "
                f"{pl.info['iterations']} | {solve:.3f} | {build:.3f} | {ws:.3f} |"
            )
    out()
    out(
        f"Every plan above passes `Plan.verify()` (v, a and j exact), hits the path points within 1e-9 and is C2. "
        f"Bang-bang lower bound (v/a only, same points): {BANG_BANG_LOWER} s.  NLP build 0.000: the NLP of "
        f"that K was built in a row above (it is cached per number of joints, segments and K; the limits are "
        f"parameters).  Solve = median of {max(1, R // 2)} runs."
    )
    out()

    out("### Other examples (task j_max = 5 a_max, K = 20)")
    out()
    out("| task | points | total (s) | segment times (s) | iterations | solve (s) | NLP build (s) |")
    out("|---|---|---|---|---|---|---|")
    for name in ("two_points.toml", "six_points.toml"):
        t = load_task(ROOT / "examples" / name)
        f = plan_jerk(t, K=20)
        runs = [plan_jerk(t, K=20) for _ in range(max(1, R // 2))]
        pl = runs[0]
        assert pl.feasible
        out(
            f"| examples/{name} | {t.waypoints.shape[0]} | {pl.total_time:.4f} | "
            f"{', '.join(f'{x:.4f}' for x in pl.segment_times)} | {pl.info['iterations']} | "
            f"{med([r.info['solve_seconds'] for r in runs]):.3f} | {f.info['setup_seconds']:.3f} |"
        )
    out()

    # ---------------- side by side
    K0 = 20 if 20 in ks else ks[-1]
    out("### Side by side")
    out()
    out("| method | duration (s) | solve (ms) | with setup (ms) |")
    out("|---|---|---|---|")
    out(
        f"| TOPP-RA, 1001 grid points (fixed cubic-spline path, jerk unbounded) | {tp_dur:.4f} | "
        f"{tp_solve * 1e3:.1f} | {tp_total * 1e3:.1f} |"
    )
    out(
        f"| IPOPT 3-5-3 sync optimum (global: screen + starts + refinement) | {s.totals:.4f} | "
        f"{sync_solve * 1e3:.1f} | {first_wall * 1e3:.1f} (first call, NLP build) |"
    )
    out(
        f"| IPOPT 3-5-3 per-joint optima (4 problems) | {', '.join(f'{x:.4f}' for x in p.totals)} | "
        f"{pj_solve * 1e3:.1f} | {pj_first_wall * 1e3:.1f} (first call) |"
    )
    for js in (2.0, 10.0):
        if (js, K0) in jerk_rows:
            tt, sv = jerk_rows[(js, K0)]
            out(f"| jerk planner, j_max = {js:g} a_max, K = {K0} | {tt:.4f} | {sv * 1e3:.1f} | see table |")
    out()
    out(
        f"IPOPT sync solve / TOPP-RA solve = {sync_solve / tp_solve:.2f} (ratio of medians; median of the "
        f"paired per-run ratios {med(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f}; goal <= 2); "
        f"jerk planner (10 a_max, K = {K0}) solve {jerk_rows.get((10.0, K0), (0, float('nan')))[1]:.3f} s "
        f"(goal <= 1 s); jerk plan vs TOPP-RA duration: "
        f"{jerk_rows.get((10.0, K0), (float('nan'), 0))[0]:.4f} s vs {tp_dur:.4f} s."
    )
    out(f"TOPP-RA passes the path points at {', '.join(f'{x:.4f}' for x in tp[0][2]['waypoint_times'])} s.")
    out()
    out(
        "Notes. The three methods solve different problems through the same four points: the 3-5-3 optimum "
        "is restricted to one spline family (rest-to-rest, cubic-quintic-cubic, segment times in [1, 5] s); "
        "TOPP-RA keeps a fixed geometric path (the not-a-knot cubic spline at s = 0..3) and its acceleration "
        "is bang-bang (jerk unbounded); the jerk planner chooses the path between the points itself "
        "(piecewise-constant jerk, K equal intervals per segment), so it can be shorter than TOPP-RA once "
        "j_max is large enough and K fine enough.  Solve times: TOPP-RA = `compute_trajectory`; IPOPT 3-5-3 = "
        "screen + all IPOPT calls + exact checks (NLP built once per process and cached); jerk = IPOPT + "
        "exact post-processing, without the NLP build and the 3-5-3 warm start (listed apart)."
    )

    out()
    if ns.landscape > 0:
        landscape(task, out, ns.landscape)
    if ns.sweep > 0:
        sweep(task, ns.sweep, ns.seed, out)

    Path(ns.out).parent.mkdir(parents=True, exist_ok=True)
    Path(ns.out).write_text("\n".join(lines) + "\n")
    print(f"\nwrote {ns.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
