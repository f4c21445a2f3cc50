"""Closed-loop position response of one simulated servo axis.

Model (continuous time, position ``x``, velocity ``x'``)::

    x'' = wn**2 * (r - x) + 2*zeta*wn * (k_ff * v_ff - x')

``r`` is the target position and ``v_ff`` the velocity feed-forward a CSP drive
derives from consecutive targets, ``(r_k - r_{k-1}) / T``.  Without
feed-forward (``k_ff = 0``) the response to ``r`` is the standard second-order
low pass ``wn**2 / (s**2 + 2 zeta wn s + wn**2)``; with ``k_ff = 1`` a ramp is
followed without steady-state lag (relative to the held target).  DC gain is 1.

Both inputs are held over one cycle (what a drive sees between two SYNCs), so
the model is discretised once with ``control.c2d(..., method="zoh")`` (exact
for piecewise-constant inputs) and then stepped with plain float arithmetic:
two multiply-adds per state, about a microsecond per step.  python-control is
imported only here (it pulls in scipy); the executor never imports this module.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

__all__ = ["ServoParams", "ServoModel"]


@dataclass(frozen=True)
class ServoParams:
    """Closed-loop servo parameters.

    Attributes
    ----------
    wn : float
        Natural frequency of the position loop, rad/s (default 2*pi*40).
    zeta : float
        Damping ratio, 0 < zeta (default 0.9).
    k_ff : float
        Velocity feed-forward gain, 0..1 (default 1).
    """

    wn: float = 2 * math.pi * 40.0
    zeta: float = 0.9
    k_ff: float = 1.0

    def __post_init__(self) -> None:
        from ..errors import UsageError

        if not (math.isfinite(self.wn) and self.wn > 0):
            raise UsageError(f"servo wn: must be > 0 rad/s, got {self.wn!r}")
        if not (math.isfinite(self.zeta) and self.zeta > 0):
            raise UsageError(f"servo zeta: must be > 0, got {self.zeta!r}")
        if not (math.isfinite(self.k_ff) and 0.0 <= self.k_ff <= 1.0):
            raise UsageError(f"servo k_ff: must be in [0, 1], got {self.k_ff!r}")


@functools.lru_cache(maxsize=32)
def _discretise(params: ServoParams, dt: float) -> tuple[float, ...]:
    """(a00, a01, a10, a11, b00, b01, b10, b11) of the ZOH discretisation at ``dt``."""
    import control  # heavy (scipy); only the simulation needs it

    wn, z = params.wn, params.zeta
    a = [[0.0, 1.0], [-wn * wn, -2.0 * z * wn]]
    b = [[0.0, 0.0], [wn * wn, 2.0 * z * wn * params.k_ff]]  # inputs: r, v_ff
    c = [[1.0, 0.0], [0.0, 1.0]]
    d = [[0.0, 0.0], [0.0, 0.0]]
    sysd = control.c2d(control.ss(a, b, c, d), dt, method="zoh")
    ad = [[float(v) for v in row] for row in sysd.A]
    bd = [[float(v) for v in row] for row in sysd.B]
    return (ad[0][0], ad[0][1], ad[1][0], ad[1][1], bd[0][0], bd[0][1], bd[1][0], bd[1][1])


class ServoModel:
    """One axis, stepped once per cycle.  Units are whatever ``r`` is in (counts here).

    Parameters
    ----------
    params : ServoParams
    dt : float
        Cycle (interpolation period), s.
    position : float
        Initial position (at rest).

    Attributes
    ----------
    position, velocity : float
        State at the last step (units, units/s).
    target, v_ff : float
        Inputs held over the current cycle.
    """

    __slots__ = ("_m", "dt", "params", "position", "target", "v_ff", "velocity")

    def __init__(self, params: ServoParams, dt: float, position: float = 0.0) -> None:
        self.params = params
        self.dt = 0.0
        self._m: tuple[float, ...] = ()
        self.set_dt(dt)
        self.reset(position)

    def set_dt(self, dt: float) -> None:
        """Re-discretise for a new cycle ``dt`` (s); a no-op when unchanged."""
        if not (math.isfinite(dt) and dt > 0):
            from ..errors import UsageError

            raise UsageError(f"servo cycle: must be > 0 s, got {dt!r}")
        if dt != self.dt:
            self._m = _discretise(self.params, dt)
            self.dt = dt

    def reset(self, position: float, velocity: float = 0.0) -> None:
        """Set the state and hold ``position`` as target (no feed-forward)."""
        self.position = float(position)
        self.velocity = float(velocity)
        self.target = self.position
        self.v_ff = 0.0

    def set_target(self, target: float) -> None:
        """Hold ``target`` over the next cycle; v_ff from the previous target."""
        self.v_ff = (target - self.target) / self.dt
        self.target = target

    def advance(self) -> float:
        """Advance one cycle with the held inputs; returns the new position."""
        a00, a01, a10, a11, b00, b01, b10, b11 = self._m
        x, v, r, f = self.position, self.velocity, self.target, self.v_ff
        self.position = a00 * x + a01 * v + b00 * r + b01 * f
        self.velocity = a10 * x + a11 * v + b10 * r + b11 * f
        return self.position
