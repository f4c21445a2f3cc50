"""Figures (matplotlib, imported lazily inside each function, Agg backend).

Nothing here is imported by the planner or the executor; ``import
woodctl.plot`` itself loads only numpy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "plot_tracking",
    "tracking_figure",
    "planned_along_path",
    "standstill_after",
    "save_figure",
    "plot_limits_comparison",
    "plot_convergence",
    "plot_plan",
    "plot_cartesian",
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


#: Shading of the intervals drawn by :func:`plot_tracking`, by kind.
INTERVAL_COLORS: dict[str, str] = {"hold": "tab:blue", "stop": "tab:red", "ramp": "tab:green"}


def _stream_time(history: Mapping[str, Any], time_s: float | None) -> float | None:
    """A report time (``time_s``, the executor's clock) as seconds from the start of streaming."""
    t0 = history.get("stream_start_s")
    if t0 is None or time_s is None:
        return None
    return float(time_s) - float(t0)


def standstill_after(
    t: np.ndarray, v_est: np.ndarray, v_max: np.ndarray, t_from: float, frac: float = 0.005
) -> float | None:
    """First time after ``t_from`` from which every joint's estimated speed stays below ``frac * v_max``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times, s.
    v_est : ndarray, shape (N, J)
        Estimated velocities, unit/s.
    v_max : ndarray, shape (J,)
        Velocity limits, unit/s.
    t_from : float
        Search start (the fault), s.
    frac : float
        Threshold as a fraction of ``v_max``.

    Returns
    -------
    float or None
        The time, s, or None when the history ends while an axis still moves.
    """
    after = t >= t_from
    if not after.any():
        return None
    moving = (np.abs(v_est[after]) > frac * v_max).any(axis=1)
    ta = t[after]
    if not moving.any():
        return float(ta[0])
    last = int(np.flatnonzero(moving)[-1])
    return float(ta[last + 1]) if last + 1 < ta.size else None


def _tracking_marks(
    plan: Any,
    history: Mapping[str, Any],
    faults: Sequence[Mapping[str, Any]],
    stop_latency_s: float | None,
    intervals: Sequence[tuple[float, float | None, str]],
) -> tuple[list[float], float | None, str, list[tuple[float, float, str]]]:
    """Fault lines, the standstill time and its source, and the shaded intervals, in stream time."""
    t = np.asarray(history["t"], dtype=float)
    t_end = float(t[-1]) if t.size else plan.total_time
    lines = [x for x in (_stream_time(history, f.get("time_s")) for f in faults) if x is not None]
    stop_t, stop_src = None, ""
    if lines:
        if stop_latency_s is not None:
            stop_t, stop_src = lines[0] + float(stop_latency_s), "stopped (report)"
        else:
            v_max = np.array([jl.v_max for jl in plan.joints], dtype=float)
            stop_t = standstill_after(t, np.asarray(history["v_est"], dtype=float), v_max, lines[0])
            stop_src = "standstill (estimate)"
    shaded = [(float(a), t_end if b is None else float(b), str(kind)) for a, b, kind in intervals]
    if lines and not any(kind == "stop" for _, _, kind in shaded):
        shaded.append((lines[0], t_end if stop_t is None else stop_t, "stop"))
    return lines, stop_t, stop_src, shaded


def planned_along_path(
    plan: Any, t: np.ndarray, tau: np.ndarray, rate: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plan followed through a path clock: q(τ), q'(τ)·r and q''(τ)·r² + q'(τ)·ṙ at the times ``t``.

    Parameters
    ----------
    plan : woodctl.trajectory.Plan
    t : ndarray, shape (N,)
        Stream times, s (increasing).
    tau : ndarray, shape (N,)
        Path time τ(t), s (clamped to the plan's [0, total_time]).
    rate : ndarray, shape (N,), optional
        r = dτ/dt; from ``numpy.gradient(tau, t)`` when not given.  ṙ is
        always ``numpy.gradient(rate, t)`` (drawing only).

    Returns
    -------
    t, q, v, a : ndarray, shapes (N,), (N, J), (N, J), (N, J)
    """
    tau_c = np.clip(tau, 0.0, plan.total_time)
    r = np.gradient(tau, t) if rate is None else np.asarray(rate, dtype=float)
    r_dot = np.gradient(r, t) if t.size > 1 else np.zeros_like(r)
    q, qd, qdd = plan.sample(tau_c)
    return t, q, qd * r[:, None], qdd * (r * r)[:, None] + qd * r_dot[:, None]


def _draw_marks(
    ax: Any, lines: Sequence[float], stop_t: float | None, shaded: Sequence[tuple[float, float, str]]
) -> None:
    for a, b, kind in shaded:
        ax.axvspan(a, b, color=INTERVAL_COLORS.get(kind, "0.5"), alpha=0.10, lw=0)
    for x in lines:
        ax.axvline(x, color="tab:red", lw=0.9, alpha=0.8)
    if stop_t is not None:
        ax.axvline(stop_t, color="tab:red", lw=0.9, ls=":", alpha=0.9)


def _draw_path_clock(ax: Any, t: np.ndarray, tau: np.ndarray | None, rate: np.ndarray | None) -> None:
    """Path time tau(t) (left axis, with the nominal tau = t) and the rate r(t) (right axis)."""
    if tau is not None:
        ax.plot(t, t, color="0.6", lw=0.8, ls="--", label="τ = t (r = 1)")
        ax.plot(t, tau, color="tab:purple", lw=1.2, label="path time τ")
        ax.set_ylabel("τ [s]", fontsize=8)
    if rate is not None:
        ax2 = ax.twinx() if tau is not None else ax
        ax2.plot(t, rate, color="tab:green", lw=1.0, label="rate r = dτ/dt")
        ax2.set_ylabel("r", fontsize=8)
        ax2.set_ylim(-0.05, max(1.25, float(np.nanmax(rate)) + 0.05) if rate.size else 1.25)
        ax2.tick_params(labelsize=7)
        if ax2 is not ax:
            ax2.legend(fontsize=7, loc="lower right")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_xlabel("t [s]", fontsize=8)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)


def plot_tracking(
    plan: Any,
    history: Mapping[str, Any],
    counts_per_unit: Sequence[float],
    out: str | Path,
    names: Sequence[str] | None = None,
    units: Sequence[str] | None = None,
    faults: Sequence[Mapping[str, Any]] = (),
    title: str | None = None,
    **marks: Any,
) -> Path:
    """Write :func:`tracking_figure` to ``out`` (PNG, or the format of the suffix), atomically.

    ``marks`` are the keyword-only arguments of :func:`tracking_figure`
    (``stop_latency_s``, ``tau``, ``rate``, ``intervals``).

    Returns
    -------
    Path
        The file written.
    """
    fig = tracking_figure(plan, history, counts_per_unit, names, units, faults, title, **marks)
    return save_figure(fig, out, dpi=100)


def tracking_figure(
    plan: Any,
    history: Mapping[str, Any],
    counts_per_unit: Sequence[float],
    names: Sequence[str] | None = None,
    units: Sequence[str] | None = None,
    faults: Sequence[Mapping[str, Any]] = (),
    title: str | None = None,
    *,
    stop_latency_s: float | None = None,
    tau: Sequence[float] | None = None,
    rate: Sequence[float] | None = None,
    intervals: Sequence[tuple[float, float | None, str]] = (),
) -> Any:
    """Planned vs. actual position, velocity and acceleration per joint, through a stop.

    Everything the history holds is drawn: after a fault the actual and
    estimated motion continue through the stop ramp to standstill.  The first
    fault is a red line, the standstill a dotted red line (from
    ``stop_latency_s`` when given, else estimated from ``v_est`` by
    :func:`standstill_after`), the stop between them shaded red; the planned
    curves after the fault are drawn faintly.  When the path time ``tau`` or
    its rate ``rate`` is given (or the history holds them), a bottom row shows
    τ(t) and r(t); ``intervals`` (hold, stop, ramp) are shaded in every panel.

    Parameters
    ----------
    plan : woodctl.trajectory.Plan
        The streamed plan (sampled finely for the planned curves).
    history : mapping
        From the executor (``RunOutcome.history``): ``t`` (N,) s from the
        start of streaming (negative during the pre-roll), ``actual_counts``
        (N, J), ``v_est`` (N, J), ``a_est`` (N, J) (Kalman estimates, SI),
        optionally ``stream_start_s`` (the executor clock at t = 0, s) and
        ``tau``, ``rate``, ``intervals`` as below.
    counts_per_unit : sequence of float, length J
    names, units : sequence of str, optional
        Joint names and position units (``"m"`` / ``"rad"``).
    faults : sequence of dict
        Report rows ``{time_s, node, kind}`` (executor clock, s); drawn at
        ``time_s - stream_start_s``.
    title : str, optional
    stop_latency_s : float, optional
        The report's first fault to every axis stopped, s.
    tau, rate : sequence of float, shape (N,), optional
        Path time τ, s, and its rate r = dτ/dt at the history's samples.
    intervals : sequence of (start_s, end_s or None, kind)
        Stream-time intervals to shade, ``kind`` a key of ``INTERVAL_COLORS``
        (``"hold"``, ``"stop"``, ``"ramp"``); ``None`` ends at the history's end.

    Returns
    -------
    matplotlib.figure.Figure
        Rows: position, velocity, acceleration (and τ/r); one column per joint.
    """
    plt = _pyplot()
    J = plan.n_joints
    names = list(names) if names is not None else [j.name for j in plan.joints]
    units = list(units) if units is not None else ["" for _ in range(J)]
    t = np.asarray(history["t"], dtype=float)
    tau = history.get("tau") if tau is None else tau
    rate = history.get("rate") if rate is None else rate
    tau_a = None if tau is None else np.asarray(tau, dtype=float)
    rate_a = None if rate is None else np.asarray(rate, dtype=float)
    lines, stop_t, stop_src, shaded = _tracking_marks(
        plan, history, faults, stop_latency_s, intervals or history.get("intervals", ())
    )
    clock_row = int(tau_a is not None or rate_a is not None)
    fig = plt.figure(figsize=(3.4 * J, 7.2 + 1.8 * clock_row))
    grid = fig.add_gridspec(3 + clock_row, J, height_ratios=[1, 1, 1] + [0.9] * clock_row)
    first = fig.add_subplot(grid[0, 0])
    axes = [
        [first if (r, j) == (0, 0) else fig.add_subplot(grid[r, j], sharex=first) for j in range(J)] for r in range(3)
    ]
    cpu = np.asarray(counts_per_unit, dtype=float)
    if tau_a is not None:
        planned = planned_along_path(plan, t, tau_a, rate_a)
        t_cut = None  # the commanded path, the stop included
    else:
        tt = np.linspace(0.0, plan.total_time, 1000)
        planned = (tt, *plan.sample(tt))
        t_cut = lines[0] if lines else None
    _draw_joint_rows(plan, axes, planned, t, history, cpu, names, units, t_cut)
    for row in axes:
        for ax in row:
            _draw_marks(ax, lines, stop_t, shaded)
    if clock_row:
        ax = fig.add_subplot(grid[3, :], sharex=first)
        _draw_path_clock(ax, t, tau_a, rate_a)
        _draw_marks(ax, lines, stop_t, shaded)
    notes = []
    if lines:
        notes.append(f"red line: first fault at {lines[0]:.3f} s")
        if stop_t is not None:
            notes.append(f"dotted: {stop_src} at {stop_t:.3f} s")
    if title or notes:
        fig.suptitle("; ".join(([title] if title else []) + notes), fontsize=9)
    fig.tight_layout()
    return fig


def _draw_joint_rows(
    plan: Any,
    axes: list[list[Any]],
    planned: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    t: np.ndarray,
    history: Mapping[str, Any],
    cpu: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
    t_fault: float | None,
) -> None:
    """Rows position, velocity, acceleration: planned (faint after ``t_fault``), actual/estimated, limits."""
    tt, q, qd, qdd = planned
    act = np.asarray(history["actual_counts"], dtype=float) / cpu
    rows = (
        (q, act, "position", ""),
        (qd, np.asarray(history["v_est"], dtype=float), "velocity", "/s"),
        (qdd, np.asarray(history["a_est"], dtype=float), "acceleration", "/s²"),
    )
    cut = tt.size if t_fault is None else int(np.searchsorted(tt, t_fault))
    for r, (want, actual, label, suffix) in enumerate(rows):
        for j in range(len(names)):
            ax = axes[r][j]
            ax.plot(tt[:cut], want[:cut, j], color="0.3", lw=1.5, label="planned")
            if cut < tt.size:
                ax.plot(tt[cut:], want[cut:, j], color="0.3", lw=0.8, ls="--", alpha=0.5)
            ax.plot(t, actual[:, j], color="tab:orange", lw=0.9, label="actual" if r == 0 else "estimated")
            if r > 0:
                lim = plan.joints[j].v_max if r == 1 else plan.joints[j].a_max
                for s in (-1, 1):
                    ax.axhline(s * lim, color="tab:red", lw=0.6, ls="--")
            if r == 0:
                ax.set_title(names[j], fontsize=9)
            ax.set_ylabel(f"{label} [{units[j]}{suffix}]", fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if r == 2:
                ax.set_xlabel("t [s]", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="best")
    axes[1][0].legend(fontsize=7, loc="best")


def save_figure(fig: Any, out: str | Path, dpi: int = 100, flag: str = "--out") -> Path:
    """Write ``fig`` to ``out`` atomically (format from the suffix, parent folders created) and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    out : path
        ``.png``, ``.pdf``, ``.svg``, ...
    dpi : int
        Resolution of raster formats.
    flag : str
        The flag or field naming ``out``, for the one-line error.

    Returns
    -------
    Path
        The file written.
    """
    from .base.outputs import atomic_output

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fmt = out.suffix.lstrip(".").lower() or "png"
    with atomic_output(out, flag, binary=True) as fh:
        fig.savefig(fh, format=fmt, dpi=dpi)
    _pyplot().close(fig)
    return out


# ---------------------------------------------------------------------------
# plan figures (woodctl plot, notebook)
# ---------------------------------------------------------------------------


def _pyplot_keep():
    """pyplot on Agg, unless the caller (a notebook, a GUI) has already set pyplot up."""
    import sys

    if "matplotlib.pyplot" in sys.modules:
        return sys.modules["matplotlib.pyplot"]
    return _pyplot()


def plot_plan(plan: Any, ax: Any = None, samples: int = 2001, title: str | None = None) -> Any:
    """Joint position, velocity and acceleration of a plan with the limits (the paper's Figure 12).

    Parameters
    ----------
    plan : woodctl.trajectory.Plan
    ax : sequence of 3 matplotlib Axes, optional
    samples : int
        Points per curve (drawing only; limits are checked exactly elsewhere).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    plt = _pyplot_keep()
    if ax is None:
        fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    else:
        fig = ax[0].figure
    t = np.linspace(0.0, plan.total_time, samples)
    q, qd, qdd = plan.sample(t)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, jl in enumerate(plan.joints):
        c = colors[j % len(colors)]
        ax[0].plot(t, q[:, j], color=c, label=f"{j + 1} {jl.name}")
        ax[1].plot(t, qd[:, j], color=c)
        ax[2].plot(t, qdd[:, j], color=c)
        for k, lim in ((1, jl.v_max), (2, jl.a_max)):
            ax[k].axhline(lim, color=c, ls=":", lw=0.8)
            ax[k].axhline(-lim, color=c, ls=":", lw=0.8)
    for tw in plan.waypoint_times:
        for a in ax:
            a.axvline(tw, color="0.8", lw=0.6, zorder=0)
    ax[0].plot(plan.waypoint_times, plan.waypoints, "k.", ms=6)
    ax[0].set_ylabel("position (m, rad)")
    ax[1].set_ylabel("velocity (/s)")
    ax[2].set_ylabel("acceleration (/s²)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(loc="best", fontsize=8)
    rep = plan.verify()
    ax[0].set_title(
        title
        or f"{plan.method} {plan.mode}: {plan.total_time:.4f} s, "
        f"{'feasible' if rep.feasible else 'VIOLATES LIMITS'} (exact); dotted: ±limits"
    )
    fig.tight_layout()
    return fig


def plot_cartesian(plan: Any, task: Any, ax: Any = None, samples: int = 1001, title: str | None = None) -> Any:
    """End-effector path through the path points via forward kinematics (the paper's Figure 13).

    Parameters
    ----------
    plan : woodctl.trajectory.Plan
    task : woodctl.task.Task
        Supplies the MDH chain and the base/tool offsets.
    ax : a 3-D matplotlib Axes, optional
    samples : int
        Points on the path (drawing only).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    from .robot import forward_kinematics

    plt = _pyplot_keep()
    if ax is None:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    t = np.linspace(0.0, plan.total_time, samples)
    q, _, _ = plan.sample(t)
    T = forward_kinematics(task.chain, q, task.base_offset, task.tool_offset)
    P = forward_kinematics(task.chain, plan.waypoints, task.base_offset, task.tool_offset)
    ax.plot(T[:, 0, 3], T[:, 1, 3], T[:, 2, 3], "r-", lw=1.5, label="end-effector path")
    ax.scatter(P[:, 0, 3], P[:, 1, 3], P[:, 2, 3], c="k", s=25)
    for i, p in enumerate(P):
        ax.text(p[0, 3], p[1, 3], p[2, 3], " " + chr(ord("A") + i) if i < 26 else f" {i}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title or f"{plan.method} {plan.mode}: end-effector path, {plan.total_time:.4f} s")
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_limits_comparison(
    series: Sequence[Mapping[str, Any]], names: Sequence[str], v_max: ArrayLike, a_max: ArrayLike
) -> Any:
    """Velocity and acceleration over time, relative to the limits, for several planners side by side.

    Parameters
    ----------
    series : sequence of mapping
        One column per planner: ``label`` (str), ``t`` (N,) s, ``v`` (N, J)
        and ``a`` (N, J) in joint units /s and /s², optional ``note`` (str,
        appended to the column title).
    names : sequence of str, length J
        Joint names (legend).
    v_max, a_max : array_like, shape (J,)
        The limits each joint is divided by; ±1 is drawn as the limit.

    Returns
    -------
    matplotlib.figure.Figure
        Rows v / v_max and a / a_max; shared time axis, so durations compare.
    """
    plt = _pyplot_keep()
    vm = np.asarray(v_max, dtype=float)
    am = np.asarray(a_max, dtype=float)
    n = len(series)
    fig, axes = plt.subplots(2, n, figsize=(3.1 * n, 4.9), sharex=True, sharey="row", squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, s in enumerate(series):
        t = np.asarray(s["t"], dtype=float)
        for r, (y, lim, label) in enumerate(((s["v"], vm, "v / v_max"), (s["a"], am, "a / a_max"))):
            ax = axes[r][c]
            rel = np.asarray(y, dtype=float) / lim
            for j, name in enumerate(names):
                ax.plot(t, rel[:, j], color=colors[j % len(colors)], lw=1.1, label=name)
            for sign in (-1, 1):
                ax.axhline(sign, color="tab:red", lw=0.8, ls="--")
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
            if r == 1:
                ax.set_xlabel("t [s]", fontsize=8)
        title = f"{s['label']}: {float(t[-1]):.3f} s"
        axes[0][c].set_title(title + (f"\n{s['note']}" if s.get("note") else ""), fontsize=8)
    axes[0][0].legend(fontsize=7, loc="lower left", ncol=2)
    fig.tight_layout()
    return fig


def plot_convergence(
    medians: Mapping[str, Mapping[str, ArrayLike]],
    titles: Mapping[str, str] | None = None,
    title: str | None = None,
    floor: float = 1e-300,
) -> Any:
    """Best-so-far value against iteration, log scale, one panel per benchmark function (the paper's Figure 9).

    Parameters
    ----------
    medians : mapping
        ``{function: {algorithm label: values}}``, each ``values`` of shape
        (iterations + 1,): the median over runs of the best value so far.
    titles : mapping, optional
        Function name -> description, shown as ``F1 (sphere)``.
    title : str, optional
        Figure title.
    floor : float
        Values below it (exact zeros) are drawn at ``floor``.

    Returns
    -------
    matplotlib.figure.Figure
        Up to four panels per row; decades labelled at most six per panel.
    """
    import math

    plt = _pyplot()
    from matplotlib.ticker import FixedLocator, NullLocator

    functions = list(medians)
    nf = len(functions)
    ncol = min(4, nf)
    nrow = math.ceil(nf / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
    for ax, f in zip(axes.flat, functions, strict=False):
        ys = {a: np.maximum(np.asarray(y, dtype=float), floor) for a, y in medians[f].items()}
        for a, y in ys.items():
            ax.semilogy(np.arange(y.size), y, label=a, lw=1.3)
        lo = math.floor(math.log10(min(float(y.min()) for y in ys.values())))
        hi = math.ceil(math.log10(max(float(y.max()) for y in ys.values())))
        hi = max(hi, lo + 1)  # a flat panel still spans one decade
        step = next((s for s in (1, 2, 5, 10, 20, 25, 50, 100) if (hi - lo) / s <= 6), 100)
        ax.set_ylim(10.0**lo, 10.0**hi)
        ax.yaxis.set_major_locator(FixedLocator([10.0**k for k in range(lo, hi + 1) if k % step == 0]))
        ax.yaxis.set_minor_locator(NullLocator())  # the range can span 300 decades
        desc = (titles or {}).get(f, "")
        ax.set_title(f"{f} ({desc})" if desc else f, fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", alpha=0.3)
    for ax in list(axes.flat)[nf:]:
        ax.set_visible(False)
    axes.flat[0].set_ylabel("best fitness (median over runs)", fontsize=8)
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.09, top=0.88, wspace=0.28, hspace=0.42)
    return fig
