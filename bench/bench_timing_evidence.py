"""The HIL timing tests' evidence rule, run as a series: the full default plan on localcan beside the control loop.

Per run: the decision ``hil/test_hil_stream.py`` makes (pass, expected failure and which rule, or fail), the
missed cycles, the executor's attribution of the missed-deadline events (host / cpu / own), and how many of
them overlap a stall of the control loop's probe on the loop's CPU against as many random 1.5 ms windows of
the same run (the association the overlap rule rests on).  Then the p99 rules: the executor's p99 lateness,
the control probe's share of wake-ups >= 0.25 ms late on the loop's CPU, and how many of the cycles over
100 us late overlap such a wake-up against the same windows moved to random times.  Figures in
docs/results.md section 4, "Expected failures of the timing tests".

    .venv/bin/python bench/bench_timing_evidence.py [--runs 10] [--cycle-ms 1]
"""

from __future__ import annotations

import argparse
import pathlib
import random
import sys
import tempfile
import time
from collections import Counter

QUICK_ARGS = "--runs 1"
ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "hil"))


def main() -> int:
    import pytest
    import test_hil_stream as T
    from _hil import PAPER_TASK, WITHHELD_MS, ControlLoop, Rig, slow_cycles

    from woodctl.bus.hostwatch import PROBE_RECORD_NS
    from woodctl.planner import plan
    from woodctl.task import load_task

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--cycle-ms", type=float, default=1.0)
    a = ap.parse_args()
    cyc = a.cycle_ms * 1e-3
    task = load_task(PAPER_TASK)
    p = plan(task, "goldspso", "sync", seed=task.optimizer.seed)
    rng = random.Random(1)
    decisions: Counter = Counter()
    for k in range(a.runs):
        with tempfile.TemporaryDirectory() as d:
            with ControlLoop() as ctl:
                out, _ = Rig("localcan", pathlib.Path(d)).run(p, task, PAPER_TASK, cyc)
        try:
            T._assert_timing(out, ctl)
            verdict = "pass"
        except pytest.xfail.Exception as e:
            verdict = "xfail (" + str(e).split(":")[0] + ")"
        except AssertionError:
            verdict = "FAIL"
        decisions[verdict] += 1
        r = out.report
        t0, t1 = T._stream_window(r)
        cpu = r["info"]["realtime"]["affinity"][0]
        probes = [q for q in ctl.probes if q.cpu == cpu]
        hit = sum(1 for s in out.loop.stalls
                  if any(q.late_ms(t0 + round(s.time_s * 1e9) - round(s.ms * 1e6), t0 + round(s.time_s * 1e9),
                                   PROBE_RECORD_NS) for q in probes))
        rnd = [rng.randint(t0, t1) for _ in range(200)]
        rnd_hit = sum(1 for x in rnd if any(q.late_ms(x, x + 1_500_000, PROBE_RECORD_NS) for q in probes))
        withheld = 100 * ctl.late_fraction(cpu, (t0, t1), WITHHELD_MS)
        slow = slow_cycles(out.loop, T.LATENESS_P99_US)
        over = sum(1 for d, w in slow if any(q.late_ms(d, w) for q in probes))
        moved = [(x, x + w - d) for (d, w), x in zip(slow, (rng.randint(t0, t1) for _ in slow))]
        over_rnd = sum(1 for d, w in moved if any(q.late_ms(d, w) for q in probes))
        causes = Counter(s.cause for s in out.loop.stalls)
        print(f"{time.strftime('%H:%M:%S')} {a.cycle_ms:g} ms run {k + 1}: {verdict}; missed {r['missed_cycles']}, "
              f"events host/cpu/own {causes['host']}/{causes['cpu']}/{causes['own']}, overlapping a control-probe "
              f"stall {hit}/{len(out.loop.stalls)}, random 1.5 ms windows {rnd_hit}/200; p99 "
              f"{r['lateness_us']['p99']:.1f} us, control probe >= {WITHHELD_MS:g} ms at {withheld:.2f} %, cycles "
              f"> 100 us late overlapping it {over}/{len(slow)} (moved at random {over_rnd}/{len(slow)})", flush=True)
    print(dict(decisions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
