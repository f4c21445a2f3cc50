"""The executor's one receive thread: decodes feedback, logs frames, feeds canopen's SDO client.

:class:`Feedback` decodes, per axis, the TPDOs (statusword, position, the
SYNC index current when it arrived, a running count), heartbeats and
boot-ups, EMCYs and the answers to the loop's own status requests by SDO
(0x6041 read, used when a drive's TPDOs stopped).  The latest TPDO of each
axis is one tuple replaced at once, so the loop's snapshot is consistent.

:class:`Receiver` is the thread: ``bus.recv`` (the GIL is released while it
waits), :class:`Feedback`, SDO responses to canopen (bring-up and the last
SDO writes), and the frame log's :meth:`~woodctl.bus.log.FrameLog.pump`
while the loop is idle.  It replaces python-can's ``Notifier`` and the
separate log-writer thread: the executor's process runs the loop and this
thread, nothing else (docs/results.md §4 explains why).
"""

from __future__ import annotations

import collections
import struct
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can

from ...cia402 import profile as cia402
from ..listen import MasterWatch
from ..log import FrameLog

__all__ = ["Feedback", "Receiver", "sdo_read_request", "sdo_write_u16_request"]

_HB_STATE_MASK = 0x7F
_SDO_TX_END = cia402.SDO_TX_BASE + 0x80
_SDO_UPLOAD_2 = 0x4B  # expedited upload response, 2 data bytes
#: receive timeout of the thread (bounds how long stop() waits and how often the log is written), s
RECV_TIMEOUT_S = 0.005


def sdo_read_request(node: int, index: int, sub: int = 0) -> can.Message:
    """Expedited SDO upload request (CiA 301 initiate upload, client -> server 0x600 + node)."""
    return can.Message(
        arbitration_id=cia402.SDO_RX_BASE + node,
        is_extended_id=False,
        data=bytes([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0]),
    )


def sdo_write_u16_request(node: int, index: int, sub: int, value: int) -> can.Message:
    """Expedited SDO download of a 16-bit value (initiate download, 2 bytes)."""
    return can.Message(
        arbitration_id=cia402.SDO_RX_BASE + node,
        is_extended_id=False,
        data=bytes([0x2B, index & 0xFF, index >> 8, sub, value & 0xFF, value >> 8, 0, 0]),
    )


class Feedback:
    """Feedback decoding (called on the receive thread; the loop reads the attributes).

    Attributes (index i = axis)
    ---------------------------
    latest : list of (statusword, position, SYNC index at arrival, TPDO count)
        The newest TPDO of each axis, replaced as one tuple (SYNC index -1: none yet).
    hb_ns, hb_state : list
        perf_counter_ns of the latest heartbeat and its NMT state byte (None: none yet).
    bootup_ns : list of int
        perf_counter_ns of the latest boot-up message (0: none).
    emcy : deque of (ns, axis, code, register, bytes)
    sdo_status : dict axis -> (statusword, ns)
        Answers to :func:`sdo_read_request` of 0x6041.
    sync_index : int
        Set by the loop before it sends SYNC k.
    """

    def __init__(self, nodes: Sequence[int], log: FrameLog, clock: Callable[[], int] = time.perf_counter_ns):
        self.nodes = list(nodes)
        self.log = log
        self.clock = clock
        n = len(nodes)
        self.tpdo_axis = {cia402.tpdo1_cob_id(node): i for i, node in enumerate(nodes)}
        self.hb_axis = {cia402.heartbeat_cob_id(node): i for i, node in enumerate(nodes)}
        self.emcy_axis = {cia402.emcy_cob_id(node): i for i, node in enumerate(nodes)}
        self.sdo_axis = {cia402.SDO_TX_BASE + node: i for i, node in enumerate(nodes)}
        self.latest: list[tuple[int, int, int, int]] = [(0, 0, -1, 0)] * n
        self.tpdo_count = [0] * n
        self.hb_ns = [0] * n
        self.hb_state: list[int | None] = [None] * n
        self.bootup_ns = [0] * n
        self.emcy: collections.deque = collections.deque()
        self.sdo_status: dict[int, tuple[int, int]] = {}
        self.sync_index = -1
        self._unpack = cia402.PDO_STRUCT.unpack_from
        self.watch = MasterWatch(nodes, clock)  # another master's frames (woodctl.bus.listen)
        self._watch_ids = frozenset(self.watch.ids)

    def set_tpdo_format(self, fmt: str) -> None:
        """Decode TPDOs with ``fmt`` (from the PDO map read at bring-up)."""
        self._unpack = struct.Struct(fmt).unpack_from

    def on_message_received(self, msg: can.Message) -> None:
        """Log and decode one received frame."""
        si = self.sync_index  # before the log's order lock, which a send of the next SYNC may hold
        self.log.received(msg)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        cid = msg.arbitration_id
        i = self.tpdo_axis.get(cid)
        if i is not None:
            if len(msg.data) >= 6:
                sw, pos = self._unpack(msg.data)
                n = self.tpdo_count[i] + 1
                self.tpdo_count[i] = n
                self.latest[i] = (sw, pos, si, n)  # one atomic slot
            return
        i = self.hb_axis.get(cid)
        if i is not None:
            if msg.data:
                st = msg.data[0] & _HB_STATE_MASK
                now = self.clock()
                self.hb_ns[i] = now
                self.hb_state[i] = st
                if st == cia402.NMT_BOOTUP:
                    self.bootup_ns[i] = now
            return
        i = self.emcy_axis.get(cid)
        if i is not None:
            if len(msg.data) >= 3:
                code = msg.data[0] | (msg.data[1] << 8)
                self.emcy.append((self.clock(), i, code, msg.data[2], bytes(msg.data)))  # 0x0000 too: reported
            return
        i = self.sdo_axis.get(cid)
        if (
            i is not None
            and len(msg.data) >= 6
            and msg.data[0] == _SDO_UPLOAD_2
            and msg.data[1] == 0x41
            and msg.data[2] == 0x60
        ):
            self.sdo_status[i] = (msg.data[4] | (msg.data[5] << 8), self.clock())
        elif cid in self._watch_ids:
            self.watch.saw(msg)


class Receiver:
    """The receive thread (see the module docstring).

    Parameters
    ----------
    bus : can.BusABC
    feedback : Feedback
    log : FrameLog
    network : canopen.Network, optional
        Gets the SDO responses (0x580..0x5FF) through ``network.notify``.
    """

    def __init__(self, bus: can.BusABC, feedback: Feedback, log: FrameLog, network: Any = None):
        self.bus = bus
        self.feedback = feedback
        self.log = log
        self.network = network
        self.exception: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="woodctl-rx", daemon=True)
        self._ready = threading.Event()
        self.native_id: int | None = None

    def start(self) -> Receiver:
        """Start the thread; returns once it runs."""
        self._thread.start()
        self._ready.wait(2.0)
        return self

    def _run(self) -> None:
        self.native_id = threading.get_native_id()
        self._ready.set()
        recv, on_msg, pump = self.bus.recv, self.feedback.on_message_received, self.log.pump
        net = self.network
        stop = self._stop
        try:
            while not stop.is_set():
                msg = recv(RECV_TIMEOUT_S)
                if msg is None:
                    pump(16)
                    continue
                on_msg(msg)
                cid = msg.arbitration_id
                if net is not None and cia402.SDO_TX_BASE <= cid < _SDO_TX_END:
                    net.notify(cid, msg.data, msg.timestamp)
                if self.log.pending >= 64:
                    pump(16)
        except BaseException as exc:
            self.exception = exc

    def alive(self) -> bool:
        """True while the thread runs without an error."""
        return self.exception is None and self._thread.is_alive()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread (idempotent)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
