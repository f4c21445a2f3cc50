"""Checks that a plan can be followed from where the drives stand, and the plan file's numbers (numpy only).

Two groups, both called by :class:`woodctl.trajectory.Plan`:

* :func:`rest_violations` (exit 1 through ``Plan.verify``): a plan streamed from
  standstill must start and end at rest, exactly from its coefficients, and its
  time axis must be the checked one: ``breaks[0] = 0``, ``breaks[-1] = total_time``
  (the last ``waypoint_times``), every ``waypoint_times`` inside.  The path clock
  streams ``breaks[0] .. breaks[-1]`` at any override and the setpoint table
  samples ``[0, total_time]``; with both equal to the interval the peaks were
  checked on, nothing outside it is ever streamed.
* :func:`numbers` (exit 2 through ``Plan.from_dict``): every array of a plan file
  is made of JSON numbers only (no strings, no booleans, no integer too large
  for a float), and :func:`check_degree` caps the polynomial degree.

The tolerances and caps (docs/inputs.md, "Plan files: rest, time axis, caps"):
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import TaskError

__all__ = [
    "REST_TOL",
    "TIME_AXIS_TOL",
    "MAX_PLAN_COEFFS",
    "MAX_INT_DIGITS",
    "rest_violations",
    "numbers",
    "check_degree",
    "parse_json_int",
    "path_problems",
    "PATH_TOL",
]

#: Velocity and acceleration at the start and the end must be at most ``REST_TOL`` times the joint's
#: v_max and a_max (the planners' boundary conditions hold to about 1e-12 of them; a plan that moves at
#: the start by 1e-6 of v_max is a tampered or foreign plan).
REST_TOL = 1e-6
#: ``breaks[0]`` must be 0 and ``breaks[-1]`` equal ``total_time`` within ``TIME_AXIS_TOL * max(1, total_time)`` s.
TIME_AXIS_TOL = 1e-9
#: Most coefficients per piece in a plan file (degree 11; woodctl writes degree 5 at most).  A higher degree
#: would cost companion matrices of degree x degree per piece in the exact peak search.
MAX_PLAN_COEFFS = 12
#: Longest integer literal read from a plan file (more digits: not a float; refused, exit 2).
MAX_INT_DIGITS = 300


def parse_json_int(text: str) -> int | float:
    """``json.loads(parse_int=...)``: an integer, or inf for one too long for a float (refused later as non-finite).

    Avoids Python's int-string limit (a ``ValueError`` for 4300+ digits) and the ``OverflowError`` of
    converting a huge integer to a float.
    """
    digits = text.lstrip("-")
    if len(digits) > MAX_INT_DIGITS:
        return -math.inf if text.startswith("-") else math.inf
    return int(text)


def _bad_leaf(obj: Any, ndim: int) -> str | None:
    """Describe the first element of nested lists ``obj`` (depth ``ndim``) that is not a JSON number."""
    stack: list[tuple[Any, int]] = [(obj, ndim)]
    while stack:
        o, d = stack.pop()
        if d == 0:
            if isinstance(o, bool) or not isinstance(o, (int, float)):
                return f"must hold numbers only, got {o!r:.40}"
            if isinstance(o, int) and abs(o) >= 2**1023:
                return f"integer {str(o)[:20]}... too large for a float"
            continue
        if not isinstance(o, list):
            return f"must be a (rectangular) array of numbers with {ndim} dimensions, got {o!r:.40}"
        stack.extend((x, d - 1) for x in o)
    return None


def numbers(value: Any, ndim: int, fld: str, source: str) -> np.ndarray:
    """A plan-file array of ``ndim`` dimensions as floats; TaskError (exit 2) for anything but finite numbers.

    Parameters
    ----------
    value : object
        The parsed JSON value.
    ndim : int
        Expected dimensions.
    fld, source : str
        Field name and file, for the message.

    Returns
    -------
    ndarray of float, ``ndim`` dimensions
    """
    bad = _bad_leaf(value, ndim)
    if bad is not None:
        raise TaskError(f"{source}: {fld}: {bad}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise TaskError(f"{source}: {fld}: must be a (rectangular) array of numbers") from None
    if a.ndim != ndim:
        raise TaskError(f"{source}: {fld}: must have {ndim} dimensions, got {a.ndim}")
    if not np.all(np.isfinite(a)):
        raise TaskError(f"{source}: {fld}: contains NaN or inf")
    return a


def check_degree(coeffs: np.ndarray, source: str) -> None:
    """Refuse empty coefficient lists and more than ``MAX_PLAN_COEFFS`` coefficients per piece (exit 2)."""
    k = coeffs.shape[-1]
    if k < 1:
        raise TaskError(f"{source}: coefficients: empty coefficient lists (at least 1 per piece)")
    if k > MAX_PLAN_COEFFS:
        raise TaskError(
            f"{source}: coefficients: {k} per piece (degree {k - 1}); at most {MAX_PLAN_COEFFS} (degree "
            f"{MAX_PLAN_COEFFS - 1}) allowed"
        )


#: Largest path-point miss and break discontinuity (q, v, a) accepted by ``verify`` and ``stream``.
PATH_TOL = 1e-6


def path_problems(rep: Any) -> list[str]:
    """The exact limits' violations plus a missed path point or a discontinuity (``verify`` and ``stream`` alike).

    Parameters
    ----------
    rep : VerificationReport

    Returns
    -------
    list of str
        Empty when the plan passes.
    """
    problems = list(rep.violations)
    if not rep.waypoint_error <= PATH_TOL:
        problems.append(f"path points missed by {rep.waypoint_error:.3g} (at most {PATH_TOL:g})")
    if not rep.continuity_defect <= PATH_TOL:
        problems.append(f"discontinuous by {rep.continuity_defect:.3g} (at most {PATH_TOL:g})")
    return problems


def _unit(jt: Any, d: int) -> str:
    u = getattr(jt, "unit", "") or ""
    return "" if not u else f"{u}/s" if d == 1 else f"{u}/s^2"


def rest_violations(pp: Any, waypoint_times: np.ndarray, joints: Sequence[Any]) -> list[str]:
    """Why the plan cannot be followed from standstill over the checked interval (empty when it can).

    Parameters
    ----------
    pp : PiecewisePolynomial
        The plan's joints, ``J`` of them.
    waypoint_times : ndarray, shape (P,)
        Times of the path points, s; ``total_time`` is the last.
    joints : sequence of JointLimits, length J
        v_max and a_max set the rest tolerance.

    Returns
    -------
    list of str
        One line per problem naming the joint (or field), the value and the bound.
    """
    out: list[str] = []
    b0, b1 = float(pp.breaks[0]), float(pp.breaks[-1])
    total = float(waypoint_times[-1]) if waypoint_times.size else b1
    tol = TIME_AXIS_TOL * max(1.0, abs(total))
    if abs(b0) > tol:
        out.append(f"breaks start at {b0:.6g} s, must start at 0 s (the drives stand at the first point)")
    if abs(b1 - total) > tol:
        out.append(
            f"breaks end at {b1:.6g} s, must end at total_time = {total:.6g} s (the last waypoint_times); "
            "a part outside the checked interval would be streamed"
        )
    if waypoint_times.size:
        w0 = float(waypoint_times[0])
        if abs(w0) > tol:
            out.append(f"waypoint_times start at {w0:.6g} s, must start at 0 s")
        if np.any(np.diff(waypoint_times) < 0) or w0 < b0 - tol or total > b1 + tol:
            out.append(
                f"waypoint_times must increase inside the breaks [{b0:.6g}, {b1:.6g}] s, got "
                f"[{float(waypoint_times.min()):.6g}, {float(waypoint_times.max()):.6g}] s"
            )
    with np.errstate(all="ignore"):
        for nu, (kind, lim_of) in enumerate((("velocity", "v_max"), ("acceleration", "a_max")), start=1):
            ends = np.stack([pp(b0, nu), pp(b1, nu)])  # (2, J), exactly from the end pieces' coefficients
            for i, jt in enumerate(joints):
                bound = REST_TOL * float(getattr(jt, lim_of))
                for e, where in enumerate(("start", "end")):
                    val = float(ends[e, i])
                    if not abs(val) <= bound:
                        out.append(
                            f"joint {i + 1} ({jt.name}) {kind} at the {where} {val:.6g} {_unit(jt, nu)}, must be 0 "
                            f"(|{kind}| <= {bound:.3g} = {REST_TOL:g} x {lim_of}): a plan starts and ends at rest"
                        )
    return out
