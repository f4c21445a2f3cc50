"""Per-cycle cost of the path clock (woodctl.bus.motion.pathclock) on the demo's plan, at 2 ms and 1 ms.

The plan is the one `woodctl demo` streams (paper task, GoldS-PSO synchronized, seed 1).  Per
cycle period it measures, with the garbage collector off as in the loop:

* construction (cell tables, sparse table) and the stop bound (simulated stops);
* ``PathClock.step()`` at a steady rate (no ramp), and during an operator session (hold at 1.5 s,
  resume 0.5 s after standstill, override 0.5, override 1.2, stop at 6 s of wall time), split into
  cycles with a steady rate and cycles inside a ramp (where the certification runs);
* ``PathSampler.counts()`` (the setpoints of the cycle in counts);
* the certifications per ramp cycle.

Each call is timed with ``perf_counter_ns`` (the timer's own cost, measured and printed, is included).

    woodctl-quiet .venv/bin/python bench/bench_pathclock.py [--cycles 2,1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import gc
import os
import time

import numpy as np

from woodctl.bus.motion.pathclock import PathClock, PathSampler
from woodctl.planner import plan
from woodctl.task import DEFAULT_TASK, load_task

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--repeat 1 --cycles 2"


def _pct(ns: list[int]) -> str:
    a = np.asarray(ns, float) / 1e3
    return f"{np.median(a):.2f} / {np.percentile(a, 99):.2f} / {a.max():.1f}"


def session(p, limits, dt: float):
    """One operator session; returns per-step ns split into steady and ramp cycles, and certifications."""
    clock = PathClock(p, dt, limits)
    steady: list[int] = []
    ramp: list[int] = []
    certs: list[int] = []
    now = time.perf_counter_ns
    k, held_at = 0, None
    while not clock.done and clock.state != "stopped":
        t_wall = k * dt
        if k == int(1.5 / dt):
            clock.hold()
        if clock.state == "held" and held_at is None:
            held_at = k
        if held_at is not None and k == held_at + int(0.5 / dt):
            clock.resume()
        if k == int(3.5 / dt):
            clock.set_override(0.5)
        if k == int(4.5 / dt):
            clock.set_override(1.2)
        if t_wall >= 6.0 and clock.state != "stopping":
            clock.stop()
        n0 = clock.certifications
        before = clock.state
        t0 = now()
        clock.step()
        t1 = now()
        (steady if before in ("running", "held") else ramp).append(t1 - t0)
        if before not in ("running", "held"):
            certs.append(clock.certifications - n0)
        k += 1
    return steady, ramp, certs


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", default="2,1", help="cycle periods in ms")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    task = load_task(DEFAULT_TASK)
    p = plan(task, seed=1)
    limits = p.limits_for(task)
    print(f"plan: {p.total_time:.4f} s, load average {os.getloadavg()[0]:.2f}")
    now = time.perf_counter_ns
    timer = min(-(now() - now()) for _ in range(10000))
    print(f"perf_counter_ns pair: {timer} ns (included in every figure below)")
    print(
        "| cycle | construction (ms) | stop bound (ms) | bound (s) | steady step p50/p99/max (us) | "
        "ramp step p50/p99/max (us) | certifications per ramp cycle mean/max | counts() p50/p99/max (us) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for cyc in [float(c) / 1e3 for c in a.cycles.split(",")]:
        gc.collect()
        gc.disable()
        try:
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                PathClock(p, cyc, limits, stop_bound=False)
                t1 = time.perf_counter()
                clock = PathClock(p, cyc, limits)
                t2 = time.perf_counter()
                steady, ramp, certs = session(p, limits, cyc)
                s = PathSampler(p, task.can.counts_per_unit)
                out = [0] * p.n_joints
                cnt = []
                for tau in np.linspace(0.0, p.total_time, 5000).tolist():
                    t3 = now()
                    s.counts(tau, out)
                    cnt.append(now() - t3)
                print(
                    f"| {cyc * 1e3:g} ms | {(t1 - t0) * 1e3:.0f} | {(t2 - t1 - (t1 - t0)) * 1e3:.0f} | "
                    f"{clock.stop_bound_s:.3f} | {_pct(steady)} | {_pct(ramp)} | "
                    f"{np.mean(certs):.2f} / {max(certs)} | {_pct(cnt)} |",
                    flush=True,
                )
        finally:
            gc.enable()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
