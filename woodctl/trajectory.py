"""The plan result object, its JSON file (``woodctl.plan/1``) and exact verification.

A :class:`Plan` is a piecewise polynomial per joint plus what produced it.
Its peaks and its feasibility are always recomputed from the polynomial
coefficients (roots, never samples): a plan file whose ``peaks`` or
``feasible`` fields were edited by hand is judged by its coefficients.

Only numpy is imported here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .base.inputs import JSON_STRINGS, check_nesting, read_capped
from .base.methods import METHODS, PLAN_MODES
from .base.outputs import write_text
from .base.tolerance import RANGE_TOL, REL_TOL
from .errors import LimitExcess, TaskError
from .planchecks import check_degree, numbers, parse_json_int, rest_violations
from .spline import PiecewisePolynomial

__all__ = ["Plan", "JointLimits", "VerificationReport", "FORMAT", "REL_TOL", "RANGE_TOL", "limits_of"]

FORMAT = "woodctl.plan/1"
#: Largest plan file read, bytes (a 256-point jerk plan is a few MB; docs/inputs.md).
MAX_PLAN_BYTES = 64 << 20
#: Deepest nesting of a plan file (the coefficients are 3 deep, ``info`` a few more).
MAX_PLAN_NESTING = 64


@dataclass(frozen=True)
class JointLimits:
    """Name, drive limits and travel range of one joint (SI units).

    ``j_max`` and ``range`` may be None (unknown: not checked).  ``unit`` is
    ``"m"`` or ``"rad"`` (``""`` when unknown).
    """

    name: str
    v_max: float
    a_max: float
    j_max: float | None = None
    range: tuple[float, float] | None = None
    unit: str = ""


@dataclass(frozen=True)
class VerificationReport:
    """Exact peaks and position extremes against limits and ranges.

    Attributes
    ----------
    joints : tuple of JointLimits, length J
        The limits checked against (the task's when one was given).
    peaks : ndarray, shape (J, 3)
        Max |v|, |a|, |j| per joint.
    ratios : ndarray, shape (J, 3)
        Peak divided by limit (NaN where no limit).
    position : ndarray, shape (J, 2)
        Exact smallest and largest position per joint.
    excess : tuple of LimitExcess
        Every exceeded limit or range end, with its figures.
    violations : list of str
        One readable line per exceeded limit (``excess`` described), plus
        non-finite coefficients (empty when feasible).
    waypoint_error : float
        Largest distance between the plan at ``waypoint_times`` and ``waypoints``.
    continuity_defect : float
        Largest jump of q, v or a at an interior break.
    """

    joints: tuple[JointLimits, ...]
    peaks: np.ndarray
    ratios: np.ndarray
    position: np.ndarray
    excess: tuple[LimitExcess, ...]
    violations: list[str]
    waypoint_error: float
    continuity_defect: float

    @property
    def feasible(self) -> bool:
        """True when no exact peak exceeds its limit and no joint leaves its range."""
        return not self.violations

    @property
    def finite(self) -> bool:
        """True when every peak and position extreme is a finite number (no overflowing coefficients)."""
        return bool(np.all(np.isfinite(self.peaks)) and np.all(np.isfinite(self.position)))


def _excess(joints: Sequence[JointLimits], pk: np.ndarray, pos: np.ndarray) -> list[LimitExcess]:
    """Every limit of ``joints`` that the peaks ``pk`` (J, 3) or the positions ``pos`` (J, 2) exceed."""
    out = []
    for i, jt in enumerate(joints):
        for k, (name, lim) in enumerate((("v_max", jt.v_max), ("a_max", jt.a_max), ("j_max", jt.j_max))):
            if lim is not None and pk[i, k] > lim * (1.0 + REL_TOL):
                out.append(LimitExcess(i, jt.name, name, float(pk[i, k]), float(lim), jt.unit))
        if jt.range is not None:
            lo, hi = jt.range
            tol = RANGE_TOL * max(1.0, hi - lo)
            if pos[i, 0] < lo - tol:
                out.append(LimitExcess(i, jt.name, "range_min", float(pos[i, 0]), float(lo), jt.unit))
            if pos[i, 1] > hi + tol:
                out.append(LimitExcess(i, jt.name, "range_max", float(pos[i, 1]), float(hi), jt.unit))
    return out


@dataclass
class Plan:
    """A planned trajectory (the plan file and the Python API: docs/design.md, sections 4.2 and 4.5).

    Attributes
    ----------
    pp : PiecewisePolynomial
        Joint trajectories, ``J`` joints, ``M`` pieces.
    joints : tuple of JointLimits, length J
    waypoints : ndarray, shape (P, J)
    waypoint_times : ndarray, shape (P,)
        Times at which each path point is passed, s (first 0, last total).
    method, mode : str
    per_joint : list of dict, optional
        Per-joint results (``segment_times``, ``total_time``), per-joint mode only.
    info : dict
        Free-form extra information (optimizer statistics, solver output).
    """

    pp: PiecewisePolynomial
    joints: tuple[JointLimits, ...]
    waypoints: np.ndarray
    waypoint_times: np.ndarray
    method: str = "fixed"
    mode: str = "fixed"
    per_joint: list[dict[str, Any]] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    source: str = "<plan>"

    # -- derived ---------------------------------------------------------
    @property
    def breaks(self) -> np.ndarray:
        """Piece boundaries, shape (M+1,), s."""
        return self.pp.breaks

    @property
    def coefficients(self) -> np.ndarray:
        """Ascending local power coefficients, shape (J, M, K)."""
        return self.pp.coeffs

    @property
    def segment_times(self) -> np.ndarray:
        """Durations between consecutive path points, shape (P-1,), s."""
        return np.diff(self.waypoint_times)

    @property
    def total_time(self) -> float:
        """Total duration, s."""
        return float(self.waypoint_times[-1] - self.waypoint_times[0])

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.joints)

    def verify(self, task: Any = None) -> VerificationReport:
        """Exact check of every joint's peaks and positions against its limits and range.

        Parameters
        ----------
        task : woodctl.task.Task, optional
            The machine the plan runs on: its limits and ranges are used (the
            copy inside the plan is informational).  Its joint count and names
            must match the plan's.  Without it, the plan's own limits (and
            ranges, when the plan file has them) are used.

        Raises
        ------
        TaskError
            (exit 2) the task's joints differ from the plan's in number or names.
        """
        joints = self.joints if task is None else self.limits_for(task)
        with np.errstate(all="ignore"):
            pk = self.pp.peaks(3)
            pos = self.pp.position_range()
            lim = np.array([[j.v_max, j.a_max, np.nan if j.j_max is None else j.j_max] for j in joints])
            ratios = pk / lim
            excess = _excess(joints, pk, pos)
            viol = [e.describe() for e in excess]
            for i, jt in enumerate(joints):
                if not (np.all(np.isfinite(pk[i])) and np.all(np.isfinite(pos[i]))):
                    viol.append(f"joint {i + 1} ({jt.name}) has non-finite coefficients")
            viol += rest_violations(self.pp, self.waypoint_times, joints)
            wp_err = float(np.abs(self.pp(self.waypoint_times) - self.waypoints).max())
            cont = float(self.pp.continuity_defect(2).max()) if self.pp.coeffs.shape[1] > 1 else 0.0
        return VerificationReport(joints, pk, ratios, pos, tuple(excess), viol, wp_err, cont)

    def limits_for(self, task: Any) -> tuple[JointLimits, ...]:
        """The task's joint limits and ranges, after checking that its joints are the plan's (count, names).

        Raises
        ------
        TaskError
            (exit 2) naming the task file, ``robot.joints`` and the mismatch.
        """
        names = [j.name for j in self.joints]
        tnames = [j.name for j in task.joints]
        if len(tnames) != len(names):
            raise TaskError(f"{task.source}: robot.joints: {len(tnames)} joints, plan {self.source} has {len(names)}")
        if tnames != names:
            raise TaskError(
                f"{task.source}: robot.joints: names {', '.join(tnames)} differ from plan "
                f"{self.source}'s {', '.join(names)}"
            )
        return limits_of(task.joints)

    @property
    def peaks(self) -> list[dict[str, float]]:
        """Exact peaks per joint as ``[{velocity, acceleration, jerk, position_min, position_max}]``."""
        with np.errstate(all="ignore"):
            return _peaks_dicts(self.pp.peaks(3), self.pp.position_range())

    @property
    def feasible(self) -> bool:
        """Exact feasibility (see :meth:`verify`)."""
        return self.verify().feasible

    def sample(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``t``.

        Parameters
        ----------
        t : float or ndarray, shape (N,)
            Seconds from the start; clamped to ``[0, total_time]``.

        Returns
        -------
        q, qd, qdd : ndarray, shape (J,) for scalar t, else (N, J)
        """
        return self.pp(t, 0), self.pp(t, 1), self.pp(t, 2)

    # -- JSON ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``woodctl.plan/1`` document as a dict."""
        rep = self.verify()
        d: dict[str, Any] = {
            "format": FORMAT,
            "method": self.method,
            "mode": self.mode,
            "joints": [_joint_dict(j) for j in self.joints],
            "waypoints": self.waypoints.tolist(),
            "waypoint_times": self.waypoint_times.tolist(),
            "breaks": self.breaks.tolist(),
            "coefficients": self.coefficients.tolist(),
            "segment_times": self.segment_times.tolist(),
            "total_time": self.total_time,
            "peaks": _peaks_dicts(rep.peaks, rep.position),
            "feasible": rep.feasible,
        }
        if self.per_joint is not None:
            d["per_joint"] = self.per_joint
        if self.info:
            d["info"] = self.info
        return d

    def to_json(self, path: str | Path, flag: str = "plan file") -> None:
        """Write the plan file atomically (a failure leaves the old file or none, never a partial one).

        Raises
        ------
        UsageError
            (exit 2) the file cannot be written; ``flag`` names it in the message.
        """
        write_text(path, json.dumps(self.to_dict(), indent=1, default=_json_default) + "\n", flag)

    @classmethod
    def from_dict(cls, d: Any, source: str = "<plan>") -> Plan:
        """Validate a ``woodctl.plan/1`` document; :class:`TaskError` names the field."""

        def fail(fld: str, msg: str) -> TaskError:
            return TaskError(f"{source}: {fld}: {msg}")

        if not isinstance(d, dict):
            raise fail("<root>", "must be a JSON object")
        if d.get("format") != FORMAT:
            raise fail("format", f"must be {FORMAT!r}, got {d.get('format')!r}")
        for key in ("joints", "waypoints", "waypoint_times", "breaks", "coefficients"):
            if key not in d:
                raise fail(key, "missing")
        joints_raw = d["joints"]
        if not isinstance(joints_raw, list) or not joints_raw:
            raise fail("joints", "must be a non-empty list")
        joints = []
        for i, j in enumerate(joints_raw):
            if not isinstance(j, dict):
                raise fail(f"joints[{i}]", "must be an object")
            vals: dict[str, float | None] = {}
            for k in ("v_max", "a_max", "j_max"):
                v = j.get(k)
                if v is None and k == "j_max":
                    vals[k] = None
                    continue
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                    raise fail(f"joints[{i}].{k}", f"must be a finite number > 0, got {v!r}")
                vals[k] = float(v)
            rng = j.get("range")
            if rng is not None:
                if (
                    not isinstance(rng, list)
                    or len(rng) != 2
                    or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in rng)
                    or not rng[0] < rng[1]
                ):
                    raise fail(f"joints[{i}].range", f"must be [lower, upper] with finite lower < upper, got {rng!r}")
                rng = (float(rng[0]), float(rng[1]))
            unit = j.get("unit", "")
            if unit not in ("", "m", "rad"):
                raise fail(f"joints[{i}].unit", f"must be 'm' or 'rad', got {unit!r}")
            joints.append(
                JointLimits(
                    str(j.get("name", f"J{i + 1}")),
                    float(vals["v_max"] or 0.0),
                    float(vals["a_max"] or 0.0),
                    vals["j_max"],
                    rng,
                    unit,
                )
            )
        J = len(joints)

        def arr(key: str, ndim: int) -> np.ndarray:
            return numbers(d[key], ndim, key, source)

        breaks = arr("breaks", 1)
        coeffs = arr("coefficients", 3)
        wp = arr("waypoints", 2)
        wpt = arr("waypoint_times", 1)
        if breaks.size < 2 or not np.all(np.diff(breaks) > 0):
            raise fail("breaks", "must be strictly increasing with at least 2 entries")
        check_degree(coeffs, source)
        if coeffs.shape[0] != J or coeffs.shape[1] != breaks.size - 1:
            raise fail("coefficients", f"shape {coeffs.shape} does not match {J} joints x {breaks.size - 1} pieces")
        if wp.shape[1] != J or wp.shape[0] != wpt.size:
            raise fail("waypoints", f"shape {wp.shape} does not match {J} joints and {wpt.size} waypoint_times")
        method = d.get("method", "fixed")
        mode = d.get("mode", "fixed")
        if method not in METHODS:
            raise fail("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
        if mode not in PLAN_MODES:
            raise fail("mode", f"must be one of {', '.join(PLAN_MODES)}, got {mode!r}")
        return cls(
            PiecewisePolynomial(breaks, coeffs),
            tuple(joints),
            wp,
            wpt,
            method,
            mode,
            d.get("per_joint"),
            d.get("info", {}) or {},
            source,
        )

    @classmethod
    def from_json(cls, path: str | Path) -> Plan:
        """Read and validate a plan file (at most ``MAX_PLAN_BYTES``, nested at most ``MAX_PLAN_NESTING`` deep)."""
        p = Path(path)
        raw = read_capped(p, MAX_PLAN_BYTES, "plan file")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise TaskError(f"{p}: not a UTF-8 text file") from None
        check_nesting(text, JSON_STRINGS, MAX_PLAN_NESTING, str(p))
        try:
            d = json.loads(text, parse_int=parse_json_int)
        except json.JSONDecodeError as exc:
            raise TaskError(f"{p}: malformed JSON ({exc.msg} at line {exc.lineno})") from None
        except RecursionError:
            raise TaskError(f"{p}: malformed JSON (nested too deeply)") from None
        return cls.from_dict(d, source=str(p))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def limits_of(joints: Sequence[Any]) -> tuple[JointLimits, ...]:
    """JointLimits from task joints (name, v_max, a_max, j_max, range and unit)."""
    return tuple(
        JointLimits(
            j.name,
            float(j.v_max),
            float(j.a_max),
            None if j.j_max is None else float(j.j_max),
            (float(j.range[0]), float(j.range[1])),
            j.unit,
        )
        for j in joints
    )


def _joint_dict(j: JointLimits) -> dict[str, Any]:
    d: dict[str, Any] = {"name": j.name, "v_max": j.v_max, "a_max": j.a_max, "j_max": j.j_max}
    if j.range is not None:
        d["range"] = list(j.range)
    if j.unit:
        d["unit"] = j.unit
    return d


def _peaks_dicts(pk: np.ndarray, pos: np.ndarray) -> list[dict[str, float]]:
    return [
        {
            "velocity": float(p[0]),
            "acceleration": float(p[1]),
            "jerk": float(p[2]),
            "position_min": float(x[0]),
            "position_max": float(x[1]),
        }
        for p, x in zip(pk, pos, strict=True)
    ]
