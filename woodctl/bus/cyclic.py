"""The cyclic loop: SYNC + RPDOs every cycle, feedback, monitor, CiA 402, fault reaction (items 3-6).

Timing
------
Absolute deadlines on ``time.perf_counter_ns``: sleep until ``SPIN_NS``
before the deadline, then spin.  At the deadline the loop sends SYNC (from the
loop itself, never ``send_periodic``: a kernel timer would keep the drives'
SYNC watchdogs fed when Python hangs), then the prebuilt RPDO frame of every
drive (``struct.pack_into`` into ``can.Message.data``, layout from the PDO map
read at bring-up) and, every ``heartbeat_ms``, the executor heartbeat 0x77F.
Only then does it read the feedback, run the monitor and the state machine and
pack the frames for the next cycle: a fault detected in cycle k is answered
by the quick-stop controlwords sent at the deadline of cycle k+1.

Lateness is "loop start minus deadline".  A wake-up later than one whole
cycle skips the missed deadlines and counts them; ``MISSED_CYCLES_FAULT`` in
a row (at least 10 ms) is a fault.  The setpoint index counts SYNCs sent, not deadlines: a CSP
drive interpolates per SYNC, so a skipped row would be a doubled step (a
velocity and acceleration spike); after a missed deadline the trajectory is
instead one cycle late.  The garbage
collector is off while the loop runs, the GIL switch interval is 0.5 ms,
and SCHED_FIFO plus CPU affinity are requested (reported either way); the
process's other threads get SCHED_FIFO 10 below the loop (see
:func:`try_realtime`).

Feedback
--------
:class:`Feedback` is a ``can.Listener`` on the receive thread.  It records
every frame in the frame log and decodes, off the loop's critical path, the
TPDOs (statusword, position, the SYNC index current when it arrived), the
heartbeats and boot-ups, and EMCYs.  At each deadline, before sending SYNC,
the loop copies the latest TPDO of each drive with its age in cycles (0:
answered the previous SYNC); a TPDO older than 3 cycles (and 10 ms) is a
fault.

Phases
------
START (heartbeat, NMT start) → WAIT_FEEDBACK (first TPDO of every drive;
start-tolerance check) → ENABLE (CiA 402 to OPERATION_ENABLED, target = actual)
→ PREROLL (only when the actual position is not the plan's first point: a
quintic blend within half the limits) → STREAM → SETTLE (hold the final
setpoint) → FINISH (DISABLE_VOLTAGE, NMT pre-operational) → DONE.

On any fault: STOP (QUICK_STOP to every axis, SYNC and heartbeat keep going,
until every drive reports QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED or FAULT, or
``QUICK_STOP_TIMEOUT_S``) → STOP_DISABLE (DISABLE_VOLTAGE; FAULT_RESET for a
drive in FAULT, with the bit-7 edge; until every drive is SWITCH_ON_DISABLED
or a timeout) → DONE.  A drive whose TPDOs stopped (SYNC loss) is asked for
its statusword by SDO from a helper thread, so its state is still known.
"""

from __future__ import annotations

import collections
import gc
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import can

from . import cia402
from .cia402 import Command, State
from .log import FrameLog
from .monitor import (MISSED_CYCLES_FAULT, MISSED_CYCLES_MIN_S, STALE_TPDO_CYCLES, STALE_TPDO_MIN_S, AxisEstimator,
                      AxisStats, Fault, FaultKind)

__all__ = ["Feedback", "CyclicLoop", "LoopResult", "Phase", "SPIN_NS", "try_realtime"]

#: Spin this long before each deadline (sleep before that).
SPIN_NS = 300_000
#: GIL switch interval while the loop runs (s); Python's default is 5 ms.  0.5 ms: a thread holding the
#: GIL when the loop wakes is forced out within the spin window, and the short jobs of the other threads
#: (a drive's SYNC, a TPDO) finish without being cut in pieces (measured: 50 us gave p99 lateness ~100 us,
#: 0.5 ms ~0.1 us).
SWITCH_INTERVAL_S = 5e-4
#: Wait this long for the first TPDO of every drive after NMT start (s, at least 50 cycles).
FEEDBACK_TIMEOUT_S = 1.0
#: Settling: at least this long, at most SETTLE_MAX_S, until every axis is within SETTLE_TOL_COUNTS.
SETTLE_MIN_S = 0.1
SETTLE_MAX_S = 2.0
SETTLE_TOL_COUNTS = 2
SETTLE_CONSECUTIVE = 10
#: Time for the disable steps at the end (s).
DISABLE_TIMEOUT_S = 1.0
#: Grace after NMT start before a heartbeat state other than OPERATIONAL is a fault (s).
NMT_GRACE_S = 0.5

_HB_STATE_MASK = 0x7F
_STOPPED = frozenset({State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, State.FAULT})


class Phase:
    START = "start"
    WAIT_FEEDBACK = "wait-feedback"
    ENABLE = "enable"
    PREROLL = "preroll"
    STREAM = "stream"
    SETTLE = "settle"
    FINISH = "finish"
    STOP = "stop"
    STOP_DISABLE = "stop-disable"
    DONE = "done"


MOTION_PHASES = (Phase.PREROLL, Phase.STREAM, Phase.SETTLE)


def try_realtime(priority: int = 50, cpu: int | None = None, helpers: bool = True) -> dict[str, Any]:
    """Ask for SCHED_FIFO and pin the calling thread to one CPU; report what worked.

    With ``helpers`` the other threads of the process (receive threads, the
    frame-log writer, and in ``demo`` / the HIL tests the simulated drives,
    which stand in for separate hardware) get SCHED_FIFO ``priority - 10``: on
    a loaded machine a normal-priority receive thread can wait several
    milliseconds for a CPU.  They block on I/O nearly all the time.
    """
    out: dict[str, Any] = {"sched_fifo": False, "priority": None, "affinity": None, "helper_threads": 0,
                           "notes": []}
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        out["sched_fifo"] = True
        out["priority"] = priority
    except (OSError, AttributeError) as exc:
        out["notes"].append(f"SCHED_FIFO refused: {exc}")
    try:
        cpus = sorted(os.sched_getaffinity(0))
        pick = cpu if cpu is not None else cpus[-1]
        os.sched_setaffinity(0, {pick})
        out["affinity"] = [pick]
    except (OSError, AttributeError, IndexError) as exc:
        out["notes"].append(f"CPU affinity refused: {exc}")
    out["_boosted"] = []
    if helpers and out["sched_fifo"]:
        boost_helpers(priority - 10, out["_boosted"])
        out["helper_threads"] = len(out["_boosted"])
    return out


def boost_helpers(priority: int, boosted: list[int]) -> int:
    """Give every other SCHED_OTHER thread of the process SCHED_FIFO ``priority``; returns how many."""
    me = threading.get_native_id()
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    n = 0
    for tid in tids:
        if tid == me or tid in boosted:
            continue
        try:
            if os.sched_getscheduler(tid) == os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, priority)))
                boosted.append(tid)
                n += 1
        except OSError:
            pass
    return n


def _undo_realtime(saved: dict[str, Any], boosted: Sequence[int] = ()) -> None:
    for tid in boosted:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    try:
        if saved.get("policy") is not None:
            os.sched_setscheduler(0, saved["policy"], os.sched_param(saved["prio"]))
    except (OSError, AttributeError):
        pass
    try:
        if saved.get("affinity") is not None:
            os.sched_setaffinity(0, saved["affinity"])
    except (OSError, AttributeError):
        pass


class Feedback(can.Listener):
    """Receive-thread listener: frame log, TPDO / heartbeat / EMCY decoding.

    Attributes (index i = axis)
    ---------------------------
    sw, pos : list of int
        Latest statusword and position actual value (counts).
    tpdo_sync : list of int
        SYNC index current when that TPDO arrived (-1: none yet).
    hb_ns, hb_state : list
        perf_counter_ns of the latest heartbeat and its NMT state byte.
    bootup_ns : list of int
        perf_counter_ns of the latest boot-up message (0: none).
    emcy : deque of (ns, axis, code, register, bytes)
    """

    def __init__(self, nodes: Sequence[int], log: FrameLog):
        self.nodes = list(nodes)
        self.log = log
        J = len(nodes)
        self.tpdo_axis = {cia402.tpdo1_cob_id(n): i for i, n in enumerate(nodes)}
        self.hb_axis = {cia402.heartbeat_cob_id(n): i for i, n in enumerate(nodes)}
        self.emcy_axis = {cia402.emcy_cob_id(n): i for i, n in enumerate(nodes)}
        self.sw = [0] * J
        self.pos = [0] * J
        self.tpdo_sync = [-1] * J
        self.tpdo_ns = [0] * J
        self.tpdo_count = [0] * J
        #: (statusword, position, SYNC index at arrival, TPDO count) per axis, replaced as one tuple
        self.latest: list[tuple[int, int, int, int]] = [(0, 0, -1, 0)] * J
        self.hb_ns = [0] * J
        self.hb_state: list[int | None] = [None] * J
        self.bootup_ns = [0] * J
        self.emcy: collections.deque = collections.deque()
        self.sync_index = -1
        self._unpack = cia402.PDO_STRUCT.unpack_from
        self.tpdo_struct = cia402.PDO_STRUCT

    def set_tpdo_format(self, fmt: str) -> None:
        """Decode TPDOs with ``fmt`` (from the PDO map read at bring-up)."""
        self._unpack = struct.Struct(fmt).unpack_from

    def on_message_received(self, msg: can.Message) -> None:  # receive thread
        self.log.received(msg)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        cid = msg.arbitration_id
        i = self.tpdo_axis.get(cid)
        if i is not None:
            if len(msg.data) >= 6:
                sw, pos = self._unpack(msg.data)
                self.sw[i] = sw
                self.pos[i] = pos
                self.tpdo_ns[i] = time.perf_counter_ns()
                self.tpdo_sync[i] = self.sync_index
                self.tpdo_count[i] += 1
                self.latest[i] = (sw, pos, self.sync_index, self.tpdo_count[i])   # one atomic slot
            return
        i = self.hb_axis.get(cid)
        if i is not None:
            if msg.data:
                st = msg.data[0] & _HB_STATE_MASK
                now = time.perf_counter_ns()
                self.hb_ns[i] = now
                self.hb_state[i] = st
                if st == cia402.NMT_BOOTUP:
                    self.bootup_ns[i] = now
            return
        i = self.emcy_axis.get(cid)
        if i is not None and len(msg.data) >= 3:
            code = msg.data[0] | (msg.data[1] << 8)
            if code != cia402.EMCY_NO_ERROR:
                self.emcy.append((time.perf_counter_ns(), i, code, msg.data[2], bytes(msg.data)))

    def stop(self) -> None:
        pass


@dataclass
class LoopResult:
    """What the cyclic phase produced (turned into the metrics report by the executor)."""

    cycle_s: float
    cycles: int = 0
    missed_cycles: int = 0
    tpdo_late: int = 0
    lateness_ns: list[int] = field(default_factory=list)
    cpu_ns: list[int] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    stop_latency_s: float | None = None
    exit_reason: str = "completed"
    refusal: str | None = None
    final_states: list[State | None] = field(default_factory=list)
    final_error: list[float] = field(default_factory=list)
    stats: list[AxisStats] = field(default_factory=list)
    history: list[tuple] = field(default_factory=list)
    stream_start_s: float | None = None
    realtime: dict[str, Any] = field(default_factory=dict)
    send_errors: int = 0
    missed_at: list[tuple[int, str, int]] = field(default_factory=list)
    #: perf_counter_ns (CLOCK_MONOTONIC) of the first deadline: fault times are relative to it
    t0_ns: int = 0
    #: cycles whose wake-up was at least 0.5 ms late: (k, wake-up ns since t0_ns, lateness ns, phase)
    late_events: list[tuple[int, int, int, str]] = field(default_factory=list)
    unconfirmed_nodes: list[int] = field(default_factory=list)
    stop_states: dict[int, str] = field(default_factory=dict)


class _SdoStatusPoller:
    """Helper thread: reads 0x6041 by SDO of drives whose TPDOs stopped (stop phase only)."""

    def __init__(self, sdo_nodes: dict[int, Any]):
        self.sdo_nodes = sdo_nodes
        self.wanted: set[int] = set()
        self.result: dict[int, tuple[int, int]] = {}      # axis -> (statusword, perf_ns)
        self.reset_requests: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="woodctl-sdo-status", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for axis in list(self.wanted):
                node = self.sdo_nodes.get(axis)
                if node is None:
                    continue
                try:
                    if axis in self.reset_requests:
                        node.sdo.download(0x6040, 0, struct.pack("<H", cia402.CONTROLWORD[Command.DISABLE_VOLTAGE]))
                        node.sdo.download(0x6040, 0, struct.pack("<H", cia402.CONTROLWORD[Command.FAULT_RESET]))
                        self.reset_requests.discard(axis)
                    raw = node.sdo.upload(0x6041, 0)
                    self.result[axis] = (struct.unpack("<H", raw[:2])[0], time.perf_counter_ns())
                except Exception:  # noqa: BLE001 - a dead drive: keep trying until stopped
                    pass
            self._stop.wait(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)


class CyclicLoop:
    """One cyclic run (all phases) on an open bus.

    Parameters
    ----------
    bus : can.BusABC
        The raw bus (frames are logged here, not through a wrapper).
    log : FrameLog
    feedback : Feedback
        Already attached to the receive thread.
    nodes : sequence of int
    rows : list of list of int
        Setpoint table rows (counts), hold included.
    plan_start_counts : list of int
        The plan's first point in counts (for the start check and the pre-roll).
    counts_per_unit, v_max, a_max, start_tolerance, following_error : sequences (per axis, SI)
    cycle_s : float
    heartbeat_ms, heartbeat_timeout_ms : int
    rpdo_format : str
        Struct format of the RPDO (controlword, target).
    rx_alive : callable returning bool
        Whether the receive thread still runs.
    sdo_nodes : dict axis -> canopen node, optional
        For the SDO status poller of drives that stop answering on SYNC.
    sigint_at : float or None
        Injected SIGINT, seconds after streaming starts.
    """

    def __init__(self, bus: can.BusABC, log: FrameLog, feedback: Feedback, nodes: Sequence[int],
                 rows: list[list[int]], plan_start_counts: list[int], counts_per_unit: Sequence[float],
                 v_max: Sequence[float], a_max: Sequence[float], start_tolerance: Sequence[float],
                 following_error: Sequence[float], cycle_s: float, heartbeat_ms: int, heartbeat_timeout_ms: int,
                 rpdo_format: str = "<Hi", rx_alive: Callable[[], bool] = lambda: True,
                 sdo_nodes: dict[int, Any] | None = None, sigint_at: float | None = None,
                 names: Sequence[str] | None = None, realtime: bool = True, record_history: bool = True,
                 send_timeout_s: float | None = None, install_signals: bool = True):
        self.bus = bus
        self.log = log
        self.fb = feedback
        self.nodes = list(nodes)
        self.J = len(nodes)
        self.rows = rows
        self.plan_start = list(plan_start_counts)
        self.cpu = [float(c) for c in counts_per_unit]
        self.v_max = list(v_max)
        self.a_max = list(a_max)
        self.start_tol = list(start_tolerance)
        self.fe_window = [fe * c for fe, c in zip(following_error, self.cpu)]
        self.cycle_s = float(cycle_s)
        self.cycle_ns = int(round(cycle_s * 1e9))
        self.hb_every = max(1, int(round(heartbeat_ms * 1e-3 / cycle_s)))
        self.hb_timeout_ns = int(heartbeat_timeout_ms * 1e6)
        self.rpdo_struct = struct.Struct(rpdo_format)
        self.rx_alive = rx_alive
        self.sdo_nodes = sdo_nodes or {}
        self.sigint_at = sigint_at
        self.names = list(names) if names is not None else [f"J{i + 1}" for i in range(self.J)]
        self.realtime = realtime
        self.record_history = record_history
        self.send_timeout_s = send_timeout_s if send_timeout_s is not None else min(0.5 * cycle_s, 0.01)
        self.signal_flag: tuple[str, int] | None = None
        self.install_signals = install_signals
        self.next_wake_ns = 0
        self.running = False
        # frames
        self.sync_msg = can.Message(arbitration_id=cia402.SYNC_COB_ID, data=b"", is_extended_id=False)
        self.hb_msg = can.Message(arbitration_id=cia402.EXECUTOR_HEARTBEAT_COB_ID, data=[cia402.NMT_OPERATIONAL],
                                  is_extended_id=False)
        self.rpdo_msgs = [can.Message(arbitration_id=cia402.rpdo1_cob_id(n), data=bytearray(6), is_extended_id=False)
                          for n in nodes]

    # ------------------------------------------------------------------ helpers
    def gate(self) -> bool:
        """True while the loop is idle long enough for the log writer to run."""
        if not self.running:
            return True
        return time.perf_counter_ns() < self.next_wake_ns - 300_000

    def _send(self, msg: can.Message, res: LoopResult) -> bool:
        try:
            self.bus.send(msg, timeout=self.send_timeout_s)
        except can.CanError as exc:
            res.send_errors += 1
            self._send_error = f"0x{msg.arbitration_id:03X}: {exc}"
            return False
        self.log.sent(msg.arbitration_id, bytes(msg.data))
        return True

    def _nmt(self, command: int, res: LoopResult) -> None:
        for n in self.nodes:
            self._send(can.Message(arbitration_id=cia402.NMT_COB_ID, data=[command, n], is_extended_id=False), res)

    def on_signal(self, signum: int, frame: Any = None) -> None:
        """Signal handler body: remember the first SIGINT/SIGTERM (the loop reacts next cycle)."""
        if self.signal_flag is None:
            self.signal_flag = ("sigint" if signum == signal.SIGINT else "sigterm", time.perf_counter_ns())

    # ------------------------------------------------------------------ run
    def run(self) -> LoopResult:
        """Run every phase until DONE; never raises for a bus fault (it is in the result)."""
        res = LoopResult(cycle_s=self.cycle_s)
        J = self.J
        res.stats = [AxisStats() for _ in range(J)]
        est = [AxisEstimator(self.cycle_s, 1.0 / c) for c in self.cpu]
        fb = self.fb
        cyc = self.cycle_ns
        cw = [cia402.CONTROLWORD[Command.DISABLE_VOLTAGE]] * J
        last_cw = list(cw)
        target = [0] * J
        applied_target = [0] * J          # target sent in this cycle
        prev_target = [0] * J             # target sent in the previous cycle
        # targets sent in the last 5 cycles: the TPDO answering SYNC k-1 shows the axis after one cycle of
        # following the target applied at SYNC k-2, i.e. the one sent in cycle k-3 (see woodctl.sim.drive).
        # The following error is the distance from the actual position to the targets of cycles k-4..k-2:
        # one cycle of uncertainty either way in when a TPDO was sampled (late TPDOs, slow hosts) must not
        # read as a cycle's worth of motion.
        sent_ring = [[0] * J for _ in range(5)]
        last_counts = [0] * J             # TPDOs received per drive, at the previous cycle
        base: list[int | None] = [None] * J   # SYNC index minus TPDO count when the drive was in step
        steady = [0] * J                  # cycles in a row with exactly one timely TPDO
        states: list[State | None] = [None] * J
        rpdo_on = False
        phase = Phase.START
        phase_k = 0
        k_stream0 = None
        preroll: list[list[int]] = []
        settle_ok = 0
        first_fault_ns: int | None = None
        stopped_ns: int | None = None
        missed_run = 0
        sigint_sent = False
        self._send_error = None
        reported: set[tuple[int | None, str]] = set()
        poller: _SdoStatusPoller | None = None
        hist = res.history
        lat = res.lateness_ns
        cpus = res.cpu_ns
        rows = self.rows
        n_rows = len(rows)
        pack = self.rpdo_struct.pack_into
        perf = time.perf_counter_ns
        tcpu = time.thread_time_ns
        sleep = time.sleep
        t_start_ns = 0
        boost_every = max(1, int(0.25 / self.cycle_s)) if self.realtime else 0
        boost_early = int(1.0 / self.cycle_s)
        missed_fault = max(MISSED_CYCLES_FAULT, int(math.ceil(MISSED_CYCLES_MIN_S / self.cycle_s - 1e-9)))
        stale_cycles = max(STALE_TPDO_CYCLES, int(math.ceil(STALE_TPDO_MIN_S / self.cycle_s - 1e-9)))
        feedback_deadline_cycles = max(50, int(math.ceil(FEEDBACK_TIMEOUT_S / self.cycle_s)))

        # signals (only possible from the main thread)
        old_handlers = {}
        if self.install_signals and threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                old_handlers[s] = signal.signal(s, self.on_signal)
        saved_rt: dict[str, Any] = {}
        if self.realtime:
            try:
                saved_rt = {"policy": os.sched_getscheduler(0), "prio": os.sched_getparam(0).sched_priority,
                            "affinity": os.sched_getaffinity(0)}
            except (OSError, AttributeError):
                saved_rt = {}
            res.realtime = try_realtime()
        else:
            res.realtime = {"sched_fifo": False, "priority": None, "affinity": None, "notes": ["not requested"]}
        res.realtime["switch_interval_s"] = SWITCH_INTERVAL_S
        old_switch = sys.getswitchinterval()
        gc_was = gc.isenabled()
        gc.collect()
        gc.disable()
        sys.setswitchinterval(SWITCH_INTERVAL_S)

        def fault(kind: str, axis: int | None, detail: str, now_ns: int, k: int) -> None:
            nonlocal first_fault_ns
            node = None if axis is None else self.nodes[axis]
            key = (node, kind)
            if key in reported:
                return
            reported.add(key)
            res.faults.append(Fault((now_ns - t_start_ns) / 1e9, node, kind, detail, k))
            if first_fault_ns is None:
                first_fault_ns = now_ns

        self.running = True
        t_next = perf() + 2 * cyc
        t_start_ns = t_next
        res.t0_ns = t_start_ns
        k = 0
        try:
            while phase != Phase.DONE:
                # ---------------------------------------------------------- wait for the deadline
                self.next_wake_ns = t_next
                rem = t_next - perf()
                if rem > SPIN_NS:
                    sleep((rem - SPIN_NS) * 1e-9)
                now = perf()
                while now < t_next:
                    now = perf()
                c0 = tcpu()
                late = now - t_next
                if late >= 500_000:
                    res.late_events.append((k, now - t_start_ns, int(late), phase))
                if late >= cyc:
                    skipped = late // cyc
                    res.missed_cycles += skipped
                    res.missed_at.append((k, phase, int(late)))
                    missed_run += skipped
                    t_next += skipped * cyc         # the next deadline on the grid; k (SYNCs sent) goes on by one
                    late = now - t_next
                else:
                    missed_run = 0
                lat.append(late)
                # ---------------------------------------------------------- feedback snapshot, then send
                # taken before SYNC k goes out, so no answer to SYNC k can be in it (TPDOs answering SYNC
                # k-1 and earlier only); the receive thread keeps writing the live lists
                snap = list(fb.latest)
                sws = [x[0] for x in snap]
                pos = [x[1] for x in snap]
                syncs = [x[2] for x in snap]
                counts = [x[3] for x in snap]
                fb.sync_index = k
                ok = self._send(self.sync_msg, res)
                if rpdo_on:
                    for m in self.rpdo_msgs:
                        ok = self._send(m, res) and ok
                if k % self.hb_every == 0:
                    ok = self._send(self.hb_msg, res) and ok
                if phase == Phase.START:
                    self._nmt(0x01, res)           # NMT start, right after the first executor heartbeat
                    phase, phase_k = Phase.WAIT_FEEDBACK, k
                # ---------------------------------------------------------- feedback
                for i in range(J):
                    applied_target[i] = target[i] if rpdo_on else applied_target[i]
                fresh = [False] * J
                fresh_est = [False] * J
                ages = [0] * J
                for i in range(J):
                    age = (k - 1) - syncs[i]
                    ages[i] = age
                    # Which SYNC does the latest TPDO answer?  A drive answers every SYNC once, in order, so
                    # with SYNCs 0..k-1 sent and counts[i] TPDOs received since a baseline, ``owed`` answers are
                    # still on their way and the latest one answers SYNC k-1-owed.  Only owed == 0 is a sample
                    # at the expected instant; the estimator skips the others (a sample one cycle off in time
                    # reads as an acceleration spike).  A lost TPDO would leave owed at 1 for good: 50 cycles
                    # in a row with exactly one timely TPDO each re-baseline it.
                    new = counts[i] - last_counts[i]
                    last_counts[i] = counts[i]
                    if syncs[i] >= 0 and age <= 0 and base[i] is None:
                        base[i] = k - counts[i]
                    owed = 0
                    if base[i] is not None:
                        owed = k - base[i] - counts[i]
                        steady[i] = steady[i] + 1 if (new == 1 and age <= 0) else 0
                        if owed < 0 or (owed > 0 and steady[i] >= 50):
                            base[i] = k - counts[i]
                            owed = 0
                    fresh_est[i] = age <= 0 and syncs[i] >= 0 and new >= 1 and owed == 0
                    if syncs[i] >= 0:
                        try:
                            states[i] = cia402.decode_statusword(sws[i])
                        except cia402.InvalidStatusword:
                            states[i] = None
                    if age <= 0 and syncs[i] >= 0:
                        fresh[i] = True
                    elif phase in MOTION_PHASES or phase == Phase.ENABLE:
                        res.tpdo_late += 1
                if poller is not None:
                    for i, (sw, _ns) in list(poller.result.items()):
                        if not fresh[i]:
                            try:
                                states[i] = cia402.decode_statusword(sw)
                            except cia402.InvalidStatusword:
                                pass
                # ---------------------------------------------------------- monitor (motion phases)
                if phase in MOTION_PHASES:
                    f_lo, f_mid, f_hi = sent_ring[(k - 4) % 5], sent_ring[(k - 3) % 5], sent_ring[(k - 2) % 5]
                    for i in range(J):
                        e = est[i]
                        if fresh_est[i]:
                            e.update(pos[i] / self.cpu[i])
                        else:
                            e.predict()
                        st = res.stats[i]
                        av = abs(e.v)
                        aa = abs(e.a)
                        if av > st.max_est_velocity:
                            st.max_est_velocity = av
                        if aa > st.max_est_acceleration:
                            st.max_est_acceleration = aa
                        if fresh_est[i]:
                            p_i = pos[i]
                            fe_u = abs(f_mid[i] - p_i) / self.cpu[i]          # nominal, reported
                            if fe_u > st.max_following_error:
                                st.max_following_error = fe_u
                            lo = min(f_lo[i], f_mid[i], f_hi[i])
                            hi = max(f_lo[i], f_mid[i], f_hi[i])
                            fe = lo - p_i if p_i < lo else (p_i - hi if p_i > hi else 0)   # robust, checked
                            if fe > self.fe_window[i]:
                                fault(FaultKind.FOLLOWING_ERROR, i, f"|target - actual| = {fe_u:.6g} over window "
                                      f"{self.fe_window[i] / self.cpu[i]:g}", now, k)
                    if self.record_history:
                        # the TPDO read now answers SYNC k-1, where the drive applied the row sent in cycle k-2
                        hist.append(((k - 2 - k_stream0) * self.cycle_s if k_stream0 is not None else
                                     -(len(preroll) - (k - 2 - phase_k)) * self.cycle_s,
                                     tuple(prev_target), tuple(pos), tuple(e.v for e in est),
                                     tuple(e.a for e in est), tuple(fresh)))
                prev_target = list(applied_target)
                sent_ring[k % 5] = prev_target
                # ---------------------------------------------------------- watchdogs
                if phase not in (Phase.START, Phase.DONE):
                    if not ok:
                        fault(FaultKind.SEND_ERROR, None, self._send_error or "send failed", now, k)
                    if missed_run >= missed_fault:
                        fault(FaultKind.MISSED_CYCLES, None, f"{missed_run} cycles missed in a row", now, k)
                    if k % 8 == 0 and not self.rx_alive():
                        fault(FaultKind.RX_THREAD, None, "receive thread is not running", now, k)
                    while fb.emcy:
                        ns, i, code, reg, raw = fb.emcy.popleft()
                        fault(FaultKind.EMCY, i, f"EMCY 0x{code:04X} register 0x{reg:02X} ({raw.hex()})", ns, k)
                    if self.signal_flag is not None:
                        kind, ns = self.signal_flag
                        fault(kind, None, f"{kind.upper()} received", ns, k)
                    for i in range(J):
                        # a heartbeat counts from the loop's start: every drive must produce one within the timeout
                        hb = fb.hb_ns[i]
                        ref = hb if hb > t_start_ns else t_start_ns
                        if now - ref > self.hb_timeout_ns:
                            fault(FaultKind.HEARTBEAT_LOSS, i, f"no heartbeat for {(now - ref) / 1e6:.1f} ms "
                                  f"(timeout {self.hb_timeout_ns / 1e6:g} ms)", now, k)
                        hs = fb.hb_state[i]
                        if (hs is not None and hs != cia402.NMT_OPERATIONAL and hb > t_start_ns
                                and (phase == Phase.ENABLE or phase in MOTION_PHASES)
                                and now - t_start_ns > NMT_GRACE_S * 1e9):
                            fault(FaultKind.NMT_STATE, i, f"heartbeat reports NMT state 0x{hs:02X}", now, k)
                    if phase in MOTION_PHASES or phase == Phase.ENABLE:
                        for i in range(J):
                            if ages[i] >= stale_cycles and syncs[i] >= 0:
                                fault(FaultKind.TPDO_STALE, i, f"no TPDO for {ages[i]} cycles", now, k)
                            s = states[i]
                            if s in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                                fault(FaultKind.DRIVE_FAULT, i, f"statusword 0x{sws[i]:04X} ({s.name})", now, k)
                            elif phase in MOTION_PHASES and s is not State.OPERATION_ENABLED and fresh[i]:
                                fault(FaultKind.DRIVE_STATE, i, f"drive left OPERATION_ENABLED: "
                                      f"{s.name if s else hex(sws[i])}", now, k)
                    if (self.sigint_at is not None and not sigint_sent and k_stream0 is not None
                            and (k - k_stream0) * self.cycle_s >= self.sigint_at):
                        sigint_sent = True
                        os.kill(os.getpid(), signal.SIGINT)
                # ---------------------------------------------------------- phase logic
                if first_fault_ns is not None and phase not in (Phase.STOP, Phase.STOP_DISABLE, Phase.DONE):
                    phase, phase_k = Phase.STOP, k
                    if self.sdo_nodes:
                        poller = _SdoStatusPoller(self.sdo_nodes)
                if phase == Phase.WAIT_FEEDBACK:
                    if all(syncs[i] >= 0 and ages[i] <= 0 for i in range(J)):
                        far = []
                        for i in range(J):
                            d = abs(self.plan_start[i] - pos[i]) / self.cpu[i]
                            if d > self.start_tol[i]:
                                far.append(f"axis {i + 1} ({self.names[i]}, node {self.nodes[i]}) is {d:.6g} from "
                                           f"the plan's first point (tolerance {self.start_tol[i]:g})")
                        if far:
                            res.refusal = "; ".join(far)
                            self._nmt(0x80, res)                       # back to pre-operational
                            phase = Phase.DONE
                        else:
                            for i in range(J):
                                target[i] = pos[i]
                                est[i].reset(pos[i] / self.cpu[i])
                            applied_target = list(target)
                            prev_target = list(target)
                            sent_ring = [list(target) for _ in range(5)]
                            rpdo_on = True
                            preroll = _blend(list(pos), self.plan_start, self.cpu, self.v_max, self.a_max,
                                             self.cycle_s)
                            phase, phase_k = Phase.ENABLE, k
                    elif k - phase_k > feedback_deadline_cycles:
                        missing = [self.nodes[i] for i in range(J) if syncs[i] < 0]
                        fault(FaultKind.TPDO_STALE, None, f"no TPDO after NMT start from node(s) "
                              f"{', '.join(map(str, missing)) or '?'} within {FEEDBACK_TIMEOUT_S:g} s", now, k)
                        phase, phase_k = Phase.STOP, k
                elif phase == Phase.ENABLE:
                    if all(s is State.OPERATION_ENABLED for s in states) and all(fresh):
                        phase, phase_k = (Phase.PREROLL if preroll else Phase.STREAM), k
                        if phase == Phase.STREAM:
                            k_stream0 = k + 1
                    elif (k - phase_k) * self.cycle_s > cia402.ENABLE_TIMEOUT_S:
                        bad = [f"node {self.nodes[i]} {states[i].name if states[i] else '?'}" for i in range(J)
                               if states[i] is not State.OPERATION_ENABLED]
                        fault(FaultKind.ENABLE_TIMEOUT, None, "not OPERATION_ENABLED after "
                              f"{cia402.ENABLE_TIMEOUT_S:g} s: {', '.join(bad)}", now, k)
                        phase, phase_k = Phase.STOP, k
                    else:
                        for i in range(J):
                            cw[i] = _cw_toward(states[i], State.OPERATION_ENABLED, last_cw[i])
                if phase == Phase.PREROLL:
                    j = k - phase_k
                    if j < len(preroll):
                        target = list(preroll[j])
                    else:
                        phase, phase_k = Phase.STREAM, k
                        k_stream0 = k
                if phase == Phase.STREAM:
                    if k_stream0 is None:
                        k_stream0 = k
                    if res.stream_start_s is None:
                        res.stream_start_s = (k_stream0 - 0) * self.cycle_s
                    s_idx = k - k_stream0 + 1     # row sent at the next deadline
                    if s_idx >= n_rows - 1:
                        s_idx = n_rows - 1
                        phase, phase_k = Phase.SETTLE, k
                        settle_ok = 0
                    target = rows[s_idx]
                    for i in range(J):
                        cw[i] = cia402.CONTROLWORD[Command.ENABLE_OPERATION]
                elif phase == Phase.SETTLE:
                    target = rows[-1]
                    if all(fresh[i] and abs(pos[i] - target[i]) <= SETTLE_TOL_COUNTS for i in range(J)):
                        settle_ok += 1
                    else:
                        settle_ok = 0
                    t_settle = (k - phase_k) * self.cycle_s
                    if (t_settle >= SETTLE_MIN_S and settle_ok >= SETTLE_CONSECUTIVE) or t_settle >= SETTLE_MAX_S:
                        res.final_error = [abs(pos[i] - target[i]) / self.cpu[i] for i in range(J)]
                        phase, phase_k = Phase.FINISH, k
                if phase == Phase.FINISH:
                    for i in range(J):
                        cw[i] = _cw_toward(states[i], State.SWITCH_ON_DISABLED, last_cw[i])
                    if (all(s is State.SWITCH_ON_DISABLED for s in states) and k > phase_k + 1) or \
                            (k - phase_k) * self.cycle_s > DISABLE_TIMEOUT_S:
                        self._nmt(0x80, res)
                        phase = Phase.DONE
                elif phase == Phase.STOP:
                    unconfirmed = []
                    for i in range(J):
                        cw[i] = _cw_toward(states[i], State.QUICK_STOP_ACTIVE, last_cw[i])
                        if poller is not None and ages[i] >= stale_cycles:
                            poller.wanted.add(i)
                    all_stopped = all(s in _STOPPED for s in states)
                    if all_stopped and stopped_ns is None:
                        stopped_ns = now
                    if all_stopped or (k - phase_k) * self.cycle_s > cia402.QUICK_STOP_TIMEOUT_S:
                        for i in range(J):
                            if states[i] not in _STOPPED:
                                unconfirmed.append(self.nodes[i])
                        res.unconfirmed_nodes = unconfirmed
                        res.stop_states = {self.nodes[i]: (states[i].name if states[i] else "UNKNOWN")
                                           for i in range(J)}
                        phase, phase_k = Phase.STOP_DISABLE, k
                elif phase == Phase.STOP_DISABLE:
                    for i in range(J):
                        cw[i] = _cw_toward(states[i], State.SWITCH_ON_DISABLED, last_cw[i])
                        if poller is not None and i in poller.wanted and states[i] is State.FAULT and \
                                (k - phase_k) % 25 == 1:
                            poller.reset_requests.add(i)
                    done = all(s is State.SWITCH_ON_DISABLED for s in states) and k > phase_k + 1
                    if done or (k - phase_k) * self.cycle_s > DISABLE_TIMEOUT_S + cia402.FAULT_RESET_TIMEOUT_S:
                        self._nmt(0x80, res)
                        phase = Phase.DONE
                # ---------------------------------------------------------- pack next cycle's RPDOs
                if rpdo_on:
                    for i in range(J):
                        pack(self.rpdo_msgs[i].data, 0, cw[i], target[i])
                        last_cw[i] = cw[i]
                if boost_every and (k % boost_every == 0 or (k < boost_early and k % 5 == 0)) \
                        and res.realtime.get("sched_fifo"):
                    # threads started after the loop (canopen heartbeat tasks restarted on NMT start...)
                    res.realtime["helper_threads"] += boost_helpers(res.realtime["priority"] - 10,
                                                                    res.realtime["_boosted"])
                cpus.append(tcpu() - c0)
                k += 1
                t_next += cyc
            res.cycles = k
        finally:
            self.running = False
            sys.setswitchinterval(old_switch)
            if gc_was:
                gc.enable()
            if self.realtime:
                _undo_realtime(saved_rt, res.realtime.pop("_boosted", ()))
            for s, h in old_handlers.items():
                signal.signal(s, h)
            if poller is not None:
                poller.close()
        res.final_states = list(states)
        if not res.final_error:
            res.final_error = [abs(target[i] - fb.pos[i]) / self.cpu[i] for i in range(J)]
        if first_fault_ns is not None:
            res.faults.sort(key=lambda f: f.time_s)
            first = res.faults[0]
            res.exit_reason = "interrupted" if first.kind in (FaultKind.SIGINT, FaultKind.SIGTERM) else "fault"
            if stopped_ns is not None:
                res.stop_latency_s = max(0.0, (stopped_ns - first_fault_ns) / 1e9)
        elif res.refusal is not None:
            res.exit_reason = "refused"
        return res


def _cw_toward(state: State | None, target: State, last_cw: int) -> int:
    """Controlword that moves a drive from ``state`` toward ``target`` (fault reset with its bit-7 edge)."""
    if state is None:
        return cia402.CONTROLWORD[Command.DISABLE_VOLTAGE]
    cmd = cia402.next_command(state, target)
    if cmd is None:
        cmd = cia402.hold_command(target)
        if state is State.FAULT or state is State.FAULT_REACTION_ACTIVE:
            return cia402.CONTROLWORD[Command.DISABLE_VOLTAGE] if target is not State.QUICK_STOP_ACTIVE \
                else cia402.CONTROLWORD[Command.QUICK_STOP]
    if cmd is Command.FAULT_RESET and last_cw & cia402.CW_FAULT_RESET:
        return cia402.CONTROLWORD[Command.DISABLE_VOLTAGE]       # bit 7 low first: reset acts on the edge
    return cia402.CONTROLWORD[cmd]


def _blend(start: list[int], end: list[int], cpu: list[float], v_max: list[float], a_max: list[float],
           dt: float) -> list[list[int]]:
    """Rest-to-rest quintic from ``start`` to ``end`` (counts) within half of v_max and a_max; [] when equal."""
    d = [abs(e - s) / c for s, e, c in zip(start, end, cpu)]
    if all(abs(e - s) < 1 for s, e in zip(start, end)):
        return []
    T = dt
    for di, v, a in zip(d, v_max, a_max):
        T = max(T, 1.875 * di / (0.5 * v), math.sqrt(5.7735 * di / (0.5 * a)))
    n = int(math.ceil(T / dt))
    out = []
    for j in range(1, n + 1):
        s = j / n
        b = s * s * s * (10 - 15 * s + 6 * s * s)
        out.append([int(round(s0 + (e - s0) * b)) for s0, e in zip(start, end)])
    return out
