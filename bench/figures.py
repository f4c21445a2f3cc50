"""The README's pictures, regenerated from seeded inputs: ``make figures`` (this script).

    .venv/bin/python bench/figures.py [--out docs/figures] [--only NAME[,NAME...]] [--bench-runs 30 --bench-iters 1000]

Writes into ``--out`` (each file atomically):

``demo_tracking.png``   ``woodctl demo --out DIR`` (GoldS-PSO sync, seed 1, 2 ms): its tracking.png
``demo_stop.png``       ``woodctl demo --inject sigint:at=3.0 --out DIR``: the controlled stop after SIGINT
``fig12_joints.png``    the paper's Figure 12: joint curves of its final times 2.3189, 2.9540, 2.6047 s
``fig13_path.png``      the paper's Figure 13: the end-effector path of the same plan via forward kinematics
``convergence.png``     ``woodctl bench`` (the paper's Table 3 settings by default): Figure 9's convergence
``limits_compare.png``  v and a over time, relative to the limits: 3-5-3 GoldS-PSO sync, jerk-limited at
                        j_max = 2 a_max and 10 a_max, TOPP-RA (bench/toppra_ref.py), on the paper's task

The demo streams in real time and runs once per figure; a run that ends
otherwise than expected fails with its faults named (never repeated).  Exit 0
when every figure was written.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from woodctl.base.outputs import write_bytes  # noqa: E402
from woodctl.planner import plan  # noqa: E402
from woodctl.task import load_task  # noqa: E402

PAPER_TIMES = (2.3189, 2.9540, 2.6047)
SAMPLES = 1500


def _woodctl(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the installed command line (the same interpreter's environment) and capture its output."""
    cmd = [sys.executable, "-m", "woodctl.cli", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)


def demo_figure(out: Path, name: str, inject: tuple[str, ...], want_exit: int) -> None:
    """Run ``woodctl demo --out DIR`` once (with the injections) and keep its tracking.png as ``out/name``.

    A run that ends otherwise than ``want_exit`` (a host stall the demo does not ride through, see
    docs/results.md section 4) fails the figure with its faults named: it is never run again.
    """
    with tempfile.TemporaryDirectory(prefix="woodctl-fig-") as tmp:
        args = ["demo", "--out", tmp, *[x for spec in inject for x in ("--inject", spec)]]
        proc = _woodctl(*args)
        report = json.loads((Path(tmp) / "report.json").read_text()) if (Path(tmp) / "report.json").exists() else {}
        faults = ", ".join(f"{f['kind']} (node {f['node']})" for f in report.get("faults", [])) or "none"
        print(
            f"{name}: woodctl {' '.join(args[:1] + args[3:])}: exit {proc.returncode}, "
            f"{report.get('exit_reason')}, faults: {faults}"
        )
        png = Path(tmp) / "tracking.png"
        if proc.returncode == want_exit and png.exists():
            write_bytes(out / name, png.read_bytes(), "--out")
            return
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"figures: {name}: woodctl demo exited {proc.returncode}, not {want_exit} (faults: {faults})")


def paper_figures(out: Path) -> None:
    """The paper's Figures 12 and 13 for its final segment times."""
    from woodctl import plot

    task = load_task(ROOT / "examples" / "paper.toml")
    p = plan(task, method="fixed", times=PAPER_TIMES)
    fig = plot.plot_plan(
        p,
        title=f"paper's final times {', '.join(map(str, PAPER_TIMES))} s: "
        f"{p.total_time:.4f} s (Figure 12); dotted: ±limits",
    )
    fig.set_size_inches(7.5, 8.0)
    plot.save_figure(fig, out / "fig12_joints.png", dpi=90)
    fig = plot.plot_cartesian(
        p, task, title=f"end-effector path A→D via forward kinematics, {p.total_time:.4f} s (Figure 13)"
    )
    plot.save_figure(fig, out / "fig13_path.png", dpi=90)
    print(f"fig12_joints.png, fig13_path.png: fixed times {PAPER_TIMES}, total {p.total_time:.4f} s")


def convergence_figure(out: Path, runs: int, iters: int) -> None:
    """``woodctl bench`` and its convergence.png (the paper's Figure 9)."""
    with tempfile.TemporaryDirectory(prefix="woodctl-fig-") as tmp:
        args = ["bench", "--runs", str(runs), "--iters", str(iters), "--workers", "2", "--out", tmp]
        proc = _woodctl(*args)
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
            raise SystemExit(f"figures: convergence.png: woodctl {' '.join(args[:-2])} exited {proc.returncode}")
        write_bytes(out / "convergence.png", (Path(tmp) / "convergence.png").read_bytes(), "--out")
    print(f"convergence.png: woodctl bench --runs {runs} --iters {iters} (particles 30, dim 30, seed 1)")


def compare_figure(out: Path) -> None:
    """3-5-3, jerk-limited (2 a_max, 10 a_max) and TOPP-RA on the paper's task, relative to the limits."""
    from toppra_ref import toppra_plan

    from woodctl import plot

    task = load_task(ROOT / "examples" / "paper.toml")
    series: list[dict[str, Any]] = []
    runs: tuple[tuple[str, dict[str, Any]], ...] = (
        ("3-5-3 GoldS-PSO sync", {"method": "goldspso", "mode": "sync", "seed": 1}),
        ("jerk, j_max = 2 a_max", {"method": "jerk", "jerk_scale": 2.0}),
        ("jerk, j_max = 10 a_max", {"method": "jerk", "jerk_scale": 10.0}),
    )
    for label, kw in runs:
        p = plan(task, **kw)
        t = np.linspace(0.0, p.total_time, SAMPLES)
        _, v, a = p.sample(t)
        note = "exact: " + ("feasible" if p.verify(task).feasible else "VIOLATES LIMITS")
        series.append({"label": label, "t": t, "v": v, "a": a, "note": note})
    duration, _, extra = toppra_plan(task)
    t = np.linspace(0.0, duration, SAMPLES)
    traj = extra["trajectory"]
    series.append(
        {"label": "TOPP-RA", "t": t, "v": traj(t, 1), "a": traj(t, 2), "note": "cubic-spline path, no jerk limit"}
    )
    fig = plot.plot_limits_comparison(series, [j.name for j in task.joints], task.v_max, task.a_max)
    plot.save_figure(fig, out / "limits_compare.png", dpi=90)
    print("limits_compare.png: " + ", ".join(f"{s['label']} {s['t'][-1]:.3f} s" for s in series))


def main(argv: list[str] | None = None) -> int:
    """Write the figures; exit 0."""
    ap = argparse.ArgumentParser(prog="bench/figures.py", description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="folder (default docs/figures)")
    ap.add_argument("--only", default=None, help="comma-separated subset: demo,stop,paper,convergence,compare")
    ap.add_argument("--bench-runs", type=int, default=30, help="woodctl bench --runs (default 30, the paper's)")
    ap.add_argument("--bench-iters", type=int, default=1000, help="woodctl bench --iters (default 1000)")
    ns = ap.parse_args(argv)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs: dict[str, Callable[[], None]] = {
        "demo": lambda: demo_figure(out, "demo_tracking.png", (), 0),
        "stop": lambda: demo_figure(out, "demo_stop.png", ("sigint:at=3.0",), 130),
        "paper": lambda: paper_figures(out),
        "convergence": lambda: convergence_figure(out, ns.bench_runs, ns.bench_iters),
        "compare": lambda: compare_figure(out),
    }
    only = list(jobs) if ns.only is None else [x.strip() for x in ns.only.split(",") if x.strip()]
    unknown = [x for x in only if x not in jobs]
    if unknown:
        ap.error(f"--only: unknown {', '.join(unknown)} (choose from {', '.join(jobs)})")
    for name in only:
        jobs[name]()
    for f in sorted(out.glob("*.png")):
        print(f"  {f.relative_to(ROOT) if f.is_relative_to(ROOT) else f}: {f.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
