"""Progress and interrupt of long CasADi/IPOPT solves (``woodctl.reference._casadi``), in real processes.

References: the exit-code contract (130 after SIGINT/SIGTERM, never -15, nothing written, no
traceback, one line) and a clean stderr for short solves.  Nothing here depends on wall time or the
machine's load: the signal goes out once progress has appeared on stderr (the solve is running), and
the solve could not have finished instead (exit 0 and a plan would fail the test).  The stop latency
(goal: 1 s) is measured by bench/bench_scale.py --interrupt, not asserted.
"""

from __future__ import annotations

import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("casadi")

from woodctl.errors import Interrupted
from woodctl.reference import _casadi

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper.toml"


def _task_file(tmp_path: pathlib.Path, n: int, seed: int = 1) -> pathlib.Path:
    """The paper's task with ``n`` random path points well inside its ranges."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array([0.1, 0.1, -1.4, -1.4]), np.array([0.9, 1.4, 1.4, 1.4])
    wp = lo + rng.random((n, 4)) * (hi - lo)
    rows = ",\n  ".join("[" + ", ".join(f"{x:.6f}" for x in r) + "]" for r in wp)
    src = re.sub(
        r"waypoints = \[.*?\n\]\n", lambda m: "waypoints = [\n  " + rows + "]\n", PAPER.read_text(), flags=re.S
    )
    path = tmp_path / f"random{n}.toml"
    path.write_text(src)
    return path


# The global NLP (the reference strategy) on a task big enough to run for seconds.
RUNNER = (
    "import sys; import woodctl.reference.jerk as j; j.DEFAULT_STRATEGY = 'global'; "
    "from woodctl.cli import main; sys.argv = ['woodctl'] + sys.argv[1:]; raise SystemExit(main())"
)


def _interrupt(tmp_path, sig, default=False):
    """SIGINT/SIGTERM at the first progress line (WOODCTL_PROGRESS_AFTER=0: progress from the start): the
    global NLP on 24 points, or the default strategy on 256 points."""
    task = _task_file(tmp_path, 256 if default else 24)
    out = tmp_path / "plan.json"
    head = ["-m", "woodctl.cli"] if default else ["-c", RUNNER]
    cmd = [sys.executable, *head, "plan", str(task), "--method", "jerk", "--jerk-scale", "2", "--out", str(out)]
    env = dict(os.environ, WOODCTL_PROGRESS_AFTER="0")
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        first = p.stderr.readline()  # the first progress line: the solve is running
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=300)  # a guard against a hang only
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return first, p.returncode, stdout, stderr, out


@pytest.mark.parametrize("sig, default", [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGINT, True)])
def test_signal_during_solve_exits_130(tmp_path, sig, default):
    first, rc, stdout, stderr, out = _interrupt(tmp_path, sig, default)
    assert first.startswith("woodctl: jerk planner") and "objective" in first
    assert rc == 130, stderr
    assert not out.exists()
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    lines = stderr.strip().splitlines()
    assert re.fullmatch(rf"woodctl: error: jerk planner: interrupted by {sig.name} after .* nothing written", lines[-1])
    assert all(PROGRESS_LINE.fullmatch(line) for line in [first.rstrip("\n"), *lines[:-1]]), stderr
    assert stdout == ""


PROGRESS_LINE = re.compile(
    r"woodctl: jerk planner(, [^:]+)?: \d+\.\d s, (iteration \d+, )?objective [-+0-9.e]+"
    r"(, primal infeasibility \S+)?"
)


def test_short_solve_keeps_stderr_clean(tmp_path):
    # whatever the machine's load: stderr holds nothing but progress lines (none once the solve is
    # shorter than PROGRESS_AFTER), no warning, no traceback; with the threshold at 0 they do appear
    out = tmp_path / "plan.json"
    cmd = [
        sys.executable,
        "-m",
        "woodctl.cli",
        "plan",
        str(PAPER),
        "--method",
        "jerk",
        "--jerk-scale",
        "2",
        "--out",
        str(out),
    ]
    for after in (None, "0"):
        env = dict(os.environ, **({} if after is None else {"WOODCTL_PROGRESS_AFTER": after}))
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120, env=env)
        assert r.returncode == 0, r.stderr
        lines = r.stderr.splitlines()
        assert all(PROGRESS_LINE.fullmatch(line) for line in lines), r.stderr
        assert out.exists()
        if after == "0":
            assert lines


def test_region_restores_handlers_and_raises_after_a_signal():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with (
        pytest.raises(Interrupted, match="test region: interrupted by SIGTERM") as ei,
        _casadi.interruptible("test region") as mon,
    ):
        assert signal.getsignal(signal.SIGINT) is _casadi._on_signal
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # the Python-level handler runs between bytecodes
        assert mon.interrupted  # only the flag: the region's code goes on
    assert ei.value.exit_code == 130
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_callback_stops_ipopt_at_the_next_iteration():
    ca = _casadi.ca
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, "g": x[0] + x[1]}
    solver = _casadi.nlpsol("test_rosenbrock", nlp, dict(_casadi.IPOPT_BASE))
    r, st = _casadi.ipopt_call(solver, x0=[-1.2, 1.0], lbg=-10, ubg=10)
    assert st["return_status"] == "Solve_Succeeded"
    np.testing.assert_allclose(r["x"], [1.0, 1.0], atol=1e-6)
    with (
        pytest.raises(Interrupted, match=r"rosenbrock: interrupted by SIGINT .*3 IPOPT iterations"),
        _casadi.interruptible("rosenbrock") as mon,
    ):
        step = mon._iteration

        def flag_at_3(f, g):
            if mon.iterations == 2:
                mon.signum = signal.SIGINT  # as the handler would set it, during the 3rd iteration
            return step(f, g)

        mon._iteration = flag_at_3
        _casadi.ipopt_call(solver, x0=[-1.2, 1.0], lbg=-10, ubg=10)
    assert solver.stats()["return_status"] == "User_Requested_Stop"
    assert st["iter_count"] > 3  # the full solve needs more: it was stopped, not finished
