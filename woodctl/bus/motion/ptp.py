"""Point-to-point moves: a synchronized jerk-limited Ruckig profile as an exact piecewise-cubic :class:`Plan`.

:func:`plan_ptp` plans rest to rest from where the axes stand to a goal at ``speed`` times each joint's
``v_max``, ``a_max`` and ``j_max`` (a joint without ``j_max``: :data:`JERK_PER_ACCEL` times ``a_max``, the
acceleration ramping to its limit in 0.1 s), time-synchronized over all joints (Ruckig's default).  A
Ruckig profile is piecewise constant in jerk, so piecewise cubic in time: the pieces are the union of all
joints' phase switching times, each joint's cubic is propagated from the exact start state with its
phase's jerk, and Ruckig's residual at the end (about 1e-8) is removed by the minimum-norm jerk
correction onto the goal (the node states are linear in the jerks for fixed piece lengths).  The plan is
then checked by the exact verifier (polynomial roots) like any other, range included; it is never judged
from samples.  Imports numpy, ruckig and the spline package only (used by ``woodctl move`` and
``stream --move-to-start``; the executor never imports it).  Derivation: docs/executor.md ("Move").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ...errors import InfeasibleError, UsageError
from ...spline import PiecewisePolynomial
from ...trajectory import JointLimits, Plan

__all__ = ["plan_ptp", "ptp_limits", "JERK_PER_ACCEL", "DEFAULT_SPEED", "LIMIT_MARGIN", "MIN_PIECE"]

#: default ``--speed``: the share of each joint's v/a/j limits a move uses
DEFAULT_SPEED = 0.25
#: jerk of a joint without ``j_max``: this many times its ``a_max`` (1/s): a_max reached in 0.1 s
JERK_PER_ACCEL = 10.0
#: Ruckig plans at (1 - LIMIT_MARGIN) x speed x limits, so that the corrected cubics stay within speed x limits
LIMIT_MARGIN = 1e-6
#: phases shorter than this are merged into their neighbour (the end correction absorbs them), s
MIN_PIECE = 1e-10


def ptp_limits(joints: Sequence[JointLimits], speed: float) -> np.ndarray:
    """The move's limits, shape (J, 3): ``speed`` x (v_max, a_max, j_max or JERK_PER_ACCEL x a_max)."""
    return np.array(
        [[j.v_max, j.a_max, j.j_max if j.j_max is not None else JERK_PER_ACCEL * j.a_max] for j in joints], float
    ) * float(speed)


def _propagate(q0: np.ndarray, jerk: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Node states from rest at ``q0`` (J,) with jerks (J, N) over pieces ``h`` (N,): q, v, a each (J, N+1)."""
    z = np.zeros((jerk.shape[0], 1))
    a = np.cumsum(np.hstack([z, h * jerk]), axis=1)
    v = np.cumsum(np.hstack([z, h * (a[:, :-1] + h * jerk / 2.0)]), axis=1)
    q = np.cumsum(np.hstack([q0[:, None], h * (v[:, :-1] + h * (a[:, :-1] / 2.0 + h * jerk / 6.0))]), axis=1)
    return q, v, a


def _pieces(trajectory: Any, J: int) -> tuple[np.ndarray, np.ndarray]:
    """Piece lengths (N,) and jerks (J, N) of a synchronized Ruckig trajectory (at least 3 pieces)."""
    T = trajectory.duration
    cums, jerks = [], []
    for p in trajectory.profiles[0]:
        t, jk = list(p.t), list(p.j)
        t.append(max(T - sum(t), 0.0))  # a shorter profile rests at its goal up to T
        jk.append(0.0)
        cums.append(np.cumsum(t))
        jerks.append(np.asarray(jk, float))
    b = np.unique(np.concatenate([[0.0, T]] + [c[c < T] for c in cums]))
    b = b[np.concatenate([[True], np.diff(b) > MIN_PIECE])]
    b[-1] = T
    if b.size > 2 and b[-1] - b[-2] <= MIN_PIECE:
        b = np.delete(b, -2)
    while b.size < 4:
        k = int(np.argmax(np.diff(b)))
        b = np.insert(b, k + 1, 0.5 * (b[k] + b[k + 1]))
    mid = 0.5 * (b[:-1] + b[1:])
    jerk = np.stack([jerks[d][np.minimum(np.searchsorted(cums[d], mid), len(jerks[d]) - 1)] for d in range(J)])
    return np.diff(b), jerk


def _correct(q0: np.ndarray, goal: np.ndarray, jerk: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Minimum-norm jerk correction so that q(T) = goal, v(T) = a(T) = 0 (two least-squares steps)."""
    n = h.size
    zq, zv, za = _propagate(np.zeros(n), np.eye(n), h)
    M = np.vstack([zq[:, -1], zv[:, -1], za[:, -1]])  # (3, N): end state per unit jerk of each piece
    jerk = jerk.copy()
    for _ in range(2):
        q, v, a = _propagate(q0, jerk, h)
        now = np.stack([q[:, -1], v[:, -1], a[:, -1]], axis=1)  # (J, 3)
        want = np.stack([goal, np.zeros_like(goal), np.zeros_like(goal)], axis=1)
        jerk += np.linalg.lstsq(M, (want - now).T, rcond=None)[0].T
    return jerk


def plan_ptp(
    start: Sequence[float],
    goal: Sequence[float],
    joints: Sequence[JointLimits],
    speed: float = DEFAULT_SPEED,
    source: str = "move",
) -> Plan:
    """A synchronized jerk-limited rest-to-rest move from ``start`` to ``goal`` as an exact piecewise-cubic plan.

    Parameters
    ----------
    start, goal : sequence of float, length J
        Joint positions, m or rad.
    joints : sequence of JointLimits
        The task's limits and ranges (the plan carries them: :meth:`Plan.verify` checks against them).
    speed : float
        Share of each joint's limits, in (0, 1].
    source : str
        Names the move in messages.

    Returns
    -------
    Plan
        ``method = "jerk"``, ``mode = "sync"``; ``info["ptp"]`` holds the speed, the limits used (J, 3)
        and Ruckig's own duration.  A zero move is a single 3-piece rest of one cycle-free 1 ms.

    Raises
    ------
    UsageError
        (exit 2) ``speed`` outside (0, 1], or a position outside a joint's range or of the wrong length.
    InfeasibleError
        (exit 3) Ruckig finds no profile.
    """
    import ruckig

    if not (isinstance(speed, (int, float)) and 0.0 < speed <= 1.0):
        raise UsageError(f"--speed: must be in (0, 1], got {speed!r}")
    J = len(joints)
    q0, q1 = np.asarray(start, float), np.asarray(goal, float)
    for name, q in (("start", q0), ("goal", q1)):
        if q.shape != (J,) or not np.all(np.isfinite(q)):
            raise UsageError(f"{source}: the {name} must be {J} finite joint positions, got {q.tolist()}")
        for i, jt in enumerate(joints):
            lo, hi = jt.range if jt.range is not None else (-np.inf, np.inf)
            if not lo <= q[i] <= hi:
                raise UsageError(
                    f"{source}: {name} joint {i + 1} ({jt.name}) = {q[i]:.6g} is outside its range [{lo:g}, {hi:g}]"
                )
    lim = ptp_limits(joints, speed)
    otg, inp, traj = ruckig.Ruckig(J), ruckig.InputParameter(J), ruckig.Trajectory(J)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.current_velocity = inp.current_acceleration = inp.target_velocity = inp.target_acceleration = [0.0] * J
    m = 1.0 - LIMIT_MARGIN
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (lim[:, c] * m for c in range(3))
    try:
        result = otg.calculate(inp, traj)
    except ruckig.RuckigError as exc:
        raise InfeasibleError(f"{source}: Ruckig found no move: {exc}") from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished) or not np.isfinite(traj.duration):
        raise InfeasibleError(f"{source}: Ruckig found no move ({result})")
    if traj.duration <= MIN_PIECE:
        h, jerk = np.full(3, 1e-3 / 3), np.zeros((J, 3))
    else:
        h, jerk = _pieces(traj, J)
        jerk = _correct(q0, q1, jerk, h)
    q, v, a = _propagate(q0, jerk, h)
    q[:, -1] = q1
    coeffs = np.stack([q[:, :-1], v[:, :-1], a[:, :-1] / 2.0, jerk / 6.0], axis=-1)
    breaks = np.concatenate([[0.0], np.cumsum(h)])
    info = {"ptp": {"speed": float(speed), "limits": lim.tolist(), "ruckig_duration_s": float(traj.duration)}}
    return Plan(
        pp=PiecewisePolynomial(breaks, coeffs),
        joints=tuple(joints),
        waypoints=np.stack([q0, q1]),
        waypoint_times=np.array([0.0, breaks[-1]]),
        method="jerk",
        mode="sync",
        info=info,
        source=source,
    )
