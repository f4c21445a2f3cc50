"""How the jerk-limited planner scales with the number of path points, against TOPP-RA (a script, not a test).

Random tasks with a fixed seed: the paper's robot and limits, N path points drawn uniformly inside
its ranges (X in [0.1, 0.9] m, Z in [0.1, 1.4] m, A and B in [-1.4, 1.4] rad; any such points are
reachable in range: a rest-to-rest quintic between two in-range points stays between them).  Per N,
interleaved: TOPP-RA (grid of 333 points per segment, see ``toppra_ref.py``), the jerk planner with
``j_max = 2 a_max`` and ``10 a_max`` (default windowed strategy, K = 20), and with ``--global-max-n``
the global NLP as reference.  Every case runs in a fresh process, so its peak RSS is its own; the
times are measured inside it (the jerk time includes the NLP construction and the warm start).
Prints solve time, ratio to TOPP-RA, motion time, peak RSS, exact peak ratios (v, a, j, range) and
the IPOPT iterations per window, fits the growth exponent over N = 8..256, writes the table to
``--out`` and the log-log figure to ``--figure``.

    .venv/bin/python bench/bench_scale.py [--quick] [--ns 4,8,...] [--seed 1] [--global-max-n 16]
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

LO = np.array([0.1, 0.1, -1.4, -1.4])
HI = np.array([0.9, 1.4, 1.4, 1.4])
NS_FULL = (4, 8, 16, 32, 64, 128, 256)
NS_QUICK = (4, 8, 16, 32)
CASES = ("toppra", "jerk2", "jerk10")


def random_task(n: int, seed: int):
    """The paper's task with ``n`` random path points inside its ranges (seed and n fix the points)."""
    import dataclasses

    from woodctl.task import load_task

    task = load_task(ROOT / "examples" / "paper.toml")
    rng = np.random.default_rng([seed, n])
    return dataclasses.replace(task, waypoints=LO + rng.random((n, 4)) * (HI - LO))


def run_case(n: int, seed: int, case: str, K: int) -> dict:
    """One case in this process: returns times, motion time, exact ratios, iterations, peak RSS."""
    task = random_task(n, seed)
    out: dict = {"n": n, "case": case}
    if case == "toppra":
        from toppra_ref import toppra_plan

        toppra_plan(random_task(4, seed), gridpoints=101)               # imports and first-call costs
        dur, solve, extra = toppra_plan(task, gridpoints=333 * (n - 1) + 1)
        out.update(seconds=solve, motion=dur)
    else:
        from woodctl.planner import plan_jerk

        scale = 2.0 if case.startswith("jerk2") else 10.0
        strategy = "global" if case.endswith("global") else None
        kw = {} if strategy is None else {"strategy": strategy}
        import woodctl.reference.jerk as jm

        t0 = time.perf_counter()
        t = task.with_jerk_scale(scale)
        sol = jm.solve_jerk(t, K=K, **kw)
        sec = time.perf_counter() - t0
        from woodctl.spline import PiecewisePolynomial
        from woodctl.trajectory import Plan, limits_of

        p = Plan(PiecewisePolynomial(sol.breaks, sol.coeffs), limits_of(t.joints), t.waypoints.copy(),
                 sol.waypoint_times, method="jerk", mode="sync", info=sol.info)
        rep = p.verify(t)
        lo, hi = np.array([j.range for j in t.joints]).T
        out.update(seconds=sec, motion=p.total_time, feasible=bool(rep.feasible),
                   ratios=np.max(rep.ratios, axis=0).tolist(),
                   range_margin=float(np.min(np.minimum(rep.position[:, 0] - lo, hi - rep.position[:, 1]))),
                   iterations=sol.info["window_iterations"], setup=sol.info["setup_seconds"])
    out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def spawn(n: int, seed: int, case: str, K: int, timeout: float) -> dict:
    cmd = [sys.executable, __file__, "--case", case, "--n", str(n), "--seed", str(seed), "--k", str(K)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"n": n, "case": case, "error": f"timeout {timeout:g} s"}
    if r.returncode != 0:
        return {"n": n, "case": case, "error": (r.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(r.stdout.strip().splitlines()[-1])


def fit_exponent(ns, ts) -> float:
    m = [(n, t) for n, t in zip(ns, ts) if n >= 8 and t and np.isfinite(t)]
    if len(m) < 2:
        return float("nan")
    x, y = np.log([a for a, _ in m]), np.log([b for _, b in m])
    return float(np.polyfit(x, y, 1)[0])


def table(rows: dict, ns, cases, out) -> None:
    out("| N | case | time (s) | / TOPP-RA | motion (s) | peak RSS (MB) | max v, a, j ratio | range margin | "
        "IPOPT iterations per window (median, max) |")
    out("|---|---|---|---|---|---|---|---|---|")
    for n in ns:
        tp = rows.get((n, "toppra"), {}).get("seconds")
        for c in cases:
            r = rows.get((n, c))
            if r is None:
                continue
            if "error" in r:
                out(f"| {n} | {c} | {r['error']} | | | | | | |")
                continue
            ratio = f"{r['seconds'] / tp:.2f}" if tp and c != "toppra" else ""
            rat = ", ".join(f"{x:.6f}" for x in r.get("ratios", [])) if "ratios" in r else ""
            it = r.get("iterations")
            its = f"{int(np.median(it))}, {max(it)} ({len(it)} windows)" if it else ""
            rm = f"{r['range_margin']:.3g}" if "range_margin" in r else ""
            feas = "" if r.get("feasible", True) else " **infeasible**"
            out(f"| {n} | {c} | {r['seconds']:.3f} | {ratio} | {r['motion']:.4f}{feas} | {r['rss_mb']:.0f} | {rat} | "
                f"{rm} | {its} |")


def figure(rows: dict, ns, cases, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from woodctl._io import atomic_output

    fig, ax = plt.subplots(figsize=(6, 4))
    for c in cases:
        pts = [(n, rows[(n, c)]["seconds"]) for n in ns if "seconds" in rows.get((n, c), {})]
        if pts:
            ax.loglog(*zip(*pts), "o-", label=c)
    ax.set_xlabel("path points N")
    ax.set_ylabel("solve time (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("jerk planner (K = 20) against TOPP-RA, random tasks")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(str(path), "--figure", binary=True) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 4..32, no global reference beyond 8 (a few minutes)")
    ap.add_argument("--ns", default=None, help="comma-separated N (default 4..256, quick 4..32)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--global-max-n", type=int, default=None, help="also the global NLP up to this N")
    ap.add_argument("--timeout", type=float, default=900.0, help="per case, s")
    ap.add_argument("--out", default=str(ROOT / "bench-out" / "results_scale.md"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "jerk_scale.png"))
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ns_ = ap.parse_args(argv)
    if ns_.case:
        print(json.dumps(run_case(ns_.n, ns_.seed, ns_.case, ns_.k)))
        return 0
    ns = tuple(int(x) for x in ns_.ns.split(",")) if ns_.ns else (NS_QUICK if ns_.quick else NS_FULL)
    gmax = ns_.global_max_n if ns_.global_max_n is not None else (8 if ns_.quick else 16)
    cases = CASES + ("jerk2-global", "jerk10-global")
    rows: dict = {}
    for n in ns:
        for c in cases:
            if c.endswith("global") and n > gmax:
                continue
            rows[(n, c)] = r = spawn(n, ns_.seed, c, ns_.k, ns_.timeout)
            print(json.dumps(r), flush=True)
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s)
        lines.append(s)

    args = list(argv if argv is not None else sys.argv[1:])
    out(f"Command: `.venv/bin/python bench/bench_scale.py{''.join(' ' + a for a in args)}` (seed {ns_.seed}, "
        f"K = {ns_.k})")
    out()
    table(rows, ns, cases, out)
    out()
    for c in cases:
        ts = [rows.get((n, c), {}).get("seconds") for n in ns]
        out(f"- growth exponent of {c} over N = 8..{max(ns)}: {fit_exponent(ns, ts):.2f}")
    for c in ("jerk2", "jerk10"):
        d = [(n, rows[(n, c)]["motion"] / rows[(n, c + "-global")]["motion"] - 1) for n in ns
             if "motion" in rows.get((n, c), {}) and "motion" in rows.get((n, c + "-global"), {})]
        if d:
            out(f"- {c} motion time against the global NLP: " + ", ".join(f"N={n}: {100 * x:+.3f} %" for n, x in d))
    Path(ns_.out).parent.mkdir(parents=True, exist_ok=True)
    Path(ns_.out).write_text("\n".join(lines) + "\n")
    figure(rows, ns, cases, Path(ns_.figure))
    print(f"wrote {ns_.out} and {ns_.figure}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
