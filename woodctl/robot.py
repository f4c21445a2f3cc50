"""Modified D-H chains, forward kinematics and the woodworking manipulator's analytic IK (numpy only).

Craig's modified D-H convention (the paper's equation (1)),
``T = T_0 · A_1 · ... · A_n · T_tool`` (its equation (2)), and the closed-form
inverse of the 4-axis woodworking chain of the paper's Table 1 (its equation
(3), with two of its printed typos corrected).  A pose is reachable when the
re-computed forward kinematics reproduces it and the joint values, rotary
joints taken at their 2 pi-equivalent inside the range, lie in their ranges.
Derivation and the corrections: ``docs/robot.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .base.tolerance import RANGE_TOL
from .errors import TaskError

__all__ = ["MDHJoint", "mdh_transform", "forward_kinematics", "ik_woodworking", "wrap_into_range", "PAPER_CHAIN"]


@dataclass(frozen=True)
class MDHJoint:
    """One joint of a modified D-H chain (SI units: m, rad).

    ``theta`` is the joint angle (the offset for a prismatic joint) and ``d``
    the link offset (the offset for a revolute joint); the joint variable is
    added to ``theta`` (revolute) or ``d`` (prismatic).
    """

    type: str
    theta: float
    d: float
    alpha: float
    a: float


#: Table 1 of the paper in SI units.
PAPER_CHAIN: tuple[MDHJoint, ...] = (
    MDHJoint("prismatic", -np.pi / 2, 0.0, 0.0, 0.0),
    MDHJoint("prismatic", np.pi / 2, 0.0, -np.pi / 2, 0.0),
    MDHJoint("revolute", 0.0, 0.672, -np.pi / 2, 0.0),
    MDHJoint("revolute", 0.0, 0.2865, np.pi / 2, 0.0),
)


def mdh_transform(theta: ArrayLike, d: ArrayLike, alpha: float, a: float) -> np.ndarray:
    """Modified D-H link transform, batched over ``theta``/``d``.

    Parameters
    ----------
    theta, d : ndarray, shape (...)
        Joint angle (rad) and offset (m).
    alpha, a : float
        Twist ``alpha_{i-1}`` (rad) and length ``a_{i-1}`` (m).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    theta, d = np.broadcast_arrays(np.asarray(theta, float), np.asarray(d, float))
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(theta.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = ct, -st, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st * ca, ct * ca, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = st * sa, ct * sa, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


def forward_kinematics(
    chain: Sequence[MDHJoint], q: np.ndarray, base_offset: float = 0.0, tool_offset: float = 0.0
) -> np.ndarray:
    """End-effector pose of an MDH chain, batched over joint vectors.

    Parameters
    ----------
    chain : sequence of MDHJoint, length J
    q : ndarray, shape (..., J)
        Joint values (m for prismatic, rad for revolute).
    base_offset : float
        ``z`` of ``T_0`` (m).
    tool_offset : float
        ``y`` of ``T_tool`` (m).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != len(chain):
        raise ValueError(f"q has {q.shape[-1]} joints, chain has {len(chain)}")
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    T[..., 2, 3] = base_offset
    for i, jt in enumerate(chain):
        th = jt.theta + (q[..., i] if jt.type == "revolute" else 0.0)
        d = jt.d + (q[..., i] if jt.type == "prismatic" else 0.0)
        T = T @ mdh_transform(th, d, jt.alpha, jt.a)
    tool = np.eye(4)
    tool[1, 3] = tool_offset
    return T @ tool


def ik_woodworking(
    pose: np.ndarray,
    chain: Sequence[MDHJoint] = PAPER_CHAIN,
    base_offset: float = 0.0,
    tool_offset: float = 0.0,
    ranges: Sequence[tuple[float, float]] | None = None,
    label: str = "pose",
    tol: float = 1e-6,
) -> np.ndarray:
    """Analytic inverse kinematics of the woodworking manipulator (equation (3)).

    Parameters
    ----------
    pose : ndarray, shape (4, 4)
        Homogeneous end-effector pose (m).
    chain : sequence of MDHJoint
        Must have the structure of Table 1 (``d3``, ``d4`` are read from it).
    base_offset, tool_offset : float
        ``z`` and ``y`` of equation (2), m.
    ranges : sequence of (lo, hi), optional
        Joint limits; a solution outside them is unreachable.
    label : str
        Names the pose in error messages (e.g. ``"task.waypoints_pose[2]"``).
    tol : float
        Largest allowed difference between the pose and FK of the solution.

    Returns
    -------
    ndarray, shape (4,)
        ``[d1, d2, theta3, theta4]``.

    Raises
    ------
    TaskError
        When the pose is not a rigid transform, not of the chain's reachable
        form, or needs joint values outside their ranges.
    """
    T = np.asarray(pose, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise TaskError(f"{label}: must be a finite 4x4 matrix, got shape {T.shape}")
    d4 = chain[3].d
    y, z = tool_offset, base_offset
    th3 = np.arctan2(-T[2, 2], T[0, 2])
    th4 = np.arctan2(T[1, 0], T[1, 1])
    s3, c3, s4 = np.sin(th3), np.cos(th3), np.sin(th4)
    d1 = T[2, 3] - z - y * c3 * s4 + d4 * s3
    d2 = T[0, 3] - d4 * c3 - y * s3 * s4
    q = np.array([d1 - chain[0].d, d2 - chain[1].d, th3 - chain[2].theta, th4 - chain[3].theta])
    err = np.abs(forward_kinematics(chain, q, base_offset, tool_offset) - T).max()
    if err > tol:
        raise TaskError(f"{label}: unreachable pose (no joint values reproduce it; closest differs by {err:.3g})")
    if ranges is not None:
        for i, (lo, hi) in enumerate(ranges):
            if chain[i].type == "revolute":
                q[i] = wrap_into_range(q[i], lo, hi)
            tol = RANGE_TOL * max(1.0, hi - lo)
            if not (lo - tol <= q[i] <= hi + tol):
                turn = " (nor any 2 pi-equivalent)" if chain[i].type == "revolute" else ""
                raise TaskError(
                    f"{label}: unreachable pose, joint {i + 1} would be {q[i]:.6g}{turn} outside range [{lo:g}, {hi:g}]"
                )
    return q


def wrap_into_range(theta: float, lo: float, hi: float) -> float:
    """The 2 pi-equivalent of angle ``theta`` inside ``[lo, hi]`` nearest to ``theta`` (``theta`` when none is).

    Parameters
    ----------
    theta : float
        Angle, rad.
    lo, hi : float
        The joint's range, rad.

    Returns
    -------
    float
        ``theta + 2 pi k`` with the smallest ``|k|`` that lies in the range
        (to ``RANGE_TOL``), or ``theta`` unchanged when no ``k`` does.
    """
    tol = RANGE_TOL * max(1.0, hi - lo)
    if lo - tol <= theta <= hi + tol:
        return float(theta)
    two_pi = 2.0 * math.pi
    k_lo, k_hi = math.ceil((lo - tol - theta) / two_pi), math.floor((hi + tol - theta) / two_pi)
    if k_lo > k_hi:
        return float(theta)
    k = min(range(k_lo, k_hi + 1), key=abs)
    return float(theta + two_pi * k)
