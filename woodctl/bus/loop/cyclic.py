"""The cyclic loop's hot path: wait for the deadline, account lateness, send the cycle's frames.

Absolute deadlines on ``time.perf_counter_ns``: sleep until ``SPIN_NS``
before the deadline, then spin.  At the deadline the loop copies the latest
TPDOs (before SYNC k goes out, so no answer to SYNC k can be in the copy),
sends SYNC (from the loop itself, never ``send_periodic``: a kernel timer
would keep the drives' SYNC watchdogs fed when Python hangs), the prebuilt
RPDO frame of every drive and, every ``heartbeat_ms``, the executor
heartbeat.  Then, off the deadline, :meth:`~woodctl.bus.loop.phases.LoopLogic.step`
decides the next cycle and the RPDO frames are packed for it.  A wake-up
later than a cycle skips the missed deadlines (the grid stays); the setpoint
index counts SYNCs, so the drive never sees a doubled step (docs/executor.md,
"After a stall"); every skipped deadline is recorded (``skipped_dl``, ``skipped_late``).
:meth:`CyclicLoop.cycle` is one cycle at a given time: a unit test calls it
with its own clock.  Nothing that survives the cycle is allocated (the
skipped-deadline arrays grow only at a missed deadline).  ``WOODCTL_TEST_LOOP_STALL``
is a test-only hook (docs/executor.md, "Test-only loop stall").
"""

from __future__ import annotations

import os
import struct
import time
from array import array
from collections.abc import Callable

import can

from ...cia402 import profile as cia402
from ..host.hostwatch import deadline_phase, grid_time
from ..host.realtime import RealtimeSetup
from ..log import FrameLog
from .phases import LoopLogic, LoopResult
from .receiver import Feedback

__all__ = ["CyclicLoop", "SPIN_NS"]

#: Spin this long before each deadline (sleep before that).
SPIN_NS = 300_000
#: The log writer may run until this long before the loop's next wake-up.
GATE_NS = 300_000
#: TEST-ONLY: ``"MS:EVERY"`` makes :meth:`CyclicLoop.run` sleep MS ms after every EVERY-th cycle (the HIL
#: self-test of the timing rule); read once per run; unset (production) it does nothing.
TEST_STALL_ENV = "WOODCTL_TEST_LOOP_STALL"


def loop_stall_hook() -> tuple[float, int] | None:
    """The test-only loop stall ``(ms, every)`` from ``WOODCTL_TEST_LOOP_STALL``, or None (unset, or malformed)."""
    raw = os.environ.get(TEST_STALL_ENV, "")
    try:
        ms, every = raw.split(":")
        out = (float(ms), int(every))
    except ValueError:
        return None
    return out if out[0] > 0 and out[1] > 0 else None


class CyclicLoop:
    """One cyclic run on an open bus.

    Parameters
    ----------
    bus : can.BusABC
        The raw bus (frames are logged here, not through a wrapper).
    log : FrameLog
    feedback : Feedback
        Filled by the receive thread.
    logic : LoopLogic
    heartbeat_ms : int
        The executor heartbeat is sent every ``round(heartbeat_ms / cycle)`` cycles.
    rpdo_format : str
        Struct format of the RPDO (controlword, target), from the PDO map.
    clock, cpu_clock : callables returning ns
        Wall clock of the deadlines (``perf_counter_ns``) and the loop thread's CPU time.
    """

    def __init__(
        self,
        bus: can.BusABC,
        log: FrameLog,
        feedback: Feedback,
        logic: LoopLogic,
        heartbeat_ms: int,
        rpdo_format: str = "<Hi",
        send_timeout_s: float | None = None,
        clock: Callable[[], int] = time.perf_counter_ns,
        cpu_clock: Callable[[], int] = time.thread_time_ns,
    ):
        self.bus = bus
        self.log = log
        self.feedback = feedback
        self.logic = logic
        cyc = logic.cycle_s
        self.cycle_ns = round(cyc * 1e9)
        self.hb_every = max(1, round(heartbeat_ms * 1e-3 / cyc))
        self.pack = struct.Struct(rpdo_format).pack_into
        self.send_timeout_s = send_timeout_s if send_timeout_s is not None else min(0.5 * cyc, 0.01)
        self.clock, self.cpu_clock = clock, cpu_clock
        self.sync_msg = can.Message(arbitration_id=cia402.SYNC_COB_ID, data=b"", is_extended_id=False)
        self.hb_msg = can.Message(
            arbitration_id=cia402.EXECUTOR_HEARTBEAT_COB_ID, data=[cia402.NMT_OPERATIONAL], is_extended_id=False
        )
        self.rpdo_msgs = [
            can.Message(arbitration_id=cia402.rpdo1_cob_id(n), data=bytearray(6), is_extended_id=False)
            for n in logic.nodes
        ]
        cap = logic.setpoints.n_rows + int(10.0 / cyc)
        self.lateness = array("q", bytes(8 * cap))
        self.cpu = array("q", bytes(8 * cap))
        self.skipped_dl = array("q")  # every skipped deadline, ns
        self.skipped_late = array("q")  # how late the loop woke after it, ns
        self.k = 0
        self.t_next = 0
        self.next_wake_ns = 0
        self.running = False
        self.send_errors = 0

    # ------------------------------------------------------------------ helpers
    def gate(self) -> bool:
        """True while the loop is idle long enough for the log writer to run."""
        return not self.running or self.clock() < self.next_wake_ns - GATE_NS

    def _send(self, msg: can.Message) -> bool:
        try:
            self.log.send(self.bus, msg, self.send_timeout_s)  # stamped as it goes to the bus (bus order)
        except can.CanError as exc:
            self.send_errors += 1
            if self.logic.send_error is None:
                self.logic.send_error = f"0x{msg.arbitration_id:03X}: {exc}"
            return False
        return True

    def _wait(self, deadline: int) -> int:
        clock = self.clock
        rem = deadline - clock()
        if rem > SPIN_NS:
            time.sleep((rem - SPIN_NS) * 1e-9)
        now = clock()
        while now < deadline:
            now = clock()
        return now

    # ------------------------------------------------------------------ one cycle
    def start(self, t0_ns: int) -> None:
        """The first deadline is ``t0_ns``."""
        self.t_next = t0_ns
        self.k = 0
        self.logic.begin(t0_ns)

    def cycle(self, now: int) -> None:
        """One cycle woken at ``now`` (at or after the deadline ``t_next``)."""
        k = self.k
        cyc = self.cycle_ns
        late = now - self.t_next
        skipped = 0
        missed_dl = 0
        if late >= cyc:
            skipped = late // cyc
            missed_dl = self.t_next
            for j in range(skipped):
                self.skipped_dl.append(missed_dl + j * cyc)
                self.skipped_late.append(late - j * cyc)
            self.t_next += skipped * cyc  # the next deadline on the grid; k (SYNCs sent) goes on by one
            late = now - self.t_next
        c0 = self.cpu_clock()
        logic = self.logic
        logic.track.snapshot(self.feedback.latest)  # before SYNC k: no answer to it can be in the copy
        self.feedback.sync_index = k
        self._send(self.sync_msg)
        if logic.rpdo_on:
            for m in self.rpdo_msgs:
                self._send(m)
        if k % self.hb_every == 0:
            self._send(self.hb_msg)
        # ---------------------------------------------------------------- off the deadline
        logic.step(k, now, skipped, missed_dl)
        for m in logic.outbox:
            self._send(m)
        if logic.rpdo_on:
            pack, cw, target = self.pack, logic.cw, logic.target
            for i, m in enumerate(self.rpdo_msgs):
                pack(m.data, 0, cw[i], target[i])
        if k >= len(self.lateness):
            self.lateness.extend(self.lateness)
            self.cpu.extend(self.cpu)
        self.lateness[k] = late
        self.cpu[k] = self.cpu_clock() - c0
        self.k = k + 1
        self.t_next += cyc

    # ------------------------------------------------------------------ whole run
    def run(self, realtime: RealtimeSetup | None = None) -> LoopResult:
        """Run every phase until DONE (real time); never raises for a bus fault (it is in the result)."""
        rt = realtime if realtime is not None else RealtimeSetup(enabled=False)
        with rt:
            self.logic.host.loop_cpu = rt.loop_cpu
            # deadlines on the grid k * cycle + phase of CLOCK_MONOTONIC, off the kernel's tick; the freeze
            # probes wake half a cycle later
            self.start(grid_time(self.clock() + self.cycle_ns, self.cycle_ns, deadline_phase(self.cycle_ns)))
            self.running = True
            try:
                logic = self.logic
                refresh_every = max(1, int(0.25 / logic.cycle_s))
                stall = loop_stall_hook()  # test-only hook, None in production
                while not logic.done:
                    self.next_wake_ns = self.t_next
                    self.cycle(self._wait(self.t_next))
                    if stall is not None and self.k % stall[1] == 0:
                        time.sleep(stall[0] * 1e-3)
                    if logic.stall_request_ms:  # master-stall injection: the loop freezes
                        time.sleep(logic.stall_request_ms * 1e-3)
                        logic.stall_request_ms = 0.0
                    if rt.others_below is not None and self.k % refresh_every == 5:
                        rt.refresh()
            finally:
                self.running = False
        res = self.finish()
        res.realtime = rt.report
        return res

    def finish(self) -> LoopResult:
        """The run's result (also after :meth:`cycle` was driven by a test)."""
        res = self.logic.finish(self.k)
        res.send_errors = self.send_errors
        res.lateness_ns = self.lateness[: self.k]
        res.cpu_ns = self.cpu[: self.k]
        res.skipped = list(zip(self.skipped_dl, self.skipped_late, strict=True))
        return res
