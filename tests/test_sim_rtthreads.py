"""Every thread of the simulated drives' process at its SCHED_FIFO priority (woodctl.sim.rtthreads).

Checked from outside, in ``/proc/PID/task/TID/stat`` (field 40 rt_priority, field 41 policy), not from what the
process says about itself.
"""

from __future__ import annotations

import os

import pytest
from test_sim_process import lc  # noqa: F401 (fixture)

from woodctl.sim.rig import DrivesProcess
from woodctl.sim.rtthreads import fifo_every_thread


def _threads(pid: int) -> list[tuple[int, int]]:
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        out.append((int(fields[38]), int(fields[37])))  # (policy, rt_priority)
    return out


def _fifo_permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        return False
    return True


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted here")
def test_every_thread_of_the_drives_process_runs_at_its_priority(lc):  # noqa: F811
    with DrivesProcess("localcan", "rt", [1, 2, 3, 4], 0.002, rt_priority=7, heartbeat_ms=50) as d:
        assert d.ready_line.endswith(" realtime=fifo:7")
        threads = _threads(d.pid)
        assert len(threads) >= 2  # the main thread and at least the drives' receive/watchdog threads
        assert threads == [(1, 7)] * len(threads), threads


def test_without_a_priority_nothing_is_changed():
    assert fifo_every_thread(0, "") == ""
    assert fifo_every_thread(5, " realtime=refused") == " realtime=refused"
