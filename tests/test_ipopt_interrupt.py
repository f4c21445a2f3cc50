"""SIGINT/SIGTERM during the IPOPT 3-5-3 reference (``woodctl plan --method ipopt``), in real processes.

References: the exit-code contract (130, never -15; nothing written; one line on stderr, no traceback)
and the stop latency goal (1 s after the signal).  The runner slows every IPOPT iteration down by
20 ms in the shared iteration callback and shows progress at once, so the signal is sure to land
inside a solve (the paper's solve takes a fraction of a second).
"""

from __future__ import annotations

import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("casadi")

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"

RUNNER = ("import sys, time; from woodctl.reference import _casadi as c; c.PROGRESS_AFTER = 0.0; "
          "step = c.SolveMonitor._iteration\n"
          "def slow(self, f, g):\n    time.sleep(0.02)\n    return step(self, f, g)\n"
          "c.SolveMonitor._iteration = slow\n"
          "from woodctl.cli import main; sys.argv = ['woodctl'] + sys.argv[1:]; raise SystemExit(main())")


@pytest.mark.parametrize("sig, mode", [(signal.SIGINT, "sync"), (signal.SIGTERM, "per-joint")])
def test_signal_during_the_ipopt_solve_exits_130_and_writes_nothing(tmp_path, sig, mode):
    out = tmp_path / "plan.json"
    p = subprocess.Popen([sys.executable, "-c", RUNNER, "plan", str(PAPER), "--method", "ipopt", "--mode", mode,
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        first = p.stderr.readline()                  # the first progress line: IPOPT is iterating
        sent = time.perf_counter()
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=30)
        latency = time.perf_counter() - sent
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert first.startswith("woodctl: 3-5-3 reference (IPOPT)") and "iteration" in first
    assert p.returncode == 130
    assert latency < 1.0, latency
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert re.fullmatch(rf"woodctl: error: 3-5-3 reference \(IPOPT\): interrupted by {sig.name} after .* "
                        r"nothing written", stderr.strip().splitlines()[-1])
    assert stdout == ""


def test_ipopt_plan_without_a_signal_keeps_stderr_clean(tmp_path):
    out = tmp_path / "plan.json"
    r = subprocess.run([sys.executable, "-m", "woodctl.cli", "plan", str(PAPER), "--method", "ipopt",
                        "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    # whatever the machine's load: stderr holds nothing but progress lines (none when the solve is
    # shorter than PROGRESS_AFTER), no warning, no traceback
    assert r.returncode == 0 and out.exists()
    progress = re.compile(r"woodctl: 3-5-3 reference \(IPOPT\)(, [^:]+)?: \d+\.\d s, (iteration \d+, )?"
                          r"objective [-+0-9.e]+(, primal infeasibility \S+)?")
    assert [ln for ln in r.stderr.splitlines() if not progress.fullmatch(ln)] == []
