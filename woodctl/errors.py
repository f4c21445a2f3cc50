"""The woodctl error hierarchy.

Every error the package raises on purpose derives from :class:`WoodctlError`
and carries the process exit code (docs/design.md, section 4.4) in ``exit_code``.  Each
subclass also derives from the builtin exception a Python caller would expect
(``ValueError`` for bad input, ``RuntimeError`` for run-time faults), so
``except ValueError`` keeps working for library users.

Messages are one line and name the file, field or flag and the offending value.
A limit that a trajectory exceeds is described by :class:`LimitExcess`, whose
:meth:`~LimitExcess.describe` is the one formatter of "joint N (name) ... over
its limit" used everywhere.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass


class WoodctlError(Exception):
    """Root of all woodctl errors.  ``exit_code`` is the CLI exit status."""

    exit_code: int = 1


class TaskError(WoodctlError, ValueError):
    """Bad input in a task or plan file (field, value, unreachable pose): exit 2."""

    exit_code = 2


class UsageError(WoodctlError, ValueError):
    """Bad command-line flag or API argument: exit 2."""

    exit_code = 2


class VerificationError(WoodctlError):
    """A plan violates its limits under the exact check: exit 1.

    ``excess`` holds the limits exceeded, as :class:`LimitExcess` records (may be empty).
    """

    exit_code = 1

    def __init__(self, message: str, excess: tuple[LimitExcess, ...] = ()):
        super().__init__(message)
        self.excess = tuple(excess)


class InfeasibleError(WoodctlError, RuntimeError):
    """No plan inside the bounds meets the limits (or a solver failed): exit 3."""

    exit_code = 3


class BusError(WoodctlError, RuntimeError):
    """A fault while streaming, reported after a controlled stop: exit 4."""

    exit_code = 4


class Interrupted(WoodctlError, RuntimeError):
    """SIGINT/SIGTERM while streaming, reported after a controlled stop: exit 130."""

    exit_code = 130


#: Limits a trajectory can exceed, with their quantity name and unit suffix.
LIMIT_KINDS = {
    "v_max": ("velocity", "/s"),
    "a_max": ("acceleration", "/s^2"),
    "j_max": ("jerk", "/s^3"),
    "range_min": ("position", ""),
    "range_max": ("position", ""),
}


@dataclass(frozen=True)
class LimitExcess:
    """One exceeded limit of one joint.

    Attributes
    ----------
    joint : int
        Joint index, 0-based (printed 1-based).
    name : str
        Joint name.
    limit : str
        One of ``v_max, a_max, j_max, range_min, range_max``.
    value : float
        The exact peak (|v|, |a|, |j|) or position extreme (min for
        ``range_min``, max for ``range_max``), joint units (m or rad based).
    bound : float
        The limit or the range end.
    unit : str
        ``"m"`` or ``"rad"`` (or ``""`` when unknown).
    """

    joint: int
    name: str
    limit: str
    value: float
    bound: float
    unit: str = ""

    @property
    def ratio(self) -> float:
        """Peak over limit (v, a, j); for a range end, 1 + overshoot / range-end magnitude (>= 1 when out)."""
        if self.limit.startswith("range"):
            over = self.overshoot
            return 1.0 + over / max(abs(self.bound), 1e-300) if over else 1.0
        return self.value / self.bound

    @property
    def overshoot(self) -> float:
        """How far beyond the limit, joint units (>= 0)."""
        if self.limit == "range_min":
            return max(0.0, self.bound - self.value)
        return max(0.0, self.value - self.bound)

    def describe(self) -> str:
        """One line: ``joint 2 (Z) velocity peak 0.61 m/s exceeds limit 0.6 m/s (1.67 % over)``."""
        qty, suffix = LIMIT_KINDS[self.limit]
        u = self.unit + suffix
        head = f"joint {self.joint + 1} ({self.name})"
        if self.limit == "range_min":
            return (
                f"{head} position goes down to {self.value:.6g} {self.unit}, below its range's lower end "
                f"{self.bound:.6g} {self.unit} (by {self.overshoot:.3g} {self.unit})"
            )
        if self.limit == "range_max":
            return (
                f"{head} position goes up to {self.value:.6g} {self.unit}, above its range's upper end "
                f"{self.bound:.6g} {self.unit} (by {self.overshoot:.3g} {self.unit})"
            )
        with contextlib.suppress(ZeroDivisionError, OverflowError):
            over = 100 * (self.ratio - 1)
            if math.isfinite(over):
                return f"{head} {qty} peak {self.value:.6g} {u} exceeds limit {self.bound:.6g} {u} ({over:.3g} % over)"
        return f"{head} {qty} peak {self.value:.6g} {u} exceeds limit {self.bound:.6g} {u} (by a factor over 1e300)"

    __str__ = describe


def one_line(text: object) -> str:
    """Collapse a message to a single line (for stderr)."""
    return " ".join(str(text).split())
