"""The synchronized GoldS-PSO plan (the whole ``woodctl.plan`` call) against TOPP-RA, side by side.

Both in this process, interleaved, on the paper's four path points and limits:
TOPP-RA with a cubic `SplineInterpolator`, joint velocity and acceleration
constraints and 1001 grid points (setup + `compute_trajectory`, and the solve
alone), and `woodctl.plan(task, "goldspso", "sync")`: the default (stopping
rule, polish), the paper's fixed 300 iterations polished and unpolished, and
basic PSO.  Each includes the exact feasibility check of the result (limits
and travel ranges).  Medians over repeats.  Run under ``woodctl-quiet``.

    .venv/bin/python bench/bench_plan_speed.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from toppra_ref import toppra_plan  # noqa: E402

from woodctl import load_task  # noqa: E402
from woodctl.planner import plan  # noqa: E402

CASES: dict[str, dict[str, Any]] = {
    "GoldS-PSO sync, woodctl plan default (stopping rule, polish)": {"method": "goldspso"},
    "GoldS-PSO sync, 300 iterations, polish": {"method": "goldspso", "patience": 0},
    "GoldS-PSO sync, 300 iterations, unpolished": {"method": "goldspso", "patience": 0, "polish": False},
    "basic PSO sync, default": {"method": "pso"},
}

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--repeats 3"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    a = ap.parse_args()
    task = load_task(ROOT / "examples" / "paper.toml")
    toppra_plan(task)  # warm up imports and caches of both
    for kw in CASES.values():
        plan(task, mode="sync", seed=1, **kw)
    total, solve = [], []
    times: dict[str, list[float]] = {k: [] for k in CASES}
    result: dict[str, tuple[float, int]] = {}
    for k in range(a.repeats):
        dur, s, extra = toppra_plan(task, gridpoints=1001)
        total.append(extra["total_seconds"])
        solve.append(s)
        for name, kw in CASES.items():
            t0 = time.perf_counter()
            p = plan(task, mode="sync", seed=1 + k, **kw)
            times[name].append(time.perf_counter() - t0)
            if k == 0:
                result[name] = (p.total_time, p.info["iterations_run"])
    m = statistics.median
    print(
        f"TOPP-RA (1001 grid points): setup+solve {m(total) * 1e3:.1f} ms, solve {m(solve) * 1e3:.1f} ms, "
        f"duration {dur:.4f} s"
    )
    for name in CASES:
        tot, its = result[name]
        print(
            f"{name}: {m(times[name]) * 1e3:.1f} ms, ratio to TOPP-RA {m(times[name]) / m(total):.2f} "
            f"(to its solve alone {m(times[name]) / m(solve):.2f}); seed 1: total {tot:.4f} s, {its} iterations"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
