"""The streaming phase's setpoints through the path clock: the plan at tau_k for SYNC k.

:class:`PathSetpoints` has the interface of
:class:`~woodctl.bus.motion.setpoints.TableSetpoints` (``first``, ``start``,
``advance``, ``final``) and steps a :class:`~woodctl.bus.motion.pathclock.PathClock`
once per SYNC sent.  While the clock runs at r = 1 and no operator command
came (``nominal``), the setpoint is the table's row (the plan sampled at
k x cycle, the very stream of a run without the clock); after the first
command it is the plan at tau (:class:`~woodctl.bus.motion.pathclock.PathSampler`),
so the path is the same polynomial path at every rate.  Feed hold, resume,
override and the path-synchronous stop are the clock's; docs/executor.md
("Operator controls") has the rules.
"""

from __future__ import annotations

import copy
from typing import Any

from .pathclock import PathClock, PathSampler
from .setpoints import SetpointTable, TableSetpoints

__all__ = ["PathSetpoints", "STATE_CODES"]

#: the clock's states as small ints (the live status is published allocation-free)
STATE_CODES = {"running": 0, "ramping": 1, "held": 2, "stopping": 3, "stopped": 4, "done": 5}


class PathSetpoints(TableSetpoints):
    """Setpoints of the STREAM phase from a path clock (see the module docstring).

    Parameters
    ----------
    table : SetpointTable
        The plan sampled at the cycle (rows while nominal; its hold rows follow the plan's end).
    clock : PathClock
        A fresh clock of the plan at the table's cycle (copied: the caller's stays unused).
    sampler : PathSampler
        The plan in counts at any tau.
    """

    def __init__(self, table: SetpointTable, clock: PathClock, sampler: PathSampler):
        super().__init__(table)
        self.clock = copy.copy(clock)
        self.sampler = sampler
        self.n_plan = table.n_plan
        self.nominal = self.clock.rate == 1.0 and self.clock.override == 1.0
        self.hold_left = self.n_rows - self.n_plan
        self.holding = False
        self.tau = 0.0
        self.rate = self.clock.rate

    # ------------------------------------------------------------------ TableSetpoints interface
    def start(self) -> None:
        """Streaming starts at tau = 0 (row 0 is where the axes stand)."""
        super().start()
        self.tau, self.rate = self.clock.tau, self.clock.rate

    def advance(self, out: list[int]) -> bool:
        """One clock step; the setpoint for the next SYNC into ``out``; True while the plan (or its hold) goes on."""
        clock = self.clock
        if self.nominal:
            more = super().advance(out)
            clock.step()
            self.tau, self.rate = clock.tau, clock.rate
            return more
        if clock.done:
            self.sampler.counts(clock.t_end, out)
            self.tau, self.rate = clock.tau, 0.0
            if self.hold_left > 0:
                self.hold_left -= 1
            return self.hold_left > 0
        tau = clock.step()
        self.sampler.counts(tau, out)
        self.tau, self.rate = tau, clock.rate
        return not clock.done or self.hold_left > 0

    # ------------------------------------------------------------------ commands (loop thread only)
    def hold(self) -> bool:
        """Feed hold (r -> 0 along the path); False when it cannot (stopping, at the end)."""
        self._leave_nominal()
        ok = self.clock.hold()
        self.holding = self.holding or ok
        return ok

    def resume(self) -> bool:
        """Resume from the held tau to the override; False when not held."""
        ok = self.clock.resume()
        self.holding = self.holding and not ok
        return ok

    def toggle(self) -> bool:
        """Hold when running, resume when held or holding (SIGUSR1, the space key)."""
        return self.resume() if self.holding else self.hold()

    def set_override(self, r: float) -> None:
        """Feed override ``0 <= r <= clock.max_override`` (UsageError outside)."""
        self.clock.set_override(r)
        if r != 1.0:
            self._leave_nominal()

    def stop(self) -> None:
        """Path-synchronous stop (r -> 0 as fast as the limits allow, then stay)."""
        self._leave_nominal()
        self.clock.stop()

    def _leave_nominal(self) -> None:
        self.nominal = False

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """The clock's state (``running``, ``ramping``, ``held``, ``stopping``, ``stopped``, ``done``)."""
        return self.clock.state

    @property
    def stopped(self) -> bool:
        """A path stop reached standstill (or the plan's end)."""
        return self.clock.stop_duration_s is not None

    @property
    def stop_bound_s(self) -> float:
        """The clock's bound on a path stop from anywhere on the plan, s."""
        return self.clock.stop_bound_s

    def describe(self) -> dict[str, Any]:
        """Figures for the report."""
        c = self.clock
        return {
            "override": c.override,
            "max_override": c.max_override,
            "final_tau_s": c.tau,
            "plan_end_s": c.t_end,
            "stop_bound_s": c.stop_bound_s,
            "jerk_limits": list(c.jerk_limits),
        }
