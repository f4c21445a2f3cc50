"""One master per bus: listen before bring-up, and watch for another master while streaming.

A CAN bus has one NMT master and one SYNC producer.  Before the executor sends
its first frame it listens (:func:`refuse_other_master`) for
``listen_window_s`` (at least 1.5 executor heartbeat periods and 100 ms): a
SYNC (0x080), an executor heartbeat (0x77F), an NMT command (0x000), or an SDO
request or RPDO to one of its drives (0x600 + node, 0x200 + node) from
someone else means another master is on the bus, and the run is refused
(exit 2, naming what was heard) with nothing sent.  While streaming, a SYNC
or NMT command that is not the executor's own is a fault
(``FaultKind.OTHER_MASTER``: controlled stop, report, exit 4).

:class:`MasterWatch` is fed by the receive thread
(:class:`~woodctl.bus.loop.receiver.Feedback` calls :meth:`MasterWatch.saw` for
the identifiers above; the executor's own frames never come back: the bus
does not echo them, and an echo has ``is_rx`` False).  Standard library only.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from ..cia402 import profile as cia402
from ..errors import UsageError

__all__ = ["MasterWatch", "listen_window_s", "refuse_other_master", "MIN_LISTEN_S"]

#: Shortest listening window before bring-up, s.
MIN_LISTEN_S = 0.1
_NMT = cia402.NMT_COB_ID
_SYNC = 0x080
_HB = cia402.EXECUTOR_HEARTBEAT_COB_ID
_RPDO_BASE = 0x200


class MasterWatch:
    """What another master sent (see the module docstring).

    Parameters
    ----------
    nodes : sequence of int
        The executor's drives.
    clock : callable
        Nanosecond clock of the records.
    """

    def __init__(self, nodes: Sequence[int], clock: Callable[[], int] = time.perf_counter_ns) -> None:
        self.ids = {_NMT, _SYNC, _HB} | {cia402.SDO_RX_BASE + n for n in nodes} | {_RPDO_BASE + n for n in nodes}
        self.clock = clock
        self.heard: list[tuple[int, str]] = []
        self.armed = False
        self._reported = 0

    def saw(self, msg: Any) -> None:
        """Record a frame with one of ``ids`` (receive thread)."""
        if getattr(msg, "is_rx", True) is False or len(self.heard) >= 16:
            return
        cid = msg.arbitration_id
        if self.armed and cid not in (_NMT, _SYNC):
            return  # while streaming only SYNC and NMT commands are faults
        self.heard.append((self.clock(), describe_frame(cid, bytes(msg.data))))

    def first(self) -> str | None:
        """The first frame heard, described, or None."""
        return self.heard[0][1] if self.heard else None

    def arm(self) -> None:
        """From now on (our own SYNC and NMT start) a foreign SYNC or NMT command is a fault."""
        self.heard.clear()
        self._reported = 0
        self.armed = True

    def new_fault(self) -> str | None:
        """A description of a foreign SYNC/NMT heard since :meth:`arm` and not reported yet, else None."""
        if not self.armed or len(self.heard) <= self._reported:
            return None
        self._reported = len(self.heard)
        return "another master on the bus: " + self.heard[self._reported - 1][1]


def describe_frame(cid: int, data: bytes) -> str:
    """``"NMT command 0x82 (reset communication) to node 3 (0x000)"``, ``"SYNC (0x080)"``, ..."""
    if cid == _NMT:
        cmd = data[0] if data else -1
        what = {0x01: "start", 0x02: "stop", 0x80: "pre-operational", 0x81: "reset node", 0x82: "reset communication"}
        node = data[1] if len(data) > 1 else -1
        to = "all nodes" if node == 0 else f"node {node}"
        return f"NMT command 0x{cmd & 0xFF:02X} ({what.get(cmd, 'unknown')}) to {to} (0x000)"
    if cid == _SYNC:
        return "SYNC (0x080)"
    if cid == _HB:
        return f"an executor heartbeat (0x{_HB:03X})"
    if cia402.SDO_RX_BASE < cid <= cia402.SDO_RX_BASE + 0x7F:
        return f"an SDO request to node {cid - cia402.SDO_RX_BASE} (0x{cid:03X})"
    return f"an RPDO to node {cid - _RPDO_BASE} (0x{cid:03X})"


def listen_window_s(heartbeat_ms: float, cycle_s: float) -> float:
    """How long to listen before bring-up, s: 1.5 executor heartbeat periods plus two cycles, at least 0.1 s."""
    return max(MIN_LISTEN_S, 1.5 * heartbeat_ms * 1e-3 + 2.0 * cycle_s)


def refuse_other_master(watch: MasterWatch, window_s: float, where: str, check: Callable[[], None]) -> float:
    """Listen for ``window_s``; exit 2 naming what was heard when another master is on the bus.

    Parameters
    ----------
    watch : MasterWatch
        Fed by the receive thread, which is running.
    window_s : float
        Listening time, s.
    where : str
        ``--interface I --channel C`` for the message.
    check : callable
        Called every few ms (raises on a signal).

    Returns
    -------
    float
        The time listened, s.

    Raises
    ------
    UsageError
        (exit 2) a frame of another master was heard; nothing was sent.
    """
    t0 = time.monotonic()
    while time.monotonic() - t0 < window_s and not watch.heard:
        check()
        time.sleep(0.005)
    heard = watch.first()
    if heard is not None:
        raise UsageError(
            f"{where}: another master is on the bus: heard {heard} within {time.monotonic() - t0:.2f} s of "
            "listening; refusing to start (nothing was sent)"
        )
    return time.monotonic() - t0
