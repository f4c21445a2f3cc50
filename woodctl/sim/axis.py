"""The behaviour of one simulated CiA 402 axis (CSP), without canopen and without a bus.

The CiA 402 state machine (the table of :mod:`woodctl.cia402.profile`), the servo
model stepped once per SYNC, quick-stop and fault-reaction ramps, the SYNC,
heartbeat-consumer and following-error watchdogs, EMCY bookkeeping and the
injections of :mod:`woodctl.sim.faults`.  The caller (:mod:`woodctl.sim.node`)
feeds SYNCs, RPDO contents, controlword writes, heartbeats and polls with the
current time; the axis reports EMCY frames and heartbeat-producer loss through
two callbacks.  The clock is injected, so lock-step tests step it by hand.
Timing of a cycle and the deliberate simplifications: ``docs/sim.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import NamedTuple

from ..cia402 import profile
from ..cia402.profile import Command, State
from . import homing as hm
from .faults import Injection
from .servo import ServoModel, ServoParams
from .switches import SwitchConfig, Switches, clamp_target

__all__ = ["Axis", "AxisSettings", "EmcyRecord", "error_register_bits", "wrap_i32", "FE_OFF", "DEFAULT_FE_TIMEOUT_S"]

#: 0x6065 value that switches following-error monitoring off (CiA 402)
FE_OFF = 0xFFFFFFFF
#: following-error time-out when the object dictionary has no 0x6066, s
DEFAULT_FE_TIMEOUT_S = 0.010

_VOLTAGE_BITS = frozenset(
    {
        State.READY_TO_SWITCH_ON,
        State.SWITCHED_ON,
        State.OPERATION_ENABLED,
        State.QUICK_STOP_ACTIVE,
        State.FAULT_REACTION_ACTIVE,
    }
)
_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)
_MOVING = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
_INT32_WRAP = 1 << 32


def wrap_i32(n: int) -> int:
    """``n`` wrapped to a signed 32-bit integer (what a 0x6064 position counter shows)."""
    return ((n + 0x80000000) % _INT32_WRAP) - 0x80000000


def error_register_bits(code: int) -> int:
    """CiA 301 error-register bit (0x1001) for an error code's class, besides the generic bit 0."""
    hi = code >> 8
    if 0x20 <= hi <= 0x23:
        return 1 << 1  # current
    if 0x30 <= hi <= 0x33:
        return 1 << 2  # voltage
    if 0x40 <= hi <= 0x43:
        return 1 << 3  # temperature
    if hi in (0x81, 0x82, 0x87):
        return profile.ERR_REG_COMMUNICATION  # communication, protocol, sync controller
    if 0x83 <= hi <= 0x8A:
        return profile.ERR_REG_PROFILE  # CiA 402 control monitoring
    if hi == 0xFF:
        return 1 << 7  # manufacturer specific
    return 0


class EmcyRecord(NamedTuple):
    """An EMCY frame the drive sent: drive clock (s), error code, error register."""

    time_s: float
    code: int
    register: int


@dataclass(slots=True)
class AxisSettings:
    """The object-dictionary values the behaviour reads (the OD store writes them)."""

    cycle_us: int = 0  #: 0x1006, µs (0: no SYNC watchdog)
    fe_window: int = FE_OFF  #: 0x6065, counts
    fe_timeout_s: float = DEFAULT_FE_TIMEOUT_S  #: 0x6066, s
    qs_option: int = 6  #: 0x605A quick-stop option code
    abort_option: int = 1  #: 0x6007 abort-connection option code
    decel: float = 1.0  #: 0x6085 quick-stop deceleration, counts/s^2
    mode: int = 0  #: 0x6060 mode of operation (0, 6 or 8)
    hb_timeout_s: float = 0.0  #: 0x1016 consumer time, s (0: off)
    home_method: int = 35  #: 0x6098
    home_speed_switch: float = 0.0  #: 0x6099:1, counts/s
    home_speed_zero: float = 0.0  #: 0x6099:2, counts/s
    home_accel: float = 0.0  #: 0x609A, counts/s^2
    home_offset: int = 0  #: 0x607C, counts
    sw_min: int = 0  #: 0x607D:1, counts (off while sw_min >= sw_max)
    sw_max: int = 0  #: 0x607D:2, counts


class Axis:
    """One CiA 402 CSP axis.  Not thread-safe: the caller serialises the calls.

    Parameters
    ----------
    servo : ServoParams
    dt : float
        Initial cycle of the servo model, s.
    position_counts : float
        Actual position at power-on, counts.
    clock : callable
        Monotonic clock, s.
    injections : iterable of Injection
        Drive-side injections of this axis (``at`` on the fault clock).
    sync_timeout_factor : float
        SYNC watchdog limit in units of 0x1006.
    on_emcy : callable(code, register) -> bool
        Sends an EMCY frame; returns False when the send failed.
    on_heartbeat_lost : callable()
        Stops the heartbeat producer (``heartbeat-loss`` injection).
    switches : SwitchConfig, optional
        Home and limit switches, index marks, power-on offset (:mod:`woodctl.sim.switches`).
    """

    def __init__(
        self,
        servo: ServoParams,
        dt: float,
        position_counts: float,
        *,
        clock: Callable[[], float],
        injections: Iterable[Injection] = (),
        sync_timeout_factor: float = profile.SYNC_TIMEOUT_FACTOR,
        on_emcy: Callable[[int, int], bool] = lambda code, reg: True,
        on_heartbeat_lost: Callable[[], None] = lambda: None,
        switches: SwitchConfig | None = None,
    ) -> None:
        self.clock = clock
        self.settings = AxisSettings()
        self.model = ServoModel(servo, dt, position_counts)
        self.sync_timeout_factor = float(sync_timeout_factor)
        self._on_emcy = on_emcy
        self._on_heartbeat_lost = on_heartbeat_lost
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.cw = 0
        self.position_counts = wrap_i32(round(position_counts))
        self.error_code = 0
        self.error_register = 0
        self.error_history: list[int] = []
        self.emcy: list[EmcyRecord] = []
        self.send_errors = 0
        self.syncs = 0
        self.fault_syncs = 0
        self.oe_since: float | None = None
        self._oe_at = 0.0
        self._last_sync: float | None = None
        self._pending: tuple[int | None, int | None] | None = None
        self.fe_count = 0
        self.fe_flag = False
        self.ramp: tuple[float, float, float, float, float] | None = None  # t0, p0, v0, signed decel, duration
        self.halted = False
        self._last_hb: float | None = None
        self._hb_error = False
        self.pending = sorted(injections, key=lambda i: i.at)
        self.injected: list[tuple[float, Injection]] = []
        self.stalled = False
        self.sync_lost = False
        self.hb_lost = False
        self._tpdo_drop = 0
        #: holding brake: engaged on transition 5 (torque still on); released on entering OPERATION_ENABLED
        self.brake_engaged = True
        #: (time s, from state, to state, velocity counts/s) of every exit from torque to no torque with the
        #: brake released (transition 8, 9, 12, a heartbeat-loss reaction): an axis dropped onto its brake
        self.drops: list[tuple[float, str, str, float]] = []
        self.switches = Switches(switches)
        self.homing: hm.HomingEngine | None = None
        self.homing_cw = 0
        self.referenced = False  # homing attained since power-on (0x2100)
        self.limit_active = False  # the last target was clamped to 0x607D (statusword bit 11)

    # ------------------------------------------------------------------ values

    @property
    def target_counts(self) -> int:
        """Target the model follows, counts."""
        return round(self.model.target)

    @property
    def velocity_counts(self) -> int:
        """Velocity actual value 0x606C, counts/s (int32)."""
        return wrap_i32(round(self.model.velocity))

    @property
    def fault_clock_s(self) -> float:
        """Injection clock: SYNCs since first OPERATION_ENABLED x cycle, s."""
        return self.fault_syncs * self.model.dt

    def statusword(self) -> int:
        """Statusword 0x6041 of the current state."""
        st = self.state
        extra = profile.SW_REMOTE
        if st is not State.QUICK_STOP_ACTIVE:
            extra |= profile.SW_QUICK_STOP
        if st in _VOLTAGE_BITS:
            extra |= profile.SW_VOLTAGE_ENABLED
        if st is State.OPERATION_ENABLED:
            if self.settings.mode == profile.MODE_CSP and not self.stalled:
                extra |= profile.SW_CSP_FOLLOWING
            if self.settings.mode == profile.MODE_HOMING:
                extra |= hm.homing_status(self)
            elif self.fe_flag:
                extra |= profile.SW_CSP_FOLLOWING_ERROR
            if self.limit_active:
                extra |= profile.SW_INTERNAL_LIMIT
        elif st is State.QUICK_STOP_ACTIVE and self.halted:
            extra |= profile.SW_TARGET_REACHED
        if self.error_register and st not in _FAULTY:
            extra |= profile.SW_WARNING
        return profile.encode_statusword(st, extra)

    def set_dt(self, interp_value: int, interp_index: int, cycle_us: int, default_s: float) -> None:
        """Cycle of the servo model: 0x60C2 (value x 10^index s), else 0x1006, else ``default_s``."""
        dt = interp_value * 10.0**interp_index if interp_value > 0 else 0.0
        if not dt > 0:
            dt = cycle_us * 1e-6 if cycle_us > 0 else default_s
        self.model.set_dt(dt)

    def set_heartbeat_consumer(self, timeout_s: float) -> None:
        """New 0x1016 consumer time; monitoring starts with the next heartbeat received."""
        self.settings.hb_timeout_s = timeout_s
        self._last_hb = None

    # ------------------------------------------------------------------ life cycle

    def boot(self) -> None:
        """End of power-on / NMT reset: transition 1 (NOT_READY_TO_SWITCH_ON -> SWITCH_ON_DISABLED)."""
        if self.state is State.NOT_READY_TO_SWITCH_ON:
            self.state = State.SWITCH_ON_DISABLED

    def reset_application(self) -> None:
        """NMT reset node: back to NOT_READY_TO_SWITCH_ON (transition 0), errors cleared, axis held."""
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.cw = 0
        self._pending = None
        self.ramp = None
        self.halted = False
        self.model.reset(self.model.position)
        self.clear_errors(send=False)
        self.referenced = False
        self.homing = None

    # ------------------------------------------------------------------ cyclic path

    def rpdo(self, cw: int | None, target: int | None) -> None:
        """Keep an RPDO's controlword and target (None: not mapped) for the next SYNC."""
        self._pending = (cw, target)

    def apply_rpdo(self, cw: int | None, target: int | None) -> None:
        """Act on an RPDO now (asynchronous RPDO, or at SYNC for a kept one)."""
        if cw is not None and (cw != self.cw or self.state is not State.OPERATION_ENABLED):
            self.controlword(cw)
        if target is not None and self.state is State.OPERATION_ENABLED and self.settings.mode == profile.MODE_CSP:
            t, self.limit_active = clamp_target(float(target), self.settings.sw_min, self.settings.sw_max)
            self.model.set_target(t)

    def sync(self, now: float) -> bool:
        """A SYNC: step the axis, apply the kept RPDO.  False when the axis does not see SYNC (sync-loss)."""
        if self.sync_lost:
            return False
        self.syncs += 1
        self._last_sync = now
        if self.oe_since is not None:
            self.fault_syncs += 1
            if self.pending and self.fault_syncs * self.model.dt >= self.pending[0].at - 1e-9:
                self._inject_due(now)
        if self.state is State.OPERATION_ENABLED:
            if self.settings.mode == profile.MODE_HOMING and not self.stalled:
                hm.homing_cycle(self)
            elif not self.stalled and self.settings.mode == profile.MODE_CSP:
                self.model.advance()
                self._check_limit_switches()
            self._check_following_error()
        elif self.ramp is not None:
            self._ramp_update(now)
        self.position_counts = wrap_i32(round(self.model.position))
        pending, self._pending = self._pending, None
        if pending is not None:
            self.apply_rpdo(*pending)
        return True

    def take_tpdo(self) -> bool:
        """Whether this SYNC's TPDOs go out (False while a tpdo-drop injection runs; consumes one)."""
        if self._tpdo_drop:
            self._tpdo_drop -= 1
            return False
        return True

    def _check_limit_switches(self) -> None:
        p = self.switches.physical(self.model.position)
        if self.switches.neg(p) or self.switches.pos(p):
            self.fault(hm.EMCY_LIMIT_SWITCH, error_register_bits(hm.EMCY_LIMIT_SWITCH))

    def _check_following_error(self) -> None:
        window = self.settings.fe_window
        if window == FE_OFF or self.settings.mode == profile.MODE_HOMING:
            return
        if abs(self.model.target - self.model.position) > window:
            self.fe_flag = True
            self.fe_count += 1  # cycles outside the window
            if self.fe_count * self.model.dt > self.settings.fe_timeout_s + 1e-9:
                self.fault(profile.EMCY_FOLLOWING_ERROR, profile.ERR_REG_PROFILE)
        else:
            self.fe_count = 0
            self.fe_flag = False

    # ------------------------------------------------------------------ state machine

    def controlword(self, cw: int) -> None:
        """Apply a controlword 0x6040 (RPDO or SDO write)."""
        prev, self.cw = self.cw, cw
        state = self.state
        cmd = profile.controlword_command(cw, prev, state)
        if cmd is Command.FAULT_RESET:
            if state is State.FAULT:
                self.clear_errors(send=True)
                self.enter(State.SWITCH_ON_DISABLED)  # transition 15
                return
            cmd = profile.controlword_command(cw & ~profile.CW_FAULT_RESET, None, state)
        new = profile.TRANSITIONS.get((state, cmd)) if cmd is not None else None
        if new is None or new is state:
            return
        if (
            state is State.QUICK_STOP_ACTIVE
            and cmd is Command.ENABLE_OPERATION
            and not profile.quick_stop_stays_active(self.settings.qs_option)
        ):
            return  # transition 16 only with option 5..8
        self.enter(new)

    def enter(self, new: State) -> None:
        old = self.state
        now = self.clock()
        self._brake(old, new, now)
        if new is State.OPERATION_ENABLED:
            self.ramp = None
            self.halted = False
            self.model.reset(self.model.position)  # hold the actual position
            self.fe_count, self.fe_flag = 0, False
            self._oe_at = now
            if self.oe_since is None:
                self.oe_since = now
        elif new is State.QUICK_STOP_ACTIVE:
            if self.settings.qs_option == 0:  # disable drive function: stop at once
                self.model.reset(self.model.position)
                new = State.SWITCH_ON_DISABLED
            else:
                self._start_ramp(now)
        elif old in _MOVING:
            self.ramp = None
            self.model.reset(self.model.position)  # other exits stop the axis at once
        self.state = new

    def _brake(self, old: State, new: State, now: float) -> None:
        """The holding brake's model: engaged by transition 5, released by enabling; record a drop."""
        if new is State.OPERATION_ENABLED:
            self.brake_engaged = False
        elif old is State.OPERATION_ENABLED and new is State.SWITCHED_ON:
            self.brake_engaged = True
        elif old in _MOVING and new not in _MOVING and new is not State.SWITCHED_ON and not self.brake_engaged:
            self.drops.append((now, old.name, new.name, self.model.velocity))
            self.brake_engaged = True

    def _start_ramp(self, now: float) -> None:
        decel = self.settings.decel
        p0, v0 = self.model.position, 0.0 if self.stalled else self.model.velocity
        self.ramp = (now, p0, v0, math.copysign(decel, v0), abs(v0) / decel)
        self.halted = False

    def _ramp_update(self, now: float) -> None:
        assert self.ramp is not None
        t0, p0, v0, decel, duration = self.ramp
        tau = now - t0
        if tau < duration:
            self.model.position = p0 + v0 * tau - 0.5 * decel * tau * tau
            self.model.velocity = v0 - decel * tau
            return
        self.model.reset(p0 + 0.5 * v0 * duration)  # standstill, holding
        self.ramp = None
        self.halted = True
        if self.state is State.FAULT_REACTION_ACTIVE:
            self.state = State.FAULT  # transition 14
        elif self.state is State.QUICK_STOP_ACTIVE and not profile.quick_stop_stays_active(self.settings.qs_option):
            self.state = State.SWITCH_ON_DISABLED  # transition 12 (option 1..4)

    # ------------------------------------------------------------------ errors

    def fault(self, code: int, register_bits: int) -> None:
        """Transition 13: an error -> FAULT_REACTION_ACTIVE, EMCY, ramp to standstill, then FAULT."""
        if code == self.error_code and self.state in _FAULTY:
            return
        now = self.clock()
        self.signal_error(code, register_bits, now)
        if self.state in _FAULTY:
            return
        moving = self.state in _MOVING
        if moving and self.ramp is not None:
            self._ramp_update(now)  # continue from the ramp's current point
        if moving:
            self._start_ramp(now)
        else:
            self.ramp = (now, self.model.position, 0.0, self.settings.decel, 0.0)
        self.state = State.FAULT_REACTION_ACTIVE

    def signal_error(self, code: int, register_bits: int, now: float) -> None:
        """Record an error (0x603F, 0x1001, 0x1003) and send its EMCY, without a state change."""
        self.error_code = code
        self.error_register |= register_bits | profile.ERR_REG_GENERIC
        self.error_history.append(code)
        del self.error_history[:-8]
        self._send_emcy(code, self.error_register, now)

    def clear_errors(self, send: bool) -> None:
        """Error reset; sends EMCY 0x0000 when ``send`` and there was an error."""
        had = self.error_register or self.error_code
        self.error_code = 0
        self.error_register = 0
        self.fe_count, self.fe_flag = 0, False
        if send and had:
            self._send_emcy(profile.EMCY_NO_ERROR, 0, self.clock())

    def _send_emcy(self, code: int, register: int, now: float) -> None:
        self.emcy.append(EmcyRecord(now, code, register))
        if not self._on_emcy(code, register):
            self.send_errors += 1

    # ------------------------------------------------------------------ watchdogs

    def heartbeat(self, now: float) -> None:
        """Heartbeat of the watched node: (re)arm the consumer; clear a heartbeat error that did not fault."""
        self._last_hb = now
        if self._hb_error:
            self._hb_error = False
            if self.state not in _FAULTY and self.error_code == profile.EMCY_HEARTBEAT:
                self.clear_errors(send=True)

    def poll(self, now: float) -> None:
        """Check the time-based watchdogs and advance a running ramp."""
        s = self.settings
        if self.state is State.OPERATION_ENABLED and s.cycle_us:
            last = self._oe_at if self._last_sync is None else max(self._last_sync, self._oe_at)
            if now - last > self.sync_timeout_factor * s.cycle_us * 1e-6:
                self.fault(profile.EMCY_SYNC, profile.ERR_REG_COMMUNICATION)
        if self._last_hb is not None and s.hb_timeout_s and now - self._last_hb > s.hb_timeout_s:
            self._last_hb = None  # one event per loss; re-armed by the next heartbeat
            self._heartbeat_lost(now)
        if self.ramp is not None:
            self._ramp_update(now)

    def _heartbeat_lost(self, now: float) -> None:
        self._hb_error = True
        state = self.state
        powered = state in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
        option = self.settings.abort_option if powered else 0
        if option == 1:
            self.fault(profile.EMCY_HEARTBEAT, profile.ERR_REG_COMMUNICATION)
            return
        self.signal_error(profile.EMCY_HEARTBEAT, profile.ERR_REG_COMMUNICATION, now)
        new = state
        if option == 2:
            new = profile.apply_command(state, Command.DISABLE_VOLTAGE)
        elif option == 3:
            new = profile.apply_command(state, Command.QUICK_STOP)
        if new is not state:
            self.enter(new)

    # ------------------------------------------------------------------ injections

    def _inject_due(self, now: float) -> None:
        elapsed = self.fault_syncs * self.model.dt
        while self.pending and elapsed >= self.pending[0].at - 1e-9:
            inj = self.pending.pop(0)
            self.injected.append((now, inj))
            kind = inj.kind
            if kind == "heartbeat-loss":
                self.hb_lost = True
                self._on_heartbeat_lost()
            elif kind == "emcy":
                code = inj.emcy_code
                if inj.fault:
                    self.fault(code, error_register_bits(code))
                else:  # a warning: EMCY, 0x603F and 0x1001 set, no state change
                    self.signal_error(code, error_register_bits(code), now)
            elif kind == "stall":
                self.stalled = True
                self.model.velocity = 0.0
            elif kind == "tpdo-drop":
                self._tpdo_drop += inj.k
            elif kind == "sync-loss":
                self.sync_lost = True

    def inject(self, injection: Injection) -> None:
        """Inject now, ignoring ``injection.at``."""
        self.pending.insert(0, replace(injection, at=0.0))
        self._inject_due(self.clock())
