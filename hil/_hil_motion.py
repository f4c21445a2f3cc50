"""HIL helpers of the move and jog tests: drives in their own process that ride through host stalls.

These tests check function (positions, limits, the end sequence), not timing; on a shared, loaded host a
stall of the executor longer than the suite's 100 ms ride-through would end a run with ``missed-cycles``.
So the executor rides through :data:`RIDE_S` (``--ride-through-ms``), the simulated drives' SYNC
watchdog is set by the same rule (woodctl.bus.config.ride_through_timeouts), and both run SCHED_FIFO as in
``_hil.start_drives_process`` (the command lines keep the executor's real-time set-up).
"""

from __future__ import annotations

import os

from _hil import ROOT, SIM_READY_TIMEOUT_S, VM

#: the executor's ride-through (and the drives' SYNC watchdog rule) in these tests, s (the emulated VM: 1 s,
#: as the suite's FREEZE_S there)
RIDE_S = 1.0 if VM else 0.5
RIDE_FLAG = ["--ride-through-ms", str(round(RIDE_S * 1e3))]


def drives(task, cyc: float, initial, channel: str, bus: str = "localcan"):
    """Simulated drives on ``bus`` (``localcan`` or ``socketcan``) ``channel`` at ``initial`` (task units),
    riding through RIDE_S."""
    from woodctl.bus.config import ride_through_timeouts
    from woodctl.bus.host.realtime import RealtimeSetup, pin_process
    from woodctl.sim.rtthreads import DRIVES_RT_PRIORITY
    from woodctl.sim.rig import DrivesProcess
    c = task.can
    factor = ride_through_timeouts(cyc, c.heartbeat_ms, RIDE_S).drive_sync_timeout_s / cyc
    d = DrivesProcess(bus, channel, c.nodes or range(1, task.n_joints + 1), cyc, list(c.counts_per_unit),
                      [float(x) for x in initial], (), heartbeat_ms=c.heartbeat_ms, sync_timeout_factor=factor,
                      rt_priority=DRIVES_RT_PRIORITY, ready_timeout_s=SIM_READY_TIMEOUT_S)
    pin_process(d.pid, RealtimeSetup.other_cpus())  # as _hil.start_drives_process: away from the loop's CPU
    return d


def env() -> dict:
    """The environment of a ``python -m woodctl.cli`` child (this checkout first on the path)."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e
