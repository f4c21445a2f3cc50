"""30-seed statistics of the swarm planners on the paper's task (synchronized mode).

For GoldS-PSO, PSO and Gold-SA, each constraint handling (scale, penalty),
polished or not, and the update run in "centered" or the paper's literal
"native" coordinates, all with the paper's fixed 300 iterations (``patience=0``),
plus the default stopping rule (``patience=30``) for the polished runs: mean,
best, worst, feasible count and the gap of the mean to the exact synchronized
optimum 7.4756 s (IPOPT reference).  Every
plan is judged by the exact check (`Plan.verify()`); an infeasible plan (only
possible unpolished under ``penalty`` if the swarm never finds a feasible
point) is counted and left out of mean/best/worst.

    .venv/bin/python bench/bench_sync_stats.py [--seeds 30] [--out docs/sync_stats.md]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from woodctl import load_task  # noqa: E402
from woodctl.errors import InfeasibleError  # noqa: E402
from woodctl.planner import plan  # noqa: E402

OPT = 7.4756

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--seeds 2"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--out", default=None, help="write the markdown table here")
    a = ap.parse_args()
    task = load_task(ROOT / "examples" / "paper.toml")
    configs = []
    for method in ("goldspso", "pso", "goldsa"):
        for constraints in ("scale", "penalty"):
            for pol in (True, False):
                configs.append((method, constraints, pol, "centered", 0))
            configs.append((method, constraints, True, "centered", 30))
    configs.append(("goldspso", "scale", False, "native", 0))
    configs.append(("goldspso", "penalty", False, "native", 0))
    rows = []
    for method, constraints, pol, coords, patience in configs:
        totals, nfeas, t0 = [], 0, time.perf_counter()
        for seed in range(1, a.seeds + 1):
            try:
                p = plan(
                    task,
                    method=method,
                    mode="sync",
                    seed=seed,
                    constraints=constraints,
                    polish=pol,
                    coords=coords,
                    patience=patience,
                )
            except InfeasibleError:
                continue
            if p.verify().feasible:
                nfeas += 1
                totals.append(p.total_time)
        dt = (time.perf_counter() - t0) / a.seeds
        t = np.array(totals)
        mean = t.mean() if t.size else float("nan")
        stop = "300 iterations" if patience == 0 else f"patience {patience}"
        rows.append(
            (
                method,
                constraints,
                "yes" if pol else "no",
                coords,
                stop,
                mean,
                t.min() if t.size else np.nan,
                t.max() if t.size else np.nan,
                f"{nfeas}/{a.seeds}",
                100 * (mean - OPT) / OPT,
                dt * 1e3,
            )
        )
        print(
            f"{method:9s} {constraints:8s} polish={pol!s:5s} {coords:8s} {stop:14s} mean {mean:.4f} "
            f"best {rows[-1][6]:.4f} worst {rows[-1][7]:.4f} feasible {nfeas}/{a.seeds} gap {rows[-1][9]:+.3f} %  "
            f"{dt * 1e3:.0f} ms/run",
            flush=True,
        )
    head = (
        "| method | constraints | polish | coords | stop | mean s | best s | worst s | feasible "
        "| gap of mean to 7.4756 | ms/run |\n|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]:.4f} | {r[6]:.4f} | {r[7]:.4f} | {r[8]} | "
        f"{r[9]:+.3f} % | {r[10]:.0f} |\n"
        for r in rows
    )
    if a.out:
        pathlib.Path(a.out).write_text(head + body, encoding="utf-8")
        print(f"wrote {a.out}")
    else:
        print(head + body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
