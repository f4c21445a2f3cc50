"""``woodctl bench``: the paper's comparative experiment (Table 3, Figure 9).

Every (algorithm, function) pair runs ``--runs`` independent runs advancing
together as one ``(runs, particles, dim)`` array.  Each pair is seeded from
``(seed, algorithm, function)`` alone (``numpy.random.SeedSequence`` with a
spawn key), so the numbers do not depend on ``--workers``, on the order of
the flags, or on which other pairs run.

Writes ``DIR/table3.csv`` (``function,algorithm,mean,best,std`` over the
runs' final best values; std with ddof=1), ``DIR/table3.md`` (the paper's
Table 3 layout, ours beside the paper's in each cell) and
``DIR/convergence.png`` (Figure 9: median over runs of the best-so-far value
per iteration, log scale), with a progress bar on stderr and a summary table
on stdout.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from ..base.methods import COORDS, SWARM_METHODS
from ..base.outputs import check_writable, write_text
from ..errors import UsageError

#: Algorithms in the paper's Table 3 column order; the index seeds each pair.
ALGORITHMS: tuple[str, ...] = ("pso", "cfpso", "spso", "goldsa", "goldspso")
assert sorted(ALGORITHMS) == sorted(SWARM_METHODS)
FUNCTIONS: tuple[str, ...] = ("F1", "F2", "F3", "F4", "F5", "F6", "F7", "F8")
BENCH_TITLES: dict[str, str] = {
    "F1": "sphere",
    "F2": "Schwefel 2.22",
    "F3": "Schwefel 2.21",
    "F4": "step",
    "F5": "quartic + noise",
    "F6": "Ackley",
    "F7": "Griewank",
    "F8": "penalized 2",
}
LABELS: dict[str, str] = {"pso": "PSO", "cfpso": "CFPSO", "spso": "SPSO", "goldsa": "Gold-SA", "goldspso": "GoldS-PSO"}

# The paper's Table 3 (Chen, Zhang & Yi 2023), transcribed from the extracted
# text: (mean, best, std) per (function, algorithm); D = 30, N = 30,
# 1000 iterations, 30 runs.  Two entries look like typesetting slips and are
# kept as printed: F6/PSO std 1.15e1 (mean 3.85, best 3.59; likely 1.15e-1)
# and F8/GoldS-PSO best 1.3947e-77 (the text calls it "slightly lower" than
# Gold-SA's 1.0629e-7; likely 1.3947e-7).
PAPER_TABLE3: dict[tuple[str, str], tuple[float, float, float]] = {
    ("F1", "pso"): (3.73248e1, 2.43271e1, 0.46358e1),
    ("F1", "cfpso"): (0.12322e1, 5.3919e-1, 0.39174e1),
    ("F1", "spso"): (6.4918e-190, 2.5027e-190, 1.4048e-189),
    ("F1", "goldsa"): (0.0, 0.0, 0.0),
    ("F1", "goldspso"): (0.0, 0.0, 0.0),
    ("F2", "pso"): (2.59152e1, 2.31681e1, 0.16301e1),
    ("F2", "cfpso"): (0.31992e1, 0.17982e1, 8.0076e-1),
    ("F2", "spso"): (7.6576e-96, 3.6225e-96, 2.852e-96),
    ("F2", "goldsa"): (1.3191e-259, 0.0, 0.0),
    ("F2", "goldspso"): (0.0, 0.0, 0.0),
    ("F3", "pso"): (0.23978e1, 0.20577e1, 1.2016e-1),
    ("F3", "cfpso"): (9.964e-1, 8.1201e-1, 1.1032e-1),
    ("F3", "spso"): (1.3423e-95, 1.2058e-95, 5.1565e-97),
    ("F3", "goldsa"): (2.4626e-214, 0.0, 0.0),
    ("F3", "goldspso"): (0.0, 0.0, 0.0),
    ("F4", "pso"): (3.58749e1, 2.7984e1, 0.49812e1),
    ("F4", "cfpso"): (0.12009e1, 5.26e-1, 4.6943e-1),
    ("F4", "spso"): (0.53438e1, 0.4776e1, 4.2675e-1),
    ("F4", "goldsa"): (6.3772e-5, 2.7074e-7, 1.6428e-4),
    ("F4", "goldspso"): (3.0695e-5, 2.3277e-7, 3.52212e-5),
    ("F5", "pso"): (1.5867973e3, 1.0118771e3, 3.269182e2),
    ("F5", "cfpso"): (0.75091e1, 0.28872e1, 0.38832e1),
    ("F5", "spso"): (1.3191e-1, 2.3587e-2, 7.6126e-2),
    ("F5", "goldsa"): (4.141e-5, 3.9512e-6, 5.6872e-5),
    ("F5", "goldspso"): (2.9164e-5, 1.0577e-6, 2.3199e-5),
    ("F6", "pso"): (0.38518e1, 0.35918e1, 1.15e1),
    ("F6", "cfpso"): (0.16354e1, 7.1535e-1, 4.6235e-1),
    ("F6", "spso"): (7.8752e-15, 4.4409e-15, 6.4863e-16),
    ("F6", "goldsa"): (8.8818e-16, 8.8818e-16, 0.0),
    ("F6", "goldspso"): (8.8818e-16, 8.8818e-16, 0.0),
    ("F7", "pso"): (8.6704e-1, 7.7332e-1, 4.6326e-2),
    ("F7", "cfpso"): (5.0136e-2, 1.5054e-2, 2.0134e-2),
    ("F7", "spso"): (1.1211e-1, 0.0, 2.6264e-1),
    ("F7", "goldsa"): (0.0, 0.0, 0.0),
    ("F7", "goldspso"): (0.0, 0.0, 0.0),
    ("F8", "pso"): (0.56774e1, 0.30884e1, 8.3954e-1),
    ("F8", "cfpso"): (3.2971e-1, 1.4755e-1, 1.0153e-1),
    ("F8", "spso"): (0.31016e1, 0.26321e1, 3.8235e-1),
    ("F8", "goldsa"): (9.1171e-5, 1.0629e-7, 2.5837e-4),
    ("F8", "goldspso"): (9.823e-5, 1.3947e-77, 1.0078e-4),
}


@dataclass(frozen=True)
class Config:
    runs: int
    iters: int
    particles: int
    dim: int
    algorithms: tuple[str, ...]
    functions: tuple[str, ...]
    workers: int
    seed: int
    coords: str
    out: str


@dataclass(frozen=True)
class PairResult:
    function: str
    algorithm: str
    final: np.ndarray  # (runs,) final best values
    median: np.ndarray  # (iters + 1,) median over runs of the best-so-far value
    seconds: float

    @property
    def stats(self) -> tuple[float, float, float]:
        """(mean, best, std) of the final values; std (ddof=1) is computed on
        values scaled by their largest magnitude, so that results like 1e-197
        do not underflow to a zero spread when squared."""
        return stats(self.final)


def stats(f: np.ndarray) -> tuple[float, float, float]:
    """(mean, min, std with ddof=1; 0 for a single value), underflow-safe."""
    f = np.asarray(f, dtype=float)
    s = float(np.max(np.abs(f))) if f.size else 0.0
    if f.size > 1 and 0.0 < s < math.inf:
        std = s * float(np.std(f / s, ddof=1))
    elif f.size > 1:
        std = float(np.std(f, ddof=1))
    else:
        std = 0.0
    return float(np.mean(f)), float(np.min(f)), std


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl bench`` (values are checked in :func:`run`)."""
    parser.add_argument("--runs", default="30", help="independent runs per pair (default 30)")
    parser.add_argument("--iters", default="1000", help="iterations per run (default 1000)")
    parser.add_argument("--particles", default="30", help="particles per run (default 30)")
    parser.add_argument("--dim", default="30", help="dimensions of F1-F8 (default 30)")
    parser.add_argument(
        "--algorithms", default=",".join(ALGORITHMS), help=f"comma-separated subset of {','.join(ALGORITHMS)}"
    )
    parser.add_argument(
        "--functions", default=",".join(FUNCTIONS), help=f"comma-separated subset of {','.join(FUNCTIONS)}"
    )
    parser.add_argument("--workers", default="1", help="processes to spread the pairs over (default 1)")
    parser.add_argument("--seed", default="1", help="master seed (default 1)")
    parser.add_argument("--coords", default="centered", help="update coordinates: centered or native")
    parser.add_argument("--out", default="bench-out", help="output directory (default bench-out)")


#: Caps of the size flags (docs/inputs.md): runs, iterations, particles, dimension, workers, seed; and the
#: largest swarm state (runs x particles x dim numbers, 8 bytes each: 1.6 GB) one pair may allocate.
BENCH_CAPS = {
    "--runs": 10_000,
    "--iters": 100_000_000,
    "--particles": 100_000,
    "--dim": 10_000,
    "--workers": 256,
    "--seed": 2**63 - 1,
}
MAX_SWARM_NUMBERS = 200_000_000


def _int_flag(flag: str, value: Any, minimum: int) -> int:
    from ..base.numbers import parse_number

    return int(parse_number(str(value), flag, minimum, BENCH_CAPS.get(flag), integer=True))


def _list_flag(flag: str, value: str, known: Sequence[str], upper: bool) -> tuple[str, ...]:
    items = [s.strip() for s in str(value).split(",") if s.strip()]
    if not items:
        raise UsageError(f"{flag} must name at least one of {','.join(known)}, got {value!r}")
    out: list[str] = []
    for s in items:
        name = s.upper() if upper else s.lower()
        if name not in known:
            raise UsageError(f"{flag} {value!r}: unknown name {s!r} (known: {','.join(known)})")
        if name in out:
            raise UsageError(f"{flag} {value!r}: {s!r} given twice")
        out.append(name)
    return tuple(out)


def parse_config(ns: argparse.Namespace) -> Config:
    """Validate the flags; raise :class:`UsageError` naming the flag and value."""
    coords = str(ns.coords).strip().lower()
    if coords not in COORDS:
        raise UsageError(f"--coords must be one of {', '.join(COORDS)}, got {ns.coords!r}")
    out = str(ns.out)
    if not out.strip():
        raise UsageError("--out must be a directory name, got ''")
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out!r} exists and is not a directory")
    cfg = Config(
        runs=_int_flag("--runs", ns.runs, 1),
        iters=_int_flag("--iters", ns.iters, 1),
        particles=_int_flag("--particles", ns.particles, 1),
        dim=_int_flag("--dim", ns.dim, 1),
        algorithms=_list_flag("--algorithms", ns.algorithms, ALGORITHMS, upper=False),
        functions=_list_flag("--functions", ns.functions, FUNCTIONS, upper=True),
        workers=_int_flag("--workers", ns.workers, 1),
        seed=_int_flag("--seed", ns.seed, 0),
        coords=coords,
        out=out,
    )
    size = cfg.runs * cfg.particles * cfg.dim
    if size > MAX_SWARM_NUMBERS:
        raise UsageError(
            f"--runs x --particles x --dim: {cfg.runs} x {cfg.particles} x {cfg.dim} = {size} numbers per swarm, "
            f"at most {MAX_SWARM_NUMBERS} ({MAX_SWARM_NUMBERS * 8 / 1e9:.1f} GB)"
        )
    return cfg


def pair_seed(seed: int, algorithm: str, function: str) -> np.random.SeedSequence:
    """The SeedSequence of one pair, from (seed, algorithm, function) only."""
    return np.random.SeedSequence(seed, spawn_key=(ALGORITHMS.index(algorithm), FUNCTIONS.index(function)))


def run_pair(
    function: str, algorithm: str, runs: int, iters: int, particles: int, dim: int, seed: int, coords: str = "centered"
) -> PairResult:
    """Run one (algorithm, function) pair: ``runs`` runs as one batch."""
    from ..swarm import minimize
    from ..swarm.benchmarks import BENCHMARKS, make_objective

    t0 = time.perf_counter()
    bm = BENCHMARKS[function]
    opt_ss, noise_ss = pair_seed(seed, algorithm, function).spawn(2)
    objective = make_objective(function, np.random.Generator(np.random.PCG64(noise_ss)))
    res = minimize(
        objective,
        bm.lower,
        bm.upper,
        method=algorithm,
        particles=particles,
        iterations=iters,
        seed=opt_ss,
        runs=runs,
        coords=coords,
        dim=dim,
    )
    return PairResult(function, algorithm, np.asarray(res.f), np.median(res.history, axis=0), time.perf_counter() - t0)


class Progress:
    """A one-line progress bar (stderr), redrawn with a carriage return."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 28):
        self.total, self.done, self.width = total, 0, width
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._draw("")

    def _draw(self, label: str) -> None:
        n = self.width * self.done // max(self.total, 1)
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        eta_s = f" eta {eta:5.1f}s" if self.done and self.done < self.total else ""
        self.stream.write(
            f"\rbench [{'#' * n}{'.' * (self.width - n)}] {self.done}/{self.total} {el:6.1f}s{eta_s} {label:<18}"
        )
        self.stream.flush()

    def update(self, label: str) -> None:
        self.done += 1
        self._draw(label)

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _fmt(v: float) -> str:
    return "0" if v == 0 else f"{v:.4e}"


def write_csv(path: str, results: Sequence[PairResult], flag: str = "--out") -> None:
    """``function,algorithm,mean,best,std`` per pair, written atomically."""
    lines = ["function,algorithm,mean,best,std"]
    for r in results:
        mean, best, std = r.stats
        lines.append(f"{r.function},{r.algorithm},{mean!r},{best!r},{std!r}")
    write_text(path, "\n".join(lines) + "\n", flag)


def write_markdown(path: str, results: Sequence[PairResult], cfg: Config, flag: str = "--out") -> None:
    """The paper's Table 3 layout, ours beside the paper's in each cell, written atomically."""
    by = {(r.function, r.algorithm): r for r in results}
    algs = list(cfg.algorithms)
    lines = [
        "# Table 3: optimization results of the comparative experiment",
        "",
        f"Ours: D = {cfg.dim}, N = {cfg.particles}, {cfg.iters} iterations, {cfg.runs} runs, "
        f"seed {cfg.seed}, coords {cfg.coords}.  Paper (in brackets): D = 30, N = 30, "
        "1000 iterations, 30 runs.  Std with ddof = 1.",
        "",
        "| Function | | " + " | ".join(LABELS[a] for a in algs) + " |",
        "|---|---|" + "---|" * len(algs),
    ]
    for f in cfg.functions:
        for k, name in enumerate(("Mean", "Best", "Std")):
            cells = []
            for a in algs:
                ours = by[(f, a)].stats[k]
                paper = PAPER_TABLE3.get((f, a))
                cells.append(f"{_fmt(ours)} ({_fmt(paper[k])})" if paper else _fmt(ours))
            lines.append(f"| {f if k == 0 else ''} | {name} | " + " | ".join(cells) + " |")
    lines.append("")
    write_text(path, "\n".join(lines), flag)


def write_convergence(path: str, results: Sequence[PairResult], cfg: Config, flag: str = "--out") -> None:
    """Figure 9: median best-so-far vs iteration, log y, one panel per function (``plot.plot_convergence``)."""
    from .. import plot

    by = {(r.function, r.algorithm): r for r in results}
    medians = {f: {LABELS[a]: by[(f, a)].median for a in cfg.algorithms} for f in cfg.functions}
    fig = plot.plot_convergence(
        medians,
        BENCH_TITLES,
        f"Median best-so-far over {cfg.runs} runs (D = {cfg.dim}, N = {cfg.particles}); zeros drawn at 1e-300",
    )
    plot.save_figure(fig, path, dpi=100, flag=flag)


def summary(results: Sequence[PairResult], cfg: Config) -> str:
    by = {(r.function, r.algorithm): r for r in results}
    w = 11
    head = f"mean (best) of the final best value over {cfg.runs} runs"
    rows = [head, "function  " + "".join(f"{LABELS[a]:>{2 * w + 1}}" for a in cfg.algorithms)]
    for f in cfg.functions:
        cells = []
        for a in cfg.algorithms:
            mean, best, _ = by[(f, a)].stats
            cells.append(f"{mean:>{w}.3e}({best:.2e})")
        rows.append(f"{f:<10}" + "".join(f"{c:>{2 * w + 1}}" for c in cells))
    return "\n".join(rows)


def run_all(cfg: Config, progress: Progress | None = None) -> list[PairResult]:
    """Run every pair (in-process or over ``cfg.workers`` processes); results in flag order."""
    pairs = [(f, a) for f in cfg.functions for a in cfg.algorithms]
    args = [(f, a, cfg.runs, cfg.iters, cfg.particles, cfg.dim, cfg.seed, cfg.coords) for f, a in pairs]
    done: dict[tuple[str, str], PairResult] = {}
    workers = min(cfg.workers, len(pairs))
    if workers <= 1:
        for a in args:
            r = run_pair(*a)
            done[(r.function, r.algorithm)] = r
            if progress:
                progress.update(f"{r.function} {r.algorithm}")
    else:
        # heaviest pairs first keeps the workers busy until the end
        order = sorted(args, key=lambda a: (a[1] not in ("goldsa", "goldspso"), a[0] not in ("F6", "F7", "F8")))
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = [ex.submit(run_pair, *a) for a in order]
            for fut in as_completed(futs):
                r = fut.result()
                done[(r.function, r.algorithm)] = r
                if progress:
                    progress.update(f"{r.function} {r.algorithm}")
    return [done[p] for p in pairs]


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl bench``; returns the exit code."""
    cfg = parse_config(ns)
    try:
        os.makedirs(cfg.out, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {cfg.out!r}: cannot create the directory ({exc.strerror or exc})") from None
    paths = [os.path.join(cfg.out, name) for name in ("table3.csv", "table3.md", "convergence.png")]
    for path in paths:
        check_writable(path, "--out")
    t0 = time.perf_counter()
    progress = Progress(len(cfg.functions) * len(cfg.algorithms))
    try:
        results = run_all(cfg, progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - t0
    csv_path, md_path, png_path = paths
    write_csv(csv_path, results)
    write_markdown(md_path, results, cfg)
    write_convergence(png_path, results, cfg)
    print(summary(results, cfg))
    print(
        f"{len(results)} pairs in {elapsed:.1f} s with {cfg.workers} worker(s); wrote {csv_path}, {md_path}, {png_path}"
    )
    return 0
