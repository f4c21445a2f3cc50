"""SCHED_FIFO for every thread of the simulated drives' process, checked thread by thread (Linux).

``python -m woodctl.sim --rt-priority N`` sets SCHED_FIFO N on its main thread before the drives start, so
the threads they start inherit it.  Inheritance is not relied on: once the drives run, every thread listed
in ``/proc/self/task`` is set to SCHED_FIFO N by its id, and the ready line says ``realtime=fifo:N`` only
when each one is; a CFS thread among them starves under ``nice 19`` or beside another run at the same
priority (docs/sim.md, "Real-time priority").
"""

from __future__ import annotations

import os

__all__ = ["fifo_every_thread", "DRIVES_RT_PRIORITY"]

#: SCHED_FIFO priority of the simulated drives' process when it runs beside the executor: below the
#: executor's loop and its receive thread (the order is checked by tests/test_priorities.py)
DRIVES_RT_PRIORITY = 30


def fifo_every_thread(priority: int, note: str) -> str:
    """Set SCHED_FIFO ``priority`` on every thread of this process; the ready-line note.

    Parameters
    ----------
    priority : int
        1..99; 0 leaves scheduling alone (returns ``note``).
    note : str
        The note of the main thread's setting (``" realtime=fifo:N"`` or ``" realtime=refused"``).

    Returns
    -------
    str
        ``note`` when every thread is at SCHED_FIFO ``priority``, else ``" realtime=refused:TID"`` naming
        the first thread that could not be set.
    """
    if not priority or "refused" in note:
        return note
    for name in sorted(os.listdir("/proc/self/task")):
        tid = int(name)
        try:
            if os.sched_getscheduler(tid) != os.SCHED_FIFO or os.sched_getparam(tid).sched_priority != priority:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except (OSError, AttributeError):
            return f" realtime=refused:{tid}"
    return note
