"""Executor timing with four simulated drives on the virtual bus: `woodctl demo` at 2 ms and 1 ms.

Runs the demo (plan the paper's task, verify, stream the whole plan) several
times per cycle in fresh processes and prints, per run, the metrics report
(docs/design.md, 4.7): missed cycles, loop lateness p50/p99/max, executor CPU per
cycle, late TPDOs, estimated peaks against the limits, final errors and the
frame-log count.  The issue's goals (zero missed cycles, lateness p99 <= 100
us, final error <= 1e-5, est. v <= 1.02 v_max, est. a <= 1.05 a_max) are
reported as met / not met; they are measured here, not asserted in tests.

    .venv/bin/python bench/bench_stream_timing.py [--runs 3] [--cycles 2,1]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: arguments of ``bench/run_all.py --quick`` (bench/README.md)
QUICK_ARGS = "--runs 1 --cycles 2"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cycles", default="2,1", help="cycle periods in ms, comma-separated")
    a = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    for cyc in [float(c) for c in a.cycles.split(",")]:
        for k in range(a.runs):
            with tempfile.TemporaryDirectory() as d:
                rep = pathlib.Path(d) / "r.json"
                r = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "woodctl.cli",
                        "demo",
                        "--cycle-ms",
                        f"{cyc:g}",
                        "--json",
                        str(rep),
                        "--out",
                        d,
                    ],
                    capture_output=True,
                    text=True,
                    cwd=ROOT,
                )
                if not rep.exists():
                    print(f"{cyc:g} ms run {k + 1}: exit {r.returncode}, no report: {r.stderr.strip()[-300:]}")
                    continue
                m = json.loads(rep.read_text())
            lat, cpu = m["lateness_us"], m["cpu_us_per_cycle"]
            vr = max(j["max_est_velocity"] / j["v_max"] for j in m["joints"])
            ar = max(j["max_est_acceleration"] / j["a_max"] for j in m["joints"])
            fe = max(abs(j["final_error"]) for j in m["joints"])
            complete = m["log_frames"] == m["frames_sent"] + m["frames_received"]
            goals = (
                m["missed_cycles"] == 0
                and lat["p99"] <= 100
                and fe <= 1e-5
                and vr <= 1.02
                and ar <= 1.05
                and complete
                and r.returncode == 0
            )
            print(
                f"{cyc:g} ms run {k + 1}: exit {r.returncode} ({m['exit_reason']}), {m['cycles']} cycles, "
                f"missed {m['missed_cycles']}, lateness p50/p99/max {lat['p50']:.1f}/{lat['p99']:.1f}/"
                f"{lat['max']:.0f} us, CPU/cycle p50/p99 {cpu['p50']:.0f}/{cpu['p99']:.0f} us, late TPDOs "
                f"{m['tpdo_late']}, est v/v_max {vr:.4f}, est a/a_max {ar:.4f}, final error {fe:.2g}, "
                f"log {m['log_frames']} = {m['frames_sent']} + {m['frames_received']}: {complete}; "
                f"goals {'met' if goals else 'NOT met'}",
                flush=True,
            )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
