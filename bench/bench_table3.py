"""Time the full Table 3 run against evaluating the bare objectives as often.

    .venv/bin/python bench/bench_table3.py [--workers 2] [--runs 30 --iters 1000 --particles 30 --dim 30]
                                           [--out bench-out/table3-timing]

Measures, in one run:

1. *bare*: every F1–F8 objective evaluated on a (runs, particles, dim) array
   ``(iters + 1) x len(algorithms)`` times, one process (the evaluations the
   table needs, with the same array shapes, nothing else; best of two passes);
2. *table*: ``woodctl bench`` with the given flags (wall clock, and the CPU
   time of this process plus its worker processes).

Prints both and the ratio table/bare, appends one line to ``OUT/timing.log``
and writes ``OUT/timing.json``.  The goal is ``table <= 2 x bare`` with
``--workers 2`` on the 2-core machine.  This is a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from woodctl.cli import main as woodctl_main
from woodctl.commands.bench import ALGORITHMS, FUNCTIONS
from woodctl.swarm.benchmarks import BENCHMARKS, make_objective

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--runs 3 --iters 100 --out bench-out/quick/table3-timing"


def bare_seconds(runs: int, iters: int, particles: int, dim: int, n_alg: int, functions: list[str]) -> float:
    """Seconds to evaluate each objective (iters+1)*n_alg times on (runs, particles, dim) arrays."""
    rng = np.random.default_rng(0)
    total = 0.0
    for name in functions:
        b = BENCHMARKS[name]
        f = make_objective(name, np.random.default_rng(1))
        X = rng.uniform(b.lower, b.upper, (runs, particles, dim))
        f(X)
        t0 = time.perf_counter()
        for _ in range((iters + 1) * n_alg):
            f(X)
        total += time.perf_counter() - t0
    return total


def cpu_seconds() -> float:
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--iters", type=int, default=1000)
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--dim", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=os.path.join("bench-out", "table3-timing"))
    a = ap.parse_args(argv)
    functions, algorithms = list(FUNCTIONS), list(ALGORITHMS)
    n_eval = len(functions) * len(algorithms) * a.runs * a.particles * (a.iters + 1)

    bare = min(bare_seconds(a.runs, a.iters, a.particles, a.dim, len(algorithms), functions) for _ in range(2))

    cmd = [
        "bench",
        "--runs",
        str(a.runs),
        "--iters",
        str(a.iters),
        "--particles",
        str(a.particles),
        "--dim",
        str(a.dim),
        "--workers",
        str(a.workers),
        "--seed",
        str(a.seed),
        "--out",
        a.out,
    ]
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    rc = woodctl_main(cmd)
    table = time.perf_counter() - t0
    cpu = cpu_seconds() - cpu0
    if rc != 0:
        return rc

    ratio = table / bare
    print()
    print(
        f"evaluations          {n_eval:,} ({len(functions)} functions x {len(algorithms)} algorithms x "
        f"{a.runs} runs x {a.particles} particles x {a.iters + 1})"
    )
    print(f"bare objectives      {bare:7.2f} s  (1 process)")
    print(f"woodctl bench        {table:7.2f} s  wall, {cpu:.2f} s CPU, --workers {a.workers}")
    print(f"ratio table / bare   {ratio:7.2f}   (goal <= 2)")
    rec = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": "woodctl " + " ".join(cmd),
        "evaluations": n_eval,
        "bare_s": round(bare, 3),
        "table_wall_s": round(table, 3),
        "table_cpu_s": round(cpu, 3),
        "ratio": round(ratio, 3),
        "workers": a.workers,
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "timing.json"), "w", encoding="utf-8") as fh:
        json.dump(rec, fh, indent=2)
    with open(os.path.join(a.out, "timing.log"), "a", encoding="utf-8") as fh:
        fh.write(json.dumps(rec) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
