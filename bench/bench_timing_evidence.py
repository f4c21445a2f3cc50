"""The HIL timing tests' per-deadline rule, run as a series: the full default plan on localcan beside the control loop.

Per run: the decision ``hil/test_hil_stream.py`` makes (pass, expected failure, or fail), the missed
deadlines and the events (skipped deadlines and cycles later than half a cycle, ``_hil.events``), how many
events overlap a record of the control loop's probe on the loop's CPU against as many windows of the same
lengths moved to random times of the run (the association the rule rests on), the executor's attribution
(host / cpu / own) beside that evidence, and the p99 lateness.  Figures in docs/results.md section 4.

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
    from _hil import PAPER_TASK, ControlLoop, Rig, events, judge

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
        with tempfile.TemporaryDirectory() as d, ControlLoop() as ctl:
            out = Rig("localcan", pathlib.Path(d)).run(p, task, PAPER_TASK, cyc)
        try:
            T._assert_timing(out, ctl)
            verdict = "pass"
        except pytest.xfail.Exception as e:
            verdict = "xfail (" + str(e).split(":")[0] + ")"
        except AssertionError as e:
            verdict = "FAIL"
            print(f"  FAIL: {str(e).splitlines()[0][:600]}", flush=True)
        decisions[verdict] += 1
        r = out.report
        cpu = r["info"]["realtime"]["affinity"][0]
        t0 = out.loop.t0_ns
        t1 = t0 + round((r["cycles"] + r["missed_cycles"]) * cyc * 1e9)
        ev = events(out.loop, 0.5 * cyc * 1e9)
        cyc_ns = round(cyc * 1e9)
        hit = sum(1 for d, w in ev if ctl.evidence(cpu, d, w, cyc_ns))
        starts = (rng.randint(t0, t1) for _ in ev)
        rnd_hit = sum(1 for (d, w), x in zip(ev, starts, strict=True) if ctl.evidence(cpu, x, x + w - d, cyc_ns))
        causes = Counter(s.cause for s in out.loop.stalls)
        figures = judge(out.loop, ctl, cpu, r["lateness_us"]["p99"], T.LATENESS_P99_US)[2]
        print(
            f"{time.strftime('%H:%M:%S')} {a.cycle_ms:g} ms run {k + 1}: {verdict}; missed {r['missed_cycles']}, "
            f"events {len(ev)}, overlapping a control-probe record {hit}/{len(ev)} (moved at random "
            f"{rnd_hit}/{len(ev)}); executor host/cpu/own {causes['host']}/{causes['cpu']}/{causes['own']}; p99 "
            f"{r['lateness_us']['p99']:.1f} us, max {r['lateness_us']['max']:.1f} us | {figures}",
            flush=True,
        )
    print(dict(decisions))
    return 0


if __name__ == "__main__":
    sys.exit(main())
