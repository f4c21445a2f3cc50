"""How the jerk-limited planner scales with the number of path points, against TOPP-RA (a script, not a test).

Random tasks with a fixed seed: the paper's robot and limits, N path points drawn uniformly inside
its ranges (X in [0.1, 0.9] m, Z in [0.1, 1.4] m, A and B in [-1.4, 1.4] rad).  Per N, interleaved,
every case in a fresh process (its peak RSS is its own): TOPP-RA (333 grid points per segment,
``toppra_ref.py``; its ``compute_trajectory`` time after a warm-up call), the jerk planner's default
(Ruckig strategy) with ``j_max = 2 a_max`` and ``10 a_max`` (the whole ``solve_jerk`` call after the
imports: NLP construction, search, exact conversion and checks), and the reference: the windowed
NLP at K = 20 (the first round's planner; equal to the global NLP up to 8 points), given up after
``--ref-timeout`` s.  Prints solve time, ratio to TOPP-RA, motion time, its ratio to the
reference, peak RSS, exact peak ratios (v, a, j) and range margin, the NLP iterations per window
and the Ruckig calls per path point; fits the growth exponent over N = 8..256.  ``--rows`` keeps
every case as a JSON line (append), ``--render`` makes the table and the log-log figure from such
files, so a long series can run in chunks.  ``--repeats R`` runs every case but the reference R times,
in rounds (TOPP-RA, jerk2, jerk10, then again), and reports the median time with its spread.

    .venv/bin/python bench/bench_scale.py [--quick] [--ns 4,8,...] [--seed 1] [--repeats R] [--rows F] [--render F ...]
    .venv/bin/python bench/bench_scale.py --paper 21      # the paper's task, interleaved with TOPP-RA
    .venv/bin/python bench/bench_scale.py --interrupt 10  # SIGINT to exit, 256 points
    .venv/bin/python bench/bench_scale.py --threads 4     # IPOPT with 1 and 2 threads, 128 points
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

#: Arguments for ``bench/run_all.py --quick`` (N = 4..16, reference up to 8 points; under bench-out/quick/).
QUICK_ARGS = "--quick"

LO = np.array([0.1, 0.1, -1.4, -1.4])
HI = np.array([0.9, 1.4, 1.4, 1.4])
NS_FULL = (4, 8, 16, 32, 64, 128, 256)
NS_QUICK = (4, 8, 16)
CASES = ("toppra", "jerk2", "jerk10", "jerk2-ref", "jerk10-ref")


def random_task(n: int, seed: int):
    """The paper's task with ``n`` random path points inside its ranges (seed and n fix the points)."""
    import dataclasses

    from woodctl.task import load_task

    task = load_task(ROOT / "examples" / "paper.toml")
    rng = np.random.default_rng([seed, n])
    return dataclasses.replace(task, waypoints=LO + rng.random((n, 4)) * (HI - LO))


def run_case(n: int, seed: int, case: str, K: int) -> dict:
    """One case in this process: returns times, motion time, exact ratios, counts, peak RSS."""
    task = random_task(n, seed)
    out: dict = {"n": n, "case": case, "seed": seed}
    if case == "toppra":
        from toppra_ref import toppra_plan

        toppra_plan(random_task(4, seed), gridpoints=101)  # imports and first-call costs
        dur, solve, _ = toppra_plan(task, gridpoints=333 * (n - 1) + 1)
        out.update(seconds=solve, motion=dur)
    else:
        import casadi  # noqa: F401  (imports are not the planner's time)
        import ruckig  # noqa: F401
        import scipy.interpolate  # noqa: F401

        from woodctl.planner import plan_jerk

        t = task.with_jerk_scale(2.0 if case.startswith("jerk2") else 10.0)
        t0, c0 = time.perf_counter(), time.process_time()
        p = plan_jerk(t, K=K, strategy="window" if case.endswith("ref") else None)
        sec, cpu = time.perf_counter() - t0, time.process_time() - c0
        rep = p.verify(t)
        lo, hi = np.array([j.range for j in t.joints]).T
        out.update(
            seconds=sec,
            cpu_seconds=cpu,
            motion=p.total_time,
            feasible=bool(rep.feasible),
            ratios=np.max(rep.ratios, axis=0).tolist(),
            range_margin=float(np.min(np.minimum(rep.position[:, 0] - lo, hi - rep.position[:, 1]))),
            iterations=p.info["window_iterations"],
            setup=p.info["setup_seconds"],
            calls_per_point=p.info.get("calls_per_point"),
            repairs=len(p.info.get("repairs", [])),
            start=p.info.get("warm_start"),
        )
    out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def paper(repeats: int, out) -> None:
    """The paper's task: TOPP-RA (1001 grid points) and the default jerk planner (2 a_max, 10 a_max),
    interleaved in this process; the first jerk call (NLP construction included) and the medians."""
    from toppra_ref import toppra_plan

    import woodctl.reference.jerk as jm
    from woodctl.task import load_task

    task = load_task(ROOT / "examples" / "paper.toml")
    tasks = {js: task.with_jerk_scale(js) for js in (2.0, 10.0)}
    toppra_plan(task, gridpoints=101)
    t0 = time.perf_counter()
    first = {js: jm.solve_jerk(t) for js, t in tasks.items()}
    cold = time.perf_counter() - t0
    times: dict = {"toppra": [], 2.0: [], 10.0: []}
    for _ in range(repeats):
        times["toppra"].append(toppra_plan(task, gridpoints=1001)[1])
        for js, t in tasks.items():
            t1 = time.perf_counter()
            sol = jm.solve_jerk(t)
            times[js].append(time.perf_counter() - t1)
    tp = float(np.median(times["toppra"]))
    out(f"Paper task, {repeats} interleaved repeats (medians): TOPP-RA {1e3 * tp:.1f} ms")
    out()
    out("| j_max | motion (s) | solve, median (ms) | / TOPP-RA | segment times (s) | start |")
    out("|---|---|---|---|---|---|")
    for js, sol in first.items():
        med = float(np.median(times[js]))
        out(
            f"| {js:g} a_max | {sol.waypoint_times[-1]:.4f} | {1e3 * med:.1f} | {med / tp:.2f} | "
            f"{', '.join(f'{x:.4f}' for x in np.diff(sol.waypoint_times))} | {sol.info['warm_start']} |"
        )
    out()
    out(f"First calls of this process (both limits, the NLP structure built once): {1e3 * cold:.0f} ms.")


def interrupt(repeats: int, n: int, seed: int, out) -> None:
    """Stop latency: ``woodctl plan --method jerk`` on ``n`` random points, SIGINT at 0.1-2 s after its first
    progress line (WOODCTL_PROGRESS_AFTER=0); the time from the signal to the process's exit (130)."""
    import os
    import re
    import signal
    import tempfile

    rows = ",\n  ".join("[" + ", ".join(f"{x:.9f}" for x in r) + "]" for r in random_task(n, seed).waypoints)
    src = (ROOT / "examples" / "paper.toml").read_text()
    src = re.sub(r"waypoints = \[.*?\n\]\n", lambda m: "waypoints = [\n  " + rows + "]\n", src, flags=re.S)
    lat, codes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "task.toml"
        path.write_text(src)
        cmd = [sys.executable, "-m", "woodctl.cli", "plan", str(path), "--method", "jerk", "--jerk-scale", "2"]
        cmd += ["--out", str(Path(tmp) / "plan.json")]
        env = dict(os.environ, WOODCTL_PROGRESS_AFTER="0")
        for k in range(repeats):
            p = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env, cwd=ROOT)
            assert p.stderr is not None
            p.stderr.readline()
            time.sleep(0.1 + 1.9 * k / max(1, repeats - 1))
            t0 = time.perf_counter()
            p.send_signal(signal.SIGINT)
            p.communicate(timeout=60)
            lat.append(time.perf_counter() - t0)
            codes.append(p.returncode)
    out(
        f"Interrupt, {n} points, {repeats} runs: exit codes {sorted(set(codes))}, signal to exit "
        f"median {1e3 * float(np.median(lat)):.0f} ms, max {1e3 * max(lat):.0f} ms"
    )


def threads(repeats: int, n: int, seed: int, out) -> None:
    """IPOPT threads: the default (2 a_max) on ``n`` random points in fresh processes with
    ``OMP_NUM_THREADS`` 1 and 2, interleaved; median wall and CPU time of each."""
    runs: dict = {"1": [], "2": []}
    for _ in range(repeats):
        for th in runs:
            r = spawn(n, seed, "jerk2", 20, 600.0, {"OMP_NUM_THREADS": th})
            if "error" in r:
                raise SystemExit(f"bench_scale: --threads: {r['error']}")
            runs[th].append((r["seconds"], r["cpu_seconds"]))
    for th, v in runs.items():
        w, c = np.median(np.asarray(v), axis=0)
        out(f"OMP_NUM_THREADS={th}, {n} points, {repeats} runs: wall median {w:.3f} s, CPU median {c:.3f} s")


def spawn(n: int, seed: int, case: str, K: int, timeout: float, env: dict | None = None) -> dict:
    import os

    cmd = [sys.executable, __file__, "--case", case, "--n", str(n), "--seed", str(seed), "--k", str(K)]
    try:
        r = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=dict(os.environ, **(env or {}))
        )
    except subprocess.TimeoutExpired:
        return {"n": n, "case": case, "seed": seed, "error": f"not finished within {timeout:g} s"}
    if r.returncode != 0:
        return {"n": n, "case": case, "seed": seed, "error": (r.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(r.stdout.strip().splitlines()[-1])


def merge(runs: list) -> dict:
    """Runs (dicts) grouped by (N, case): the first run's fields, ``seconds`` the median over the runs
    (``runs_seconds`` all of them), ``rss_mb`` the largest; a case with a failed run keeps the error."""
    groups: dict = {}
    for r in runs:
        groups.setdefault((r["n"], r["case"]), []).append(r)
    rows = {}
    for key, rs in groups.items():
        bad = [r for r in rs if "error" in r]
        if bad:
            rows[key] = bad[0]
            continue
        r = dict(rs[0])
        r["runs_seconds"] = [x["seconds"] for x in rs]
        r["seconds"] = float(np.median(r["runs_seconds"]))
        r["rss_mb"] = max(x["rss_mb"] for x in rs)
        if any(x["motion"] != r["motion"] for x in rs):
            r["error"] = "motion differs between runs: " + ", ".join(f"{x['motion']:.6f}" for x in rs)
        rows[key] = r
    return rows


def fit_exponent(ns, ts) -> float:
    m = [(n, t) for n, t in zip(ns, ts, strict=True) if n >= 8 and t and np.isfinite(t)]
    if len(m) < 2:
        return float("nan")
    x, y = np.log([a for a, _ in m]), np.log([b for _, b in m])
    return float(np.polyfit(x, y, 1)[0])


def table(rows: dict, ns, out) -> None:
    out(
        "| N | case | time (s) | / TOPP-RA | motion (s) | / reference | peak RSS (MB) | max v, a, j ratio | "
        "range margin | NLP iterations per window (median, max) | Ruckig calls per point |"
    )
    out("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in ns:
        tp = rows.get((n, "toppra"), {}).get("seconds")
        for c in CASES:
            r = rows.get((n, c))
            if r is None:
                continue
            if "error" in r:
                out(f"| {n} | {c} | {r['error']} | | | | | | | | |")
                continue
            ratio = f"{r['seconds'] / tp:.2f}" if tp and c != "toppra" else ""
            ref = rows.get((n, c.split("-")[0] + "-ref"), {}).get("motion")
            vs = f"{r['motion'] / ref:.5f}" if ref and c in ("jerk2", "jerk10") else ""
            rat = ", ".join(f"{x:.9f}" for x in r["ratios"]) if "ratios" in r else ""
            it = r.get("iterations")
            its = f"{int(np.median(it))}, {max(it)} ({len(it)} windows)" if it else ""
            rm = f"{r['range_margin']:.3g}" if "range_margin" in r else ""
            cpp = f"{r['calls_per_point']:.0f}" if r.get("calls_per_point") else ""
            feas = "" if r.get("feasible", True) else " **infeasible**"
            runs = r.get("runs_seconds", [])
            spread = f" ({min(runs):.3f}-{max(runs):.3f}, {len(runs)} runs)" if len(runs) > 1 else ""
            out(
                f"| {n} | {c} | {r['seconds']:.3f}{spread} | {ratio} | {r['motion']:.4f}{feas} | {vs} | "
                f"{r['rss_mb']:.0f} | {rat} | {rm} | {its} | {cpp} |"
            )


def figure(rows: dict, ns, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    labels = {
        "toppra": "TOPP-RA",
        "jerk2": "jerk 2 a_max (Ruckig strategy)",
        "jerk10": "jerk 10 a_max (Ruckig)",
        "jerk2-ref": "jerk 2 a_max, NLP K=20 windows",
        "jerk10-ref": "jerk 10 a_max, NLP K=20 windows",
    }
    for c in CASES:
        pts = [(n, rows[(n, c)]["seconds"]) for n in ns if "seconds" in rows.get((n, c), {})]
        if pts:
            ax.loglog(*zip(*pts, strict=True), "o-" if "ref" not in c else "s--", label=labels[c])
    tp = [(n, 3 * rows[(n, "toppra")]["seconds"]) for n in ns if "seconds" in rows.get((n, "toppra"), {})]
    if tp:
        ax.loglog(*zip(*tp, strict=True), ":", color="gray", label="3 x TOPP-RA")
    ax.set_xlabel("path points N")
    ax.set_ylabel("solve time (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("jerk-limited planner against TOPP-RA, random tasks")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)


def render(rows: dict, command: str, seed: int, out_path: Path, fig_path: Path | None) -> None:
    ns = sorted({n for n, _ in rows})
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s)
        lines.append(s)

    out(f"Command: `{command}` (seed {seed})")
    out()
    table(rows, ns, out)
    out()
    for c in CASES:
        ts = [rows.get((n, c), {}).get("seconds") for n in ns]
        out(f"- growth exponent of {c} over N = 8..{max(ns)}: {fit_exponent(ns, ts):.2f}")
    for c in ("jerk2", "jerk10"):
        tp = [
            (n, rows[(n, c)]["seconds"] / rows[(n, "toppra")]["seconds"])
            for n in ns
            if "seconds" in rows.get((n, c), {}) and "seconds" in rows.get((n, "toppra"), {})
        ]
        if tp:
            out(f"- {c} / TOPP-RA: " + ", ".join(f"N={n}: {x:.2f}" for n, x in tp))
        d = [
            (n, rows[(n, c)]["motion"] / rows[(n, c + "-ref")]["motion"] - 1)
            for n in ns
            if "motion" in rows.get((n, c), {}) and "motion" in rows.get((n, c + "-ref"), {})
        ]
        if d:
            out(f"- {c} motion time against the reference: " + ", ".join(f"N={n}: {100 * x:+.3f} %" for n, x in d))
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text("\n".join(lines) + "\n")
    if fig_path is not None:
        figure(rows, ns, fig_path)
    print(f"wrote {out_path}" + (f" and {fig_path}" if fig_path else ""), file=sys.stderr)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 4, 8, 16; reference up to 8 (under bench-out/quick/)")
    ap.add_argument("--ns", default=None, help="comma-separated N (default 4..256)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--k", type=int, default=20, help="K of the reference (and passed to the default)")
    ap.add_argument("--ref-max-n", type=int, default=None, help="reference only up to this N (default all; quick 8)")
    ap.add_argument("--ref-timeout", type=float, default=600.0, help="reference case given up after this, s")
    ap.add_argument("--timeout", type=float, default=600.0, help="other cases, s")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated subset of " + ", ".join(CASES))
    ap.add_argument("--repeats", type=int, default=1, help="rounds per N (interleaved; the reference runs once)")
    ap.add_argument("--rows", default=None, help="append every case to this JSON-lines file")
    ap.add_argument("--render", nargs="*", default=None, help="only make the table and figure from these rows files")
    ap.add_argument("--out", default=None, help="table (default bench-out/results_scale.md, quick: bench-out/quick/)")
    ap.add_argument("--figure", default=None, help="figure (default docs/figures/jerk_scale.png; quick: none)")
    ap.add_argument("--paper", type=int, default=None, metavar="R", help="only the paper task, R interleaved repeats")
    ap.add_argument("--interrupt", type=int, default=None, metavar="R", help="only the stop latency, R runs (N=256)")
    ap.add_argument("--threads", type=int, default=None, metavar="R", help="only IPOPT threads 1 vs 2, R runs (N=128)")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.case:
        print(json.dumps(run_case(a.n, a.seed, a.case, a.k)))
        return 0
    if a.paper is not None:
        paper(a.paper, print)
        return 0
    if a.interrupt is not None:
        interrupt(a.interrupt, 256, a.seed, print)
        return 0
    if a.threads is not None:
        threads(a.threads, 128, a.seed, print)
        return 0
    base = ROOT / "bench-out" / ("quick" if a.quick else "")
    out_path = Path(a.out) if a.out else base / "results_scale.md"
    fig_path = Path(a.figure) if a.figure else (None if a.quick else ROOT / "docs" / "figures" / "jerk_scale.png")
    command = ".venv/bin/python bench/bench_scale.py" + "".join(" " + x for x in (argv or sys.argv[1:]))
    runs: list = []
    if a.render is not None:
        for f in a.render:
            runs += [json.loads(line) for line in Path(f).read_text().splitlines() if line.strip()]
        render(merge(runs), command, a.seed, out_path, fig_path)
        return 0
    ns = tuple(int(x) for x in a.ns.split(",")) if a.ns else (NS_QUICK if a.quick else NS_FULL)
    ref_max = a.ref_max_n if a.ref_max_n is not None else (8 if a.quick else max(ns))
    for n in ns:
        for rep in range(max(1, a.repeats)):
            for c in (c for c in CASES if c in a.cases.split(",")):
                if c.endswith("ref") and (n > ref_max or rep > 0):
                    continue
                r = spawn(n, a.seed, c, a.k, a.ref_timeout if c.endswith("ref") else a.timeout)
                runs.append(r)
                print(json.dumps(r), flush=True)
                if a.rows:
                    with open(a.rows, "a") as f:
                        f.write(json.dumps(r) + "\n")
    render(merge(runs), command, a.seed, out_path, fig_path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
