"""Operator controls of a running stream: feed hold, resume, feed override, stop -- from any thread.

:class:`OperatorControls` is a mailbox: ``hold()``, ``resume()``,
``toggle()``, ``set_override(r)`` and ``stop()`` only append a command
(``collections.deque.append`` is atomic), so a signal handler, a key reader
or another thread may call them at any time; the loop takes the commands at
its next cycle, off the deadline, and applies them to the path clock.  The
loop publishes the live status (tau, r, state) into a preallocated array
every cycle (:meth:`OperatorControls.status`).  docs/executor.md, "Operator
controls", has what each command does in each phase.
"""

from __future__ import annotations

import collections
from array import array
from typing import NamedTuple

from ...errors import UsageError
from ..motion.pathclock import MAX_OVERRIDE

__all__ = ["OperatorControls", "Status", "COMMANDS", "STATE_NAMES", "check_override"]

#: commands in the mailbox
COMMANDS = ("hold", "resume", "toggle", "override", "stop")
#: the clock's states by code (see :data:`woodctl.bus.motion.pathsource.STATE_CODES`); -1: not streaming yet
STATE_NAMES = ("running", "ramping", "held", "stopping", "stopped", "done")


def check_override(r: object, what: str = "--override", max_override: float = MAX_OVERRIDE) -> float:
    """``r`` as a float in [0, max_override], else UsageError (exit 2) naming ``what`` and the value."""
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= float(r) <= max_override:
        raise UsageError(f"{what}: must be a number in [0, {max_override:g}], got {r!r}")
    return float(r)


class Status(NamedTuple):
    """The loop's latest status: path time tau (s), rate r, clock state, loop phase."""

    tau: float
    rate: float
    state: str
    phase: str


class OperatorControls:
    """Thread-safe operator commands for one run (see the module docstring)."""

    def __init__(self) -> None:
        self.queue: collections.deque[tuple[str, float]] = collections.deque()
        self._status = array("d", [0.0, 0.0, -1.0])
        self.phase = "start"

    def hold(self) -> None:
        """Feed hold: decelerate along the path to standstill, drives stay enabled at the held setpoint."""
        self.queue.append(("hold", 0.0))

    def resume(self) -> None:
        """Resume a hold from the held path time."""
        self.queue.append(("resume", 0.0))

    def toggle(self) -> None:
        """Hold when running, resume when held."""
        self.queue.append(("toggle", 0.0))

    def set_override(self, r: float) -> None:
        """Feed override ``0 <= r <= 1.2`` (UsageError outside, nothing queued)."""
        self.queue.append(("override", check_override(r, "override")))

    def stop(self) -> None:
        """Stop along the path, then disable (the run ends as interrupted, exit 130)."""
        self.queue.append(("stop", 0.0))

    # ------------------------------------------------------------------ the loop's side
    def publish(self, tau: float, rate: float, state_code: int, phase: str) -> None:
        """The loop's status of this cycle (allocation-free: floats into an array, the phase an interned str)."""
        s = self._status
        s[0] = tau
        s[1] = rate
        s[2] = state_code
        self.phase = phase

    def status(self) -> Status:
        """The latest published status."""
        tau, rate, code = self._status
        c = int(code)
        return Status(tau, rate, STATE_NAMES[c] if 0 <= c < len(STATE_NAMES) else "-", self.phase)
