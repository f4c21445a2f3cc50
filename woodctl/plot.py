"""Figures (matplotlib, imported lazily inside each function, Agg backend).

Nothing here is imported by the planner or the executor; ``import
woodctl.plot`` itself loads only numpy.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["plot_tracking", "plot_plan", "plot_cartesian"]


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def plot_tracking(plan, history: Mapping[str, np.ndarray], counts_per_unit: Sequence[float],
                  out: str | Path, names: Sequence[str] | None = None, units: Sequence[str] | None = None,
                  faults: Sequence[Mapping[str, Any]] = (), title: str | None = None) -> Path:
    """Planned vs. actual position, velocity and acceleration per joint.

    Parameters
    ----------
    plan : Plan
        The streamed plan (sampled finely for the planned curves).
    history : mapping
        From the executor (``RunOutcome.history``): ``t`` (N,) s from the
        start of streaming (negative during the pre-roll), ``actual_counts``
        (N, J), ``v_est`` (N, J), ``a_est`` (N, J) (Kalman estimates, SI).
    counts_per_unit : sequence of float, length J
    out : path
        PNG (or any matplotlib format by suffix).
    names, units : sequence of str, optional
        Joint names and position units (``"m"`` / ``"rad"``).
    faults : sequence of dict
        Report rows ``{time_s, node, kind}``; drawn as vertical lines at
        ``time_s - stream_start`` when ``history`` has ``stream_start_s``.

    Returns
    -------
    Path
        The file written.
    """
    plt = _pyplot()
    J = plan.n_joints
    names = list(names) if names is not None else [j.name for j in plan.joints]
    units = list(units) if units is not None else ["" for _ in range(J)]
    cpu = np.asarray(counts_per_unit, dtype=float)
    T = plan.total_time
    tt = np.linspace(0.0, T, 1000)
    q, qd, qdd = plan.sample(tt)
    t = np.asarray(history["t"], dtype=float)
    act = np.asarray(history["actual_counts"], dtype=float) / cpu
    ve = np.asarray(history["v_est"], dtype=float)
    ae = np.asarray(history["a_est"], dtype=float)
    fig, axes = plt.subplots(3, J, figsize=(3.6 * J, 7.5), sharex=True, squeeze=False)
    rows = ((q, act, "position", ""), (qd, ve, "velocity", "/s"), (qdd, ae, "acceleration", "/s²"))
    t0 = history.get("stream_start_s")
    for r, (planned, actual, label, suffix) in enumerate(rows):
        for j in range(J):
            ax = axes[r][j]
            ax.plot(tt, planned[:, j], color="0.3", lw=1.6, label="planned")
            ax.plot(t, actual[:, j], color="tab:orange", lw=0.9, label="actual" if r == 0 else "estimated")
            if r > 0:
                lim = plan.joints[j].v_max if r == 1 else plan.joints[j].a_max
                for s in (-1, 1):
                    ax.axhline(s * lim, color="tab:red", lw=0.6, ls="--")
            for f in faults:
                if t0 is not None and f.get("time_s") is not None:
                    ax.axvline(f["time_s"] - t0, color="tab:red", lw=0.8, alpha=0.6)
            if r == 0:
                ax.set_title(names[j])
            if j == 0 or True:
                ax.set_ylabel(f"{label} [{units[j]}{suffix}]", fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if r == 2:
                ax.set_xlabel("t [s]", fontsize=8)
    axes[0][0].legend(fontsize=7, loc="best")
    axes[1][0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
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


def plot_plan(plan, ax=None, samples: int = 2001, title: str | None = None):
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
    ax[0].set_title(title or f"{plan.method} {plan.mode}: {plan.total_time:.4f} s, "
                    f"{'feasible' if rep.feasible else 'VIOLATES LIMITS'} (exact); dotted: ±limits")
    fig.tight_layout()
    return fig


def plot_cartesian(plan, task, ax=None, samples: int = 1001):
    """End-effector path through the path points via forward kinematics (the paper's Figure 13).

    Parameters
    ----------
    plan : woodctl.trajectory.Plan
    task : woodctl.task.Task
        Supplies the MDH chain and the base/tool offsets.
    ax : a 3-D matplotlib Axes, optional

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
    ax.set_title(f"{plan.method} {plan.mode}: end-effector path, {plan.total_time:.4f} s")
    ax.legend(loc="best", fontsize=8)
    return fig
