"""CiA 402 homing mode (0x6060 = 6) of a simulated axis: the methods, the motion, the home event.

The drive starts homing on the rising edge of controlword bit 4 in OPERATION
ENABLED with mode 6, moves the axis itself (it ignores 0x607A) at 0x6099:1
(switch search) and 0x6099:2 (zero search) with 0x609A, and at the home event
sets the encoder so that the event position reads the home offset 0x607C; then
it returns to the event position and reports statusword bit 12 (homing
attained) with bit 10 (target reached).  A search that hits a limit switch it
does not home on, or travels farther than ``max_travel``, stops and reports
bit 13 (homing error) with an EMCY (:data:`EMCY_HOMING`).

Methods (CiA 402; :data:`METHODS`): every switch method is "leave the switch
in one direction, then find its edge moving in the final direction":
``(signal, state before the edge, final direction, index)``.  1: negative limit
switch, then the first index mark to its right; 2: positive limit switch, then
the first index to its left; 3/4: positive home switch, edge approached moving
negative (3) or positive (4), then the next index; 5/6: negative home switch,
approached positive (5) or negative (6), then the index; 17/18: the limit
switch edges of 1/2 without the index; 19-22: the home switch edges of 3-6
without the index; 35 and 37: the current position.  ``docs/sim.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from .servo import ServoModel
from .switches import Switches

__all__ = [
    "METHODS",
    "SUPPORTED",
    "HomingParams",
    "HomingEngine",
    "homing_cycle",
    "homing_status",
    "EMCY_HOMING",
    "EMCY_LIMIT_SWITCH",
    "SW_HOMING_ATTAINED",
    "SW_HOMING_ERROR",
]

#: statusword bits in mode 6 (CiA 402)
SW_HOMING_ATTAINED = 1 << 12
SW_HOMING_ERROR = 1 << 13
SW_TARGET_REACHED = 1 << 10
#: EMCY of a failed homing (manufacturer-specific error code of the simulated drive)
EMCY_HOMING = 0xFF10

#: method -> (signal, signal state before the edge, final direction, index mark after the edge)
METHODS: dict[int, tuple[str, bool, int, bool]] = {
    1: ("neg", True, +1, True),
    2: ("pos", True, -1, True),
    3: ("home", True, -1, True),
    4: ("home", False, +1, True),
    5: ("home", True, +1, True),
    6: ("home", False, -1, True),
    17: ("neg", True, +1, False),
    18: ("pos", True, -1, False),
    19: ("home", True, -1, False),
    20: ("home", False, +1, False),
    21: ("home", True, +1, False),
    22: ("home", False, -1, False),
}
CURRENT_POSITION = (35, 37)
SUPPORTED = tuple(sorted((*METHODS, *CURRENT_POSITION)))
_SEARCH = ("fast", "slow", "index")


@dataclass(frozen=True)
class HomingParams:
    """0x6098 method, 0x6099:1/2 speeds (counts/s), 0x609A acceleration (counts/s^2), 0x607C offset (counts)."""

    method: int = 35
    speed_switch: float = 0.0
    speed_zero: float = 0.0
    accel: float = 0.0
    offset: int = 0


class HomingEngine:
    """One homing run of an axis; :meth:`step` once per SYNC while it runs.

    The engine commands the servo model (encoder counts) with a velocity ramp and watches the switches at the
    actual (physical) position; the exact edge or index position is the switch's own, not the sample's.
    """

    def __init__(self, switches: Switches, params: HomingParams, model: ServoModel, max_travel: float) -> None:
        self.sw = switches
        self.p = params
        position = model.position
        self.cmd = float(position)  # commanded position, encoder counts
        self.v = 0.0
        self.stage = "idle"
        self.attained = False
        self.error: str | None = None
        self.event: float | None = None  # physical position of the home event
        self.event_dir = 0  # direction of motion at the home event (0: standing)
        self.max_travel = max_travel
        self._start_phys = switches.physical(position)
        self._dir = 0
        self._prev = self._start_phys
        if params.method in CURRENT_POSITION:
            self._event(model, self._start_phys)
            self.stage = "done"
            return
        spec = METHODS.get(params.method)
        if spec is None:
            self._fail(f"method {params.method} not supported")
            return
        if params.speed_switch <= 0 or params.speed_zero <= 0 or params.accel <= 0:
            self._fail("homing speeds and acceleration must be > 0")
            return
        signal, before, final, _index = spec
        in_before = switches.signal(signal, self._start_phys) == before
        self.stage = "slow" if in_before else "fast"
        self._dir = final if in_before else -final

    @property
    def running(self) -> bool:
        """True until attained or failed."""
        return not self.attained and self.error is None

    def status_bits(self) -> int:
        """Statusword bits 10, 12, 13 in mode 6."""
        if self.error is not None:
            return SW_HOMING_ERROR | (SW_TARGET_REACHED if self.v == 0 else 0)
        if self.attained:
            return SW_HOMING_ATTAINED | SW_TARGET_REACHED
        return 0

    def _fail(self, why: str) -> None:
        self.error = why
        self.stage = "stopping"

    def _ramp(self, v_goal: float, dt: float) -> None:
        dv = self.p.accel * dt
        self.v = min(self.v + dv, v_goal) if v_goal > self.v else max(self.v - dv, v_goal)
        self.cmd += self.v * dt

    def step(self, model: ServoModel, dt: float) -> None:
        """One cycle: move the commanded position, advance ``model`` (a ServoModel), detect the events."""
        m = model
        st = self.stage
        if st == "done":
            pass
        elif st in _SEARCH:
            speed = self.p.speed_switch if st == "fast" else self.p.speed_zero
            self._ramp(self._dir * speed, dt)
        elif st in ("reverse", "decel", "stopping"):
            self._ramp(0.0, dt)
            if self.v == 0.0 and st == "reverse":
                self.stage, self._dir = "slow", METHODS[self.p.method][2]
            elif self.v == 0.0 and st == "decel":
                self.stage = "return"
        elif st == "return":
            self._return(dt)
        m.set_target(self.cmd)
        m.advance()
        phys = self.sw.physical(m.position)
        self.sw.index_seen = self.sw.index_between(self._prev, phys) is not None
        if self.running and st in (*_SEARCH, "reverse"):
            self._detect(m, self._prev, phys)
        if self.stage == "done" and self.error is None:
            self._settle(m)
        self._prev = self.sw.physical(m.position)

    def _detect(self, m: ServoModel, p0: float, p1: float) -> None:
        signal, before, _final, index = METHODS[self.p.method]
        sw = self.sw
        if (self.v < 0 and sw.neg(p1) and signal != "neg") or (self.v > 0 and sw.pos(p1) and signal != "pos"):
            side = "negative" if self.v < 0 else "positive"
            self._fail(f"hit the {side} limit switch; {signal} switch edge not found")
            return
        if abs(p1 - self._start_phys) > self.max_travel:
            self._fail(f"{signal} switch edge not found within {self.max_travel:.0f} counts")
            return
        edge = sw.edge(signal)  # None: not fitted (its state never changes, so no edge below is found)
        st = self.stage
        if st == "fast" and sw.signal(signal, p1) == before:
            self.stage = "reverse"  # stop inside the switch's "before" region, then search the edge slowly
        elif st == "slow" and edge is not None and sw.signal(signal, p0) == before and sw.signal(signal, p1) != before:
            if not index:
                self._event(m, edge)
                return
            self.stage = "index"
            mark = sw.index_between(edge, p1)
            if mark is not None:
                self._event(m, mark)
        elif st == "index":
            mark = sw.index_between(p0, p1)
            if mark is not None:
                self._event(m, mark)

    def _event(self, m: ServoModel, p_evt: float) -> None:
        """The home event at physical ``p_evt``: from now on the encoder reads the home offset there."""
        new_shift = p_evt - self.p.offset
        delta = self.sw.shift - new_shift  # every encoder reading moves by this
        self.sw.shift = new_shift
        self.event = p_evt
        self.event_dir = 0 if self.v == 0 else (1 if self.v > 0 else -1)
        self.cmd += delta
        m.position += delta
        m.target += delta
        self.stage = "decel"

    def _return(self, dt: float) -> None:
        """Back to the home event (which reads the offset) at the zero-search speed, then hold."""
        e = self.p.offset - self.cmd
        a = self.p.accel
        v_goal = math.copysign(min(self.p.speed_zero, math.sqrt(2 * a * abs(e))), e)
        if abs(e) <= max(abs(self.v) * dt, 0.5) and abs(self.v) <= a * dt * 2:
            self.cmd, self.v = float(self.p.offset), 0.0
            self.stage = "done"
            return
        self._ramp(v_goal, dt)

    def _settle(self, m: ServoModel) -> None:
        """Attained once the axis stands at the home position."""
        if abs(m.position - self.p.offset) <= 0.5 and abs(m.velocity) < 50.0:
            self.attained = True


# ---------------------------------------------------------------------- the axis' hooks

#: EMCY of a limit switch reached in CSP (manufacturer-specific error code of the simulated drive)
EMCY_LIMIT_SWITCH = 0xFF11
_CW_HOMING_START = 1 << 4


def params_of(settings: AxisSettingsLike) -> HomingParams:
    """The homing objects an axis holds (0x6098, 0x6099:1/2, 0x609A, 0x607C)."""
    s = settings
    return HomingParams(s.home_method, s.home_speed_switch, s.home_speed_zero, s.home_accel, s.home_offset)


class AxisSettingsLike(Protocol):
    """The homing fields of :class:`woodctl.sim.axis.AxisSettings`."""

    home_method: int
    home_speed_switch: float
    home_speed_zero: float
    home_accel: float
    home_offset: int


class HomingAxis(Protocol):
    """What :func:`homing_cycle` uses of :class:`woodctl.sim.axis.Axis`."""

    settings: Any
    model: ServoModel
    cw: int
    switches: Switches
    homing: HomingEngine | None
    referenced: bool
    homing_cw: int

    def signal_error(self, code: int, register_bits: int, now: float) -> None: ...

    def clock(self) -> float: ...


def homing_cycle(axis: HomingAxis) -> None:
    """One SYNC in OPERATION ENABLED with mode 6: start on the bit-4 edge, run, stop when bit 4 drops."""
    start = axis.cw & _CW_HOMING_START
    edge = start and not axis.homing_cw & _CW_HOMING_START
    axis.homing_cw = axis.cw
    was_error = None
    if edge:
        travel = axis.switches.cfg.max_travel or 1e7
        axis.homing = HomingEngine(axis.switches, params_of(axis.settings), axis.model, travel)
    h = axis.homing
    if h is None:
        axis.model.reset(axis.model.position)
        return
    if not edge:
        was_error = h.error
    if not start and h.running:
        h._fail("homing interrupted (controlword bit 4 cleared)")
    h.step(axis.model, axis.model.dt)
    if h.attained and not axis.referenced:
        axis.referenced = True
    if h.error is not None and was_error is None:
        axis.signal_error(EMCY_HOMING, 1 << 7, axis.clock())


def homing_status(axis: HomingAxis) -> int:
    """Statusword bits 10/12/13 in mode 6 (OPERATION ENABLED)."""
    return axis.homing.status_bits() if axis.homing is not None else 0
