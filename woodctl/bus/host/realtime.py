"""Real-time setup of the executor's process for the cyclic phase, undone afterwards.

:class:`RealtimeSetup` (a context manager) asks for SCHED_FIFO for the loop
thread and pins it to one CPU; the receive thread goes to the *same* CPU,
below the loop's priority.  On one CPU the GIL can only be held by the loop
or by the receive thread, and the loop preempts the receive thread at once:
a GIL holder on another CPU that the host stops (a virtual CPU descheduled
by the hypervisor) can no longer stall the loop.  No other thread of the
process gets SCHED_FIFO.  The garbage collector runs once before the first
deadline and is then off; the GIL switch interval is shortened.  What
worked and what was refused is reported (``LoopResult.realtime``).
"""

from __future__ import annotations

import gc
import os
import sys
import threading
from collections.abc import Sequence
from typing import Any

__all__ = ["RealtimeSetup", "pin_process", "LOOP_PRIORITY", "HELPER_PRIORITY_BELOW", "SWITCH_INTERVAL_S"]

#: SCHED_FIFO priority of the loop thread: above the kernel's threaded interrupts and other real-time programs
#: at the default 50 (a program at 50 that runs for 70 ms on the loop's CPU stalled a 2 ms loop at 50;
#: docs/results.md §4).
LOOP_PRIORITY = 80
#: The receive thread runs this far below the loop (SCHED_FIFO); None keeps it SCHED_OTHER.
HELPER_PRIORITY_BELOW: int | None = 10
#: GIL switch interval while the loop runs (s); Python's default is 5 ms.  With only the receive thread
#: competing for the GIL, a waiting loop asks for it after at most this long.
SWITCH_INTERVAL_S = 2e-4


class RealtimeSetup:
    """Context manager: SCHED_FIFO + CPU pinning for the loop (calling) thread and its helper threads.

    Parameters
    ----------
    enabled : bool
        False: only the garbage collector and the switch interval are changed.
    helpers : sequence of int
        Native thread ids to pin to the loop's CPU (the receive thread).
    cpu : int, optional
        The CPU; default the last one the process may use.
    """

    def __init__(
        self,
        enabled: bool = True,
        helpers: Sequence[int] = (),
        cpu: int | None = None,
        priority: int = LOOP_PRIORITY,
        helper_below: int | None = HELPER_PRIORITY_BELOW,
        switch_interval_s: float = SWITCH_INTERVAL_S,
        others_below: int | None = None,
        others_named: Sequence[str] = (),
    ):
        self.enabled = enabled
        self.others_below = others_below if others_named else None
        self.others_named = tuple(others_named)
        self.helpers = [t for t in helpers if t]
        self.cpu = cpu
        self.priority = priority
        self.helper_below = helper_below
        self.switch_interval_s = switch_interval_s
        self.report: dict[str, Any] = {}
        self._saved: dict[str, Any] = {}
        self._helpers_saved: list[tuple[int, int, int, set[int]]] = []

    def __enter__(self) -> RealtimeSetup:
        gc.collect()  # before any priority change: a full collection takes tens of ms
        gc.freeze()
        self._gc_was = gc.isenabled()
        gc.disable()
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(self.switch_interval_s)
        rep: dict[str, Any] = {
            "sched_fifo": False,
            "priority": None,
            "affinity": None,
            "helper_threads": 0,
            "helper_policy": None,
            "switch_interval_s": self.switch_interval_s,
            "notes": [],
        }
        self.report = rep
        if not self.enabled:
            rep["notes"].append("not requested")
            return self
        try:
            self._saved = {
                "policy": os.sched_getscheduler(0),
                "prio": os.sched_getparam(0).sched_priority,
                "affinity": os.sched_getaffinity(0),
            }
            cpus = sorted(self._saved["affinity"])
            cpu = self.cpu if self.cpu is not None else cpus[-1]
            os.sched_setaffinity(0, {cpu})
            rep["affinity"] = [cpu]
        except (OSError, AttributeError, IndexError) as exc:
            rep["notes"].append(f"CPU affinity refused: {exc}")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            rep["sched_fifo"], rep["priority"] = True, self.priority
        except (OSError, AttributeError) as exc:
            rep["notes"].append(f"SCHED_FIFO refused: {exc}")
        for tid in self.helpers:
            self._setup_helper(tid, rep)
        rep["other_threads_fifo"] = 0
        self.refresh()
        return self

    def refresh(self) -> None:
        """The Python threads whose names start with one of ``others_named`` (simulated drives sharing the
        process) get SCHED_FIFO ``priority - others_below``, unpinned; call now and then for new threads."""
        if self.others_below is None or not self.report.get("sched_fifo"):
            return
        known = {t[0] for t in self._helpers_saved} | {threading.get_native_id()}
        tids = [t.native_id for t in threading.enumerate() if t.name.startswith(self.others_named)]
        prio = max(1, self.priority - self.others_below)
        for tid in tids:
            if tid is None or tid in known:
                continue
            try:
                self._helpers_saved.append(
                    (tid, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority, os.sched_getaffinity(tid))
                )
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
                self.report["other_threads_fifo"] += 1
            except OSError:
                pass

    def _setup_helper(self, tid: int, rep: dict[str, Any]) -> None:
        try:
            saved = (tid, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority, os.sched_getaffinity(tid))
        except OSError:
            return
        self._helpers_saved.append(saved)
        try:
            if rep["affinity"]:
                os.sched_setaffinity(tid, set(rep["affinity"]))
            if rep["sched_fifo"] and self.helper_below is not None:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, self.priority - self.helper_below)))
                rep["helper_policy"] = f"SCHED_FIFO {max(1, self.priority - self.helper_below)}"
            else:
                rep["helper_policy"] = "SCHED_OTHER"
            rep["helper_threads"] += 1
        except OSError as exc:
            rep["notes"].append(f"helper thread {tid}: {exc}")

    def __exit__(self, *exc: object) -> None:
        for tid, policy, prio, aff in self._helpers_saved:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(prio))
                os.sched_setaffinity(tid, aff)
            except OSError:
                pass
        if self._saved:
            try:
                os.sched_setscheduler(0, self._saved["policy"], os.sched_param(self._saved["prio"]))
                os.sched_setaffinity(0, self._saved["affinity"])
            except (OSError, AttributeError):
                pass
        sys.setswitchinterval(self._switch)
        gc.unfreeze()
        if self._gc_was:
            gc.enable()

    @staticmethod
    def other_cpus() -> set[int]:
        """The CPUs the loop does not take (the last one is the loop's); all of them on a one-CPU machine."""
        cpus = sorted(os.sched_getaffinity(0))
        return set(cpus[:-1]) or set(cpus)

    @property
    def loop_cpu(self) -> int | None:
        """The CPU the loop runs on (None when not pinned)."""
        aff = self.report.get("affinity")
        return aff[0] if aff else None


def pin_process(pid: int, cpus: set[int]) -> int:
    """Pin every thread of process ``pid`` to ``cpus`` (threads it starts later inherit it); returns how many."""
    n = 0
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return 0
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cpus)
            n += 1
        except OSError:
            pass
    return n
