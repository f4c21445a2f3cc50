"""Safety mutants, one at a time, against the unit suite: which ones survive.

Each mutant is one textual change (``old`` -> ``new``, ``old`` must occur exactly once) to a file of a
temporary copy of the tree (``git ls-files --cached --others --exclude-standard``: the work tree as it is,
untracked files included), followed by ``pytest -x -q`` on the unit-test files that cover that code
(``tests/...``; ``hil/`` only for the timing mutants of ``--hil``).
A mutant is *killed* when pytest fails, *survives* when it passes.  The test subsets per mutant are listed
below; ``--all-tests`` runs ``pytest tests -x -q`` instead (slow: 10+ minutes per mutant).

Usage::

    python tools/mutants.py [--only NAME ...] [--all-tests] [--hil]

``--hil`` adds the timing mutants (:data:`HIL_MUTANTS`: the loop sleeping 3 ms every 100 cycles), which the
unit suite cannot see; they run against ``hil/test_hil_control.py::test_timing_beside_a_hog`` (needs
SCHED_FIFO; about a minute each).

Prints one line per mutant and a Markdown table (docs/results.md, "Mutation check").  Exit status 1 when
a mutant survives, 0 when every one is killed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    """One plausible bug: ``old`` -> ``new`` in ``path``; ``tests``: the unit-test files run against it."""

    name: str
    area: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


_PSK = "        FaultKind.SIGINT,\n"
MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        "heartbeat-loss-path-stop",
        "stop choice",
        "woodctl/bus/loop/stops.py",
        _PSK,
        _PSK + "        FaultKind.HEARTBEAT_LOSS,\n",
        ("tests/test_stop_choice.py",),
    ),
    Mutant(
        "emcy-path-stop",
        "stop choice",
        "woodctl/bus/loop/stops.py",
        _PSK,
        _PSK + "        FaultKind.EMCY,\n",
        ("tests/test_stop_choice.py",),
    ),
    Mutant(
        "following-error-path-stop",
        "stop choice",
        "woodctl/bus/loop/stops.py",
        _PSK,
        _PSK + "        FaultKind.FOLLOWING_ERROR,\n",
        ("tests/test_stop_choice.py",),
    ),
    Mutant(
        "stale-tpdo-quick-stop",
        "stop choice",
        "woodctl/bus/loop/stops.py",
        "        FaultKind.TPDO_STALE,\n",
        "",
        ("tests/test_stop_choice.py",),
    ),
    Mutant(
        "ik-farthest-equivalent",
        "IK",
        "woodctl/robot.py",
        "k = min(range(k_lo, k_hi + 1), key=abs)",
        "k = max(range(k_lo, k_hi + 1), key=abs)",
        ("tests/test_ik_wrap.py", "tests/test_robot.py"),
    ),
    Mutant(
        "range-max-from-min",
        "range",
        "woodctl/trajectory.py",
        "if pos[i, 1] > hi + tol:",
        "if pos[i, 0] > hi + tol:",
        ("tests/test_range.py", "tests/test_planner.py"),
    ),
    Mutant(
        "peaks-no-interior-roots",
        "peaks",
        "woodctl/spline/poly.py",
        "        cand.append(np.clip(r, 0.0, T[..., None]))\n",
        "        cand.append(np.clip(r, 0.0, 0.0 * T[..., None]))\n",
        ("tests/test_spline.py", "tests/test_range.py", "tests/test_planner.py"),
    ),
    Mutant(
        "limits-accel-ignored",
        "limits",
        "woodctl/trajectory.py",
        '(("v_max", jt.v_max), ("a_max", jt.a_max), ("j_max", jt.j_max))',
        '(("v_max", jt.v_max), ("a_max", None), ("j_max", jt.j_max))',
        ("tests/test_planner.py", "tests/test_outputs.py"),
    ),
    Mutant(
        "bringup-heartbeat-consumer-node",
        "bring-up writes",
        "woodctl/bus/drive/bringup.py",
        '_u("<I", (cia402.EXECUTOR_NODE_ID << 16) | s.heartbeat_timeout_ms)',
        '_u("<I", (cia402.EXECUTOR_NODE_ID << 8) | s.heartbeat_timeout_ms)',
        ("tests/test_bringup_writes.py",),
    ),
    Mutant(
        "setpoints-truncated",
        "setpoints",
        "woodctl/bus/motion/setpoints.py",
        "scaled = np.rint(q * cpu)",
        "scaled = np.trunc(q * cpu)",
        ("tests/test_bus_setpoints.py", "tests/test_loop.py"),
    ),
    Mutant(
        "pathclock-euler",
        "path clock",
        "woodctl/bus/motion/pathclock.py",
        "tau = self.tau + dt * r + dt * dt * (2.0 * u + u0) / 6.0",
        "tau = self.tau + dt * r",
        ("tests/test_pathclock_integral.py", "tests/test_pathclock.py"),
    ),
    Mutant(
        "busload-no-stuffing",
        "bus load",
        "woodctl/cia402/busload.py",
        "bits += (34 + 8 * n_bytes - 1) // 4",
        "bits += (34 + 8 * n_bytes - 1) // 5",
        ("tests/test_bus_busload.py",),
    ),
    Mutant(
        "pdo-answers-previous-sync",
        "PDO handling",
        "woodctl/bus/loop/receiver.py",
        "self.latest[i] = (sw, pos, self.sync_index, n)",
        "self.latest[i] = (sw, pos, self.sync_index - 1, n)",
        ("tests/test_loop.py", "tests/test_bus_frames.py"),
    ),
    Mutant(
        "emcy-error-reset-is-a-fault",
        "PDO handling",
        "woodctl/bus/loop/receiver.py",
        "if code != cia402.EMCY_NO_ERROR:",
        "if code >= cia402.EMCY_NO_ERROR:",
        ("tests/test_stop_choice.py",),
    ),
    Mutant(
        "watchdog-heartbeat-doubled",
        "watchdog limits",
        "woodctl/bus/loop/watchdogs.py",
        "if now - ref > L.hb_timeout_ns:",
        "if now - ref > 2 * L.hb_timeout_ns:",
        ("tests/test_loop.py", "tests/test_stop_choice.py"),
    ),
    Mutant(
        "watchdog-stale-doubled",
        "watchdog limits",
        "woodctl/bus/loop/watchdogs.py",
        "if tr.age[i] >= L._stale and tr.sync[i] >= 0:",
        "if tr.age[i] >= 2 * L._stale and tr.sync[i] >= 0:",
        ("tests/test_loop.py", "tests/test_stop_choice.py"),
    ),
)


#: timing mutants: the unit suite cannot see them (no real time there); the HIL self-test of the timing rule can
HIL_MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        "loop-periodic-stall",
        "executor loop timing (HIL)",
        "woodctl/bus/loop/cyclic.py",
        "                    self.cycle(self._wait(self.t_next))\n",
        "                    self.cycle(self._wait(self.t_next))\n"
        "                    if self.k % 100 == 0:\n"
        "                        time.sleep(0.003)\n",
        ("hil/test_hil_control.py::test_timing_beside_a_hog",),
    ),
)


def _copy_tree(dst: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout
    for rel in files.decode().split("\0"):
        if not rel or not (ROOT / rel).is_file():
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst / rel)


def run_one(m: Mutant, base: Path, all_tests: bool) -> tuple[str, float, str]:
    """Apply ``m`` to the copy at ``base``, run its tests, restore; (result, seconds, last line)."""
    f = base / m.path
    text = f.read_text()
    if text.count(m.old) != 1:
        return "not applied", 0.0, f"{m.old!r} occurs {text.count(m.old)} times in {m.path}"
    f.write_text(text.replace(m.old, m.new))
    try:
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
        cmd += ["tests"] if all_tests and m.tests[0].startswith("tests/") else list(m.tests)
        env = dict(os.environ, PYTHONPATH=str(base), PYTHONDONTWRITEBYTECODE="1")
        t0 = time.monotonic()
        r = subprocess.run(cmd, cwd=base, capture_output=True, text=True, env=env, timeout=3600)
        dt = time.monotonic() - t0
        lines = r.stdout.strip().splitlines() or [""]
        failed = [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
        tail = (failed[0] if failed else "") + " | " + lines[-1]
        if r.returncode not in (0, 1):  # 2-5: interrupted, internal error, usage error, no tests: not a kill
            return f"broken run (pytest exit {r.returncode})", dt, tail
        return ("killed" if r.returncode == 1 else "survives"), dt, tail
    finally:
        f.write_text(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="mutant names")
    ap.add_argument("--all-tests", action="store_true", help="run pytest tests -x -q for every mutant")
    ap.add_argument("--hil", action="store_true", help="also the timing mutants, against the HIL self-test")
    args = ap.parse_args(argv)
    pool = MUTANTS + (HIL_MUTANTS if args.hil else ())
    chosen = [m for m in pool if args.only is None or m.name in args.only]
    rows = []
    with tempfile.TemporaryDirectory(prefix="woodctl-mutants-") as tmp:
        base = Path(tmp)
        _copy_tree(base)
        base_tests = sorted({t for m in chosen for t in m.tests})
        ok = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *base_tests],
            cwd=base,
            capture_output=True,
            text=True,
            env=dict(os.environ, PYTHONPATH=str(base)),
        )
        if ok.returncode != 0 and not args.all_tests:
            failed = [ln for ln in ok.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
            print("the unmutated copy fails its tests: " + "; ".join(failed) + " | " + ok.stdout.strip()[-200:])
            return 2
        for m in chosen:
            res, dt, tail = run_one(m, base, args.all_tests)
            print(f"{m.name}: {res} ({dt:.0f} s) {tail}", flush=True)
            rows.append((m, res, dt))
    print("\n| mutant | area | change | tests run | result |\n|---|---|---|---|---|")
    for m, res, dt in rows:
        tests = "tests/" if args.all_tests else ", ".join(Path(t).name for t in m.tests)
        print(f"| {m.name} | {m.area} | `{m.path}` | {tests} | {res} ({dt:.0f} s) |")
    return 1 if any(res != "killed" for _m, res, _dt in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
