"""Run every benchmark in ``bench/`` (``bench_*.py``), each as its own subprocess.

    .venv/bin/python bench/run_all.py [--quick] [--list] [--timeout S] [--log-dir DIR] [NAME ...]

``make bench`` runs this; ``make bench BENCH_ARGS=--quick`` runs the quick mode, which finishes in a few
minutes.  The convention a benchmark follows to take part in the quick mode is in ``bench/README.md``:
a module-level string ``QUICK_ARGS = "--runs 2"`` (arguments appended in quick mode), else a script
that handles ``--quick`` itself gets ``--quick``.  A script with neither
is skipped in quick mode, with a line that says so.  Benchmarks the project expects but that are not in
this checkout are named and skipped.  The exit code is 0 when every benchmark that ran exited 0.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent

#: Benchmarks the project expects (docs/design.md, "Benchmarks"); a missing one is skipped with a line.
EXPECTED: tuple[str, ...] = (
    "bench_plan_speed",
    "bench_sync_stats",
    "bench_table3",
    "bench_reference",
    "bench_stream_timing",
    "bench_scale",
    "bench_demo_series",
    "bench_pathclock",
)


@dataclass(frozen=True)
class Benchmark:
    """One ``bench_*.py`` script and how it runs in quick mode."""

    name: str
    path: Path
    quick_args: tuple[str, ...] | None  # None: no quick mode (skipped with --quick)
    quick_source: str  # "QUICK_ARGS", "--quick" or "none"


def quick_mode(path: Path) -> tuple[tuple[str, ...] | None, str]:
    """How ``path`` runs in quick mode, read from its source without importing it.

    Returns
    -------
    args : tuple of str or None
        The arguments to append, or None when the script has no quick mode.
    source : str
        ``"QUICK_ARGS"`` (a module-level string literal), ``"--quick"`` (the script handles the
        flag) or ``"none"``.
    """
    src = path.read_text(encoding="utf-8")
    tree = ast.parse(src, filename=str(path))
    for node in tree.body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else ([node.target] if isinstance(node, ast.AnnAssign) and node.value is not None else [])
        )
        value = getattr(node, "value", None)
        for t in targets:
            if isinstance(t, ast.Name) and t.id == "QUICK_ARGS":
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    return tuple(shlex.split(value.value)), "QUICK_ARGS"
                raise SystemExit(f"run_all: {path.name}: QUICK_ARGS must be a string literal")
    handles = any(isinstance(n, ast.Constant) and n.value == "--quick" for n in ast.walk(tree))
    if handles:
        return ("--quick",), "--quick"
    return None, "none"


def discover(bench_dir: Path = BENCH) -> list[Benchmark]:
    """Every ``bench_*.py`` in ``bench_dir``, sorted by name."""
    found = []
    for path in sorted(bench_dir.glob("bench_*.py")):
        args, source = quick_mode(path)
        found.append(Benchmark(path.stem, path, args, source))
    return found


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="bench/run_all.py", description=(__doc__ or "").splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help="run only these (bench_scale or bench_scale.py)")
    ap.add_argument("--quick", action="store_true", help="quick mode: a few minutes in all")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and their quick arguments, run none")
    ap.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="stop a benchmark after S seconds and count it as failed (default: none)",
    )
    ap.add_argument("--log-dir", default=None, metavar="DIR", help="also write each benchmark's output to DIR/NAME.txt")
    return ap.parse_args(argv)


def _copy_output(stream: IO[str], log: IO[str]) -> None:
    """Copy a benchmark's output to our stdout and to its log file, line by line."""
    for line in stream:
        sys.stdout.write(line)
        sys.stdout.flush()
        log.write(line)


def _kill_group(proc: subprocess.Popen[str]) -> None:
    """SIGKILL the benchmark's process group (it was started in a session of its own) and reap it."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _run_one(b: Benchmark, args: list[str], timeout: float | None, log_dir: Path | None) -> tuple[int, float]:
    """Run one benchmark from the repository root; stream its output; return (exit code, seconds)."""
    cmd = [sys.executable, str(b.path), *args]
    shown = b.path.relative_to(ROOT) if b.path.is_relative_to(ROOT) else b.path
    print(f"== {b.name}: {shlex.join([str(shown), *args])}", flush=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        log = None if log_dir is None else stack.enter_context(open(log_dir / f"{b.name}.txt", "w", encoding="utf-8"))
        pipe = None if log is None else subprocess.PIPE
        # own process group: a timeout or Ctrl-C ends the benchmark and every process it started
        proc = stack.enter_context(
            subprocess.Popen(
                cmd,
                cwd=ROOT,
                env=env,
                stdout=pipe,
                stderr=subprocess.STDOUT if log else None,
                text=True,
                start_new_session=True,
            )
        )
        copier = None
        if log is not None and proc.stdout is not None:
            copier = threading.Thread(target=_copy_output, args=(proc.stdout, log), daemon=True)
            copier.start()
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            print(f"== {b.name}: stopped after {timeout:g} s (--timeout)", flush=True)
            code = -1
        except KeyboardInterrupt:
            _kill_group(proc)
            raise
        if copier is not None:
            copier.join()
    return code, time.perf_counter() - t0


def main(argv: list[str] | None = None, bench_dir: Path = BENCH) -> int:
    """Run the benchmarks in ``bench_dir``; return 0 when every one that ran exited 0."""
    ns = _parse(argv)
    found = {b.name: b for b in discover(bench_dir)}
    wanted = [n.removesuffix(".py") for n in ns.names] or sorted(set(found) | set(EXPECTED))
    log_dir = Path(ns.log_dir) if ns.log_dir else None
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
    rows: list[tuple[str, str, str]] = []
    for name in wanted:
        b = found.get(name)
        if b is None:
            print(f"== {name}: skipped: bench/{name}.py is not in this checkout", flush=True)
            rows.append((name, "missing", ""))
            continue
        if ns.list:
            quick = shlex.join(b.quick_args) if b.quick_args is not None else "(none: skipped with --quick)"
            print(f"{name:24s} quick [{b.quick_source}]: {quick}")
            continue
        if ns.quick and b.quick_args is None:
            print(
                f"== {name}: skipped in --quick: it declares no QUICK_ARGS and does not handle --quick "
                "(bench/README.md)",
                flush=True,
            )
            rows.append((name, "skipped", ""))
            continue
        code, secs = _run_one(b, list(b.quick_args or ()) if ns.quick else [], ns.timeout, log_dir)
        rows.append((name, "ok" if code == 0 else f"FAILED (exit {code})", f"{secs:.1f} s"))
    if ns.list:
        return 0
    print("\n== summary" + (" (--quick)" if ns.quick else ""))
    for name, status, took in rows:
        print(f"{name:24s} {status:18s} {took}")
    failed = [r[0] for r in rows if r[1].startswith("FAILED")]
    if failed:
        print(f"run_all: {len(failed)} failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
