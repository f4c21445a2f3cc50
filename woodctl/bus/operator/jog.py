"""Jog: setpoints produced per cycle by an acceleration-limited online generator, with a deadman and the range.

:class:`Jog` is a setpoint source of the STREAM phase (the interface of
:class:`~woodctl.bus.motion.setpoints.TableSetpoints`), so a jog runs in the cyclic loop with SYNC, RPDO, TPDO,
every watchdog and the controlled stops.  Commands come from any thread (a deque, taken at the next
cycle): ``select(i)``, ``step(delta)`` (m or rad), ``press(sign)`` (one key event of a continuous jog),
``stop()``, ``quit()``.  A continuous jog runs at the jog speed while key events keep coming; with none for
``deadman_s`` the axis ramps to standstill at the jog acceleration.  Per axis and cycle (``dt``, ``d = a dt``):

    v' = clip(v_want, lower, upper),  p' = p + v' dt
    upper = max(sqrt(2 a (U - p)) - a dt / 2, max(v - d, 0)),  lower likewise toward L

with ``v_want`` the wanted velocity limited to ``v +- d`` and ``|v'| <= v_jog``; ``U``/``L`` the range ends
END_MARGIN + one count inside (or a step's goal).  docs/executor.md ("Jog") proves that p never passes U: the first term
keeps the whole braking distance from v' within U, the second is braking at ``a``, always safe once the
first was.  Standard library only.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = ["Jog", "JogAxis", "DEADMAN_S", "END_MARGIN", "STEPS", "jog_velocity"]

#: no key event for this long stops a continuous jog (ramps to standstill), s
DEADMAN_S = 0.15
#: a jog stops this far inside a range end, m or rad (plus one count): room for the drive's servo
#: overshoot past its last setpoint (4 um measured with the simulated drive, tests/test_jog.py)
END_MARGIN = 1e-4
#: step increments offered by the terminal, m or rad (0.1 / 1 / 10 mm or mrad)
STEPS = (1e-4, 1e-3, 1e-2)


@dataclass(frozen=True)
class JogAxis:
    """One axis of a jog: counts per unit, the range (m or rad) and the jog's speed and acceleration."""

    name: str
    counts_per_unit: float
    lo: float
    hi: float
    v_jog: float
    a_jog: float


def jog_velocity(p: float, v: float, v_want: float, U: float, L: float, v_jog: float, a: float, dt: float) -> float:
    """The next cycle's velocity (see the module docstring); ``p`` and the result in units, units/s."""
    d = a * dt
    w = min(max(v_want, v - d, -v_jog), v + d, v_jog)
    cap_u = math.sqrt(2.0 * a * max(U - p, 0.0)) - 0.5 * d
    cap_l = math.sqrt(2.0 * a * max(p - L, 0.0)) - 0.5 * d
    upper = max(cap_u, max(v - d, 0.0))
    lower = min(-cap_l, min(v + d, 0.0))
    return min(max(w, lower), upper)


class Jog:
    """The jog's setpoint source and its command mailbox.

    Parameters
    ----------
    start_counts : sequence of int
        Where the axes stand (counts).
    axes : sequence of JogAxis
    cycle_s : float
    deadman_s : float
        A continuous jog stops this long after its last key event: in cycles, and in ``clock`` time (the
        first of the two; missed cycles do not stretch it).
    clock : callable
        Monotonic time, s (the key events are stamped with it).
    """

    def __init__(
        self,
        start_counts: Sequence[int],
        axes: Sequence[JogAxis],
        cycle_s: float,
        deadman_s: float = DEADMAN_S,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.axes = list(axes)
        self.n_axes = len(self.axes)
        self.n_rows = 1
        self.dt = float(cycle_s)
        self.deadman_cycles = max(1, math.ceil(deadman_s / cycle_s - 1e-9))
        self.deadman_s = float(deadman_s)
        self.clock = clock
        self.key_t = [-math.inf] * len(axes)
        self.now = 0.0
        self.p = [c / a.counts_per_unit for c, a in zip(start_counts, self.axes, strict=True)]
        self.v = [0.0] * self.n_axes
        self.counts = [int(c) for c in start_counts]
        self.commands: collections.deque[tuple[str, float, float]] = collections.deque()
        self.selected = 0
        self.goal: list[float | None] = [None] * self.n_axes
        self.sign = [0.0] * self.n_axes
        self.key_k = [0] * self.n_axes
        self.k = 0
        self.quitting = False
        self.log: list[tuple[int, str, float]] = []  # (cycle, command, value) as applied
        self.margin = [END_MARGIN + 1.0 / a.counts_per_unit for a in self.axes]

    # ------------------------------------------------------------------ commands (any thread)
    def select(self, i: int) -> None:
        """Jog joint ``i`` (0-based) from now on."""
        self.commands.append(("select", float(i), 0.0))

    def step(self, delta: float) -> None:
        """Move the selected joint by ``delta`` (m or rad), stopping at the range end."""
        self.commands.append(("step", float(delta), 0.0))

    def press(self, sign: float) -> None:
        """One key event of a continuous jog of the selected joint (+1 or -1)."""
        self.commands.append(("press", math.copysign(1.0, sign), self.clock()))

    def stop(self) -> None:
        """Ramp every axis to standstill."""
        self.commands.append(("stop", 0.0, 0.0))

    def quit(self) -> None:
        """Ramp to standstill, then end the jog (the brake-safe end follows)."""
        self.commands.append(("quit", 0.0, 0.0))

    @property
    def moving(self) -> bool:
        """Whether any axis moves."""
        return any(v != 0.0 for v in self.v)

    # ------------------------------------------------------------------ setpoint source (the loop's thread)
    def first(self, out: list[int]) -> None:
        """Where the axes stand (counts) into ``out``."""
        for i in range(self.n_axes):
            out[i] = self.counts[i]

    def start(self) -> None:
        """Streaming starts."""
        self.k = 0

    def final(self, out: list[int]) -> None:
        """The last setpoint into ``out``."""
        self.first(out)

    def advance(self, out: list[int]) -> bool:
        """One cycle: take the commands, step every axis, write the counts; False once quit and still."""
        self.k += 1
        self.now = self.clock()
        while self.commands:
            self._apply(*self.commands.popleft())
        for i, ax in enumerate(self.axes):
            self._axis(i, ax)
            out[i] = self.counts[i]
        return not (self.quitting and not self.moving)

    def _apply(self, cmd: str, value: float, t: float) -> None:
        i = self.selected
        if cmd == "select" and 0 <= int(value) < self.n_axes:
            self.sign[i], self.goal[i] = 0.0, None
            self.selected = int(value)
        elif cmd == "step" and not self.quitting:
            ax, m = self.axes[i], self.margin[i]
            g0 = self.goal[i]
            base = g0 if g0 is not None else self.p[i]
            self.goal[i] = min(max(base + value, ax.lo + m), ax.hi - m)
            self.sign[i] = 0.0
        elif cmd == "press" and not self.quitting:
            self.sign[i], self.goal[i], self.key_k[i], self.key_t[i] = value, None, self.k, t
        elif cmd in ("stop", "quit"):
            self.sign = [0.0] * self.n_axes
            self.goal = [None] * self.n_axes
            self.quitting = self.quitting or cmd == "quit"
        else:
            return
        self.log.append((self.k, cmd, value))

    def _axis(self, i: int, ax: JogAxis) -> None:
        one = 1.0 / ax.counts_per_unit
        U, L = ax.hi - self.margin[i], ax.lo + self.margin[i]
        p, v, g = self.p[i], self.v[i], self.goal[i]
        want = 0.0
        if g is not None:
            want = math.copysign(ax.v_jog, g - p) if abs(g - p) > 0.5 * one else 0.0
            U, L = (min(U, g), L) if g >= p else (U, max(L, g))
        elif (
            self.sign[i] and self.k - self.key_k[i] < self.deadman_cycles and self.now - self.key_t[i] < self.deadman_s
        ):
            want = self.sign[i] * ax.v_jog
        v2 = jog_velocity(p, v, want, U, L, ax.v_jog, ax.a_jog, self.dt)
        if g is not None and v2 == 0.0 and v == 0.0 and abs(g - p) <= 0.5 * one:
            self.goal[i] = None  # the step is done
        self.v[i] = v2
        self.p[i] = p + v2 * self.dt
        self.counts[i] = round(self.p[i] * ax.counts_per_unit)
