"""Per-axis settings and the executor's time limits, as data carried by the stream options.

:class:`AxisConfig` is one drive: node, name, units, the machine's limits and
the monitor's windows.  :class:`LoopTimeouts` holds every time limit the loop
applies.  Two rules derive the limits that depend on the drives from what
bring-up configures in them (docs/executor.md, "Time limits"):

* :func:`strict_timeouts` (``woodctl stream``): the executor stops as soon as
  a drive would stop by itself: a SYNC gap longer than the drives' SYNC
  watchdog (``sync_timeout_factor`` x 0x1006) or than their heartbeat consumer
  0x1016 allows, a drive unheard for longer than its own following-error
  timeout 0x6066.
* :func:`ride_through_timeouts` (``woodctl demo``, the HIL rig): the simulated
  drives run on the same host and freeze with the executor, so both sides
  are configured to ride through host freezes up to ``freeze_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..cia402 import profile as cia402

__all__ = [
    "AxisConfig",
    "LoopTimeouts",
    "strict_timeouts",
    "ride_through_timeouts",
    "ride_through_heartbeat_ms",
    "heartbeat_period_ms",
    "DEMO_FREEZE_S",
    "FE_TIMEOUT_CYCLES",
]

#: Host freezes the demo and the HIL rig ride through (s).
DEMO_FREEZE_S = 0.100
#: Following-error timeout 0x6066 written to the drives, in cycles.
FE_TIMEOUT_CYCLES = 10


@dataclass(frozen=True)
class AxisConfig:
    """One axis: its drive and the machine's limits (SI units: m or rad, s).

    Attributes
    ----------
    node : int
        CANopen node id 1..127.
    name : str
        Joint name, for messages.
    counts_per_unit : float
        Encoder counts per m or rad.
    v_max, a_max : float
        The machine's limits (the task's, never the plan file's copy).
    following_error : float
        Following-error window (0x6065 in counts on the drive), m or rad.
    start_tolerance : float
        Largest distance between the plan's first point and the actual position at the start.
    """

    node: int
    name: str
    counts_per_unit: float
    v_max: float
    a_max: float
    following_error: float
    start_tolerance: float
    #: the joint's range (m or rad): the drive's software position limits 0x607D; None: not written
    range: tuple[float, float] | None = None

    @property
    def fe_counts(self) -> float:
        """Following-error window in counts."""
        return self.following_error * self.counts_per_unit


@dataclass(frozen=True)
class LoopTimeouts:
    """Every time limit of the executor, s.

    Attributes
    ----------
    ride_through_s : float
        Longest SYNC gap (a stall of the executor or of its host) streaming rides through; a longer one is
        the fault ``missed-cycles``.
    stale_tpdo_s : float
        A drive whose latest TPDO answers a SYNC older than this is the fault ``tpdo-stale``.
    drive_sync_timeout_s : float
        The drives' SYNC watchdog (informational for real drives; the simulated drives are started with it).
    feedback_s, enable_s, quick_stop_s, disable_s, fault_reset_s : float
        First TPDO of every drive after NMT start; the enable sequence; quick stop to standstill; the
        disable steps at the end; a drive leaving FAULT after FAULT_RESET.
    nmt_grace_s : float
        After NMT start, a heartbeat state other than OPERATIONAL is a fault only after this.
    bootup_s, sdo_s : float
        Boot-up message after NMT reset; SDO response during bring-up.
    settle_min_s, settle_max_s : float
        Hold the final setpoint at least / at most this long.
    brake_delay_s : float
        The end sequence holds SWITCHED_ON (brake engaged, torque on) this long before disable voltage
        (``[can] brake_delay_ms``; :mod:`woodctl.bus.drive.brake`).
    """

    ride_through_s: float
    stale_tpdo_s: float
    drive_sync_timeout_s: float
    feedback_s: float = 1.0
    enable_s: float = 2.0
    quick_stop_s: float = 2.0
    disable_s: float = 1.0
    fault_reset_s: float = 0.5
    nmt_grace_s: float = 0.5
    bootup_s: float = 3.0
    sdo_s: float = 1.0
    settle_min_s: float = 0.1
    settle_max_s: float = 2.0
    brake_delay_s: float = 0.1

    def cycles(self, seconds: float, cycle_s: float, at_least: int = 1) -> int:
        """``seconds`` as a whole number of cycles (rounded up, at least ``at_least``)."""
        return max(at_least, math.ceil(seconds / cycle_s - 1e-9))

    def max_missed(self, cycle_s: float) -> int:
        """Most cycles missed in a row that streaming rides through (the SYNC gap is missed + 1 cycles)."""
        return max(0, math.floor(self.ride_through_s / cycle_s + 1e-9) - 1)

    def stale_cycles(self, cycle_s: float) -> int:
        """A TPDO this many SYNCs old is stale."""
        return self.cycles(self.stale_tpdo_s, cycle_s, at_least=3)

    def scaled(self, **changes: float) -> LoopTimeouts:
        """A copy with some limits changed (e.g. the slow-VM limits of the HIL suite)."""
        return replace(self, **changes)


def heartbeat_period_ms(heartbeat_ms: int, cycle_s: float) -> float:
    """The executor's real heartbeat period: it sends from the loop, every ``round(hb / cycle)`` cycles."""
    every = max(1, round(heartbeat_ms * 1e-3 / cycle_s))
    return every * cycle_s * 1e3


def strict_timeouts(
    cycle_s: float,
    heartbeat_ms: int,
    heartbeat_timeout_ms: int,
    sync_timeout_factor: float = cia402.SYNC_TIMEOUT_FACTOR,
    fe_timeout_cycles: int = FE_TIMEOUT_CYCLES,
) -> LoopTimeouts:
    """Limits that follow what bring-up configures in real drives (``woodctl stream``).

    * The drives trip on a SYNC gap longer than ``sync_timeout_factor`` x 0x1006, and on an executor
      heartbeat older than 0x1016; the executor's heartbeat comes every :func:`heartbeat_period_ms`.
      So the loop rides through a gap only while both hold:
      ``ride_through = min(factor x cycle, 0x1016 - heartbeat period)``; with the default factor 1.5
      that is less than two cycles: one missed cycle is already the fault.
    * A drive unheard for longer than its own following-error timeout 0x6066 (``fe_timeout_cycles``)
      is stale: the executor never watches an axis blind for longer than the drive itself would.
    """
    hb_period = heartbeat_period_ms(heartbeat_ms, cycle_s)
    sync = sync_timeout_factor * cycle_s
    ride = min(sync, (heartbeat_timeout_ms - hb_period) * 1e-3)
    return LoopTimeouts(
        ride_through_s=max(ride, cycle_s), stale_tpdo_s=fe_timeout_cycles * cycle_s, drive_sync_timeout_s=sync
    )


def ride_through_timeouts(cycle_s: float, heartbeat_ms: int, freeze_s: float = DEMO_FREEZE_S) -> LoopTimeouts:
    """Limits for drives that tolerate host freezes up to ``freeze_s`` (the demo's simulated drives).

    The drives' SYNC watchdog gets ``freeze_s`` plus five cycles and 20 ms; the executor tolerates a SYNC
    gap and a silent drive of ``freeze_s`` plus two cycles (a freeze of ``freeze_s`` ends at most one
    cycle after a deadline).  The heartbeat consumer timeouts (both directions) must then be at least
    :func:`ride_through_heartbeat_ms`.  A host that freezes for longer than the demo's 100 ms is slower at
    everything: the bring-up, enable, stop and NMT-state grace limits grow by ``freeze_s / DEMO_FREEZE_S``.
    """
    margin = 2 * cycle_s
    slow = max(1.0, freeze_s / DEMO_FREEZE_S)
    d = LoopTimeouts(0.0, 0.0, 0.0)
    return LoopTimeouts(
        ride_through_s=freeze_s + margin,
        stale_tpdo_s=freeze_s + margin,
        drive_sync_timeout_s=freeze_s + 5 * cycle_s + 0.020,
        feedback_s=d.feedback_s * slow,
        enable_s=d.enable_s * slow,
        quick_stop_s=d.quick_stop_s * slow,
        disable_s=d.disable_s * slow,
        fault_reset_s=d.fault_reset_s * slow,
        bootup_s=d.bootup_s * slow,
        sdo_s=d.sdo_s * slow,
        nmt_grace_s=d.nmt_grace_s * slow,
    )


def ride_through_heartbeat_ms(heartbeat_ms: int, cycle_s: float, freeze_s: float = DEMO_FREEZE_S) -> int:
    """Heartbeat consumer timeout that survives a freeze of ``freeze_s``: period + freeze + 50 ms."""
    return math.ceil(heartbeat_period_ms(heartbeat_ms, cycle_s) + freeze_s * 1e3 + 50)
