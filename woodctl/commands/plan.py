"""``woodctl plan TASK``: plan a trajectory, print a table, write the plan file."""

from __future__ import annotations

import argparse
import sys

from ..base.methods import CONSTRAINTS, COORDS, METHODS, MODES
from ..base.numbers import number_type
from ..task import DEFAULT_PATIENCE, MAX_ITERATIONS, MAX_PARTICLES
from ._common import bounded_int, nonneg_int, parse_floats, positive_int, table

#: Range of ``--jerk-scale`` (j_max = S x a_max), 1/s (docs/inputs.md).
JERK_SCALE_MIN, JERK_SCALE_MAX = 1e-3, 1e4


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the flags of ``woodctl plan``."""
    p.add_argument("task", metavar="TASK", help="task file (TOML)")
    p.add_argument("--method", default="goldspso", choices=METHODS, help="planner (default goldspso)")
    p.add_argument(
        "--mode",
        default="sync",
        choices=MODES,
        help="sync: one set of segment times for all joints; per-joint: the paper's way",
    )
    p.add_argument(
        "--constraints",
        default="scale",
        choices=CONSTRAINTS,
        help="swarm constraint handling (default scale: exact time scaling)",
    )
    p.add_argument("--times", metavar="T1,T2,T3", help="segment times for --method fixed, s")
    p.add_argument("--seed", type=nonneg_int("--seed"), default=None, help="swarm seed (default: the task's)")
    p.add_argument(
        "--particles",
        type=bounded_int("--particles", 2, MAX_PARTICLES),
        default=None,
        help=f"swarm population (default: the task's; at most {MAX_PARTICLES})",
    )
    p.add_argument(
        "--iterations",
        type=positive_int("--iterations", MAX_ITERATIONS),
        default=None,
        help=f"most swarm iterations (default: the task's; at most {MAX_ITERATIONS})",
    )
    p.add_argument(
        "--patience",
        type=nonneg_int("--patience"),
        default=None,
        metavar="N",
        help="stop the swarm after N iterations without improvement (default: the task's, "
        f"{DEFAULT_PATIENCE}); 0 runs every iteration (the paper's fixed count)",
    )
    p.add_argument("--no-polish", action="store_true", help="do not refine the swarm's best (faithful runs)")
    p.add_argument(
        "--coords",
        default="centered",
        choices=COORDS,
        help="coordinates of the swarm update (native = the paper's literal form)",
    )
    p.add_argument(
        "--jerk-scale",
        type=number_type("--jerk-scale", JERK_SCALE_MIN, JERK_SCALE_MAX),
        default=None,
        metavar="S",
        help="--method jerk: j_max = S * a_max for every joint (overrides the task's j_max)",
    )
    p.add_argument(
        "--jerk-intervals",
        type=positive_int("--jerk-intervals"),
        default=None,
        metavar="K",
        help="--method jerk: constant-jerk intervals per segment",
    )
    p.add_argument("--out", metavar="PLAN", help="write the plan file (woodctl.plan/1 JSON)")


def run(ns: argparse.Namespace) -> int:
    """Plan; exit 0 when the plan is exactly feasible, 1 when it violates a limit."""
    from ..base.outputs import check_distinct, check_writable
    from ..planner import plan
    from ..task import load_task

    if ns.out is not None:
        check_writable(ns.out, "--out")
        check_distinct({"--out": ns.out}, {"TASK": ns.task})
    task = load_task(ns.task)
    check_distinct({"--out": ns.out}, {"TASK": ns.task, "can.eds": task.can.eds})
    times = parse_floats(ns.times, "--times", 3) if ns.times is not None else None
    import numpy as np

    with np.errstate(all="ignore"):  # degenerate limits overflow inside the search; judged exactly below
        p = plan(
            task,
            method=ns.method,
            mode=ns.mode,
            seed=ns.seed,
            times=times,
            constraints=ns.constraints,
            polish=not ns.no_polish,
            coords=ns.coords,
            particles=ns.particles,
            iterations=ns.iterations,
            jerk_scale=ns.jerk_scale,
            jerk_intervals=ns.jerk_intervals,
            patience=ns.patience,
        )
    rep = p.verify()
    print(f"task {task.source}: method {p.method}, mode {p.mode}")
    if p.per_joint:
        rows = [
            [f"joint {i + 1} ({r.get('name') or p.joints[i].name})", f"{r['total_time']:.4f}"]
            + [f"{x:.4f}" for x in r["segment_times"]]
            for i, r in enumerate(p.per_joint)
        ]
        rows.append(["combined (max per segment)", f"{p.total_time:.4f}"] + [f"{x:.4f}" for x in p.segment_times])
        print(table(rows, ["", "T_total s", "t1 s", "t2 s", "t3 s"]))
    else:
        seg = ", ".join(f"{x:.4f}" for x in p.segment_times)
        print(f"segment times [{seg}] s, total {p.total_time:.4f} s")
    print(peaks_table(rep))
    print(f"feasible (exact, polynomial roots): {'yes' if rep.feasible else 'NO'}")
    for v in rep.violations:
        print(f"  violation: {v}")
    if ns.out is not None:
        p.to_json(ns.out, flag="--out")
        print(f"wrote {ns.out}")
    if not rep.feasible:
        sys.stderr.write(f"woodctl plan: plan violates limits: {rep.violations[0]}\n")
        return 1
    return 0


def peaks_table(rep) -> str:
    """Per-joint exact peaks against limits."""
    rows = []
    for i, j in enumerate(rep.joints):
        pk = rep.peaks[i]
        jl = "-" if j.j_max is None else f"{j.j_max:.4g}"
        rows.append(
            [
                f"{i + 1} {j.name}",
                f"{pk[0]:.5f}",
                f"{j.v_max:.4g}",
                f"{pk[1]:.5f}",
                f"{j.a_max:.4g}",
                f"{pk[2]:.4f}",
                jl,
            ]
        )
    return table(rows, ["joint", "max|v|", "v_max", "max|a|", "a_max", "max|j|", "j_max"])
