"""Faults the executor detects: their kinds, the report rows, and the log that keeps the first of each.

A fault is recorded once per (node, kind); the first one of the run starts
the controlled stop.  Times are seconds since the first deadline of the
cyclic phase.  A fault can get an attribution later (a missed-deadline fault
learns whether the host froze once the freeze probe has reported, see
:mod:`woodctl.bus.host.hostwatch`); it is appended to its detail.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["FaultKind", "Fault", "FaultLog", "SIGNAL_KINDS"]


class FaultKind(enum.StrEnum):
    """Fault kinds as written in the report (``faults[].kind``)."""

    HEARTBEAT_LOSS = "heartbeat-loss"  # a drive's heartbeat older than the consumer timeout
    NMT_STATE = "nmt-state"  # a drive's heartbeat reports a state other than OPERATIONAL
    EMCY = "emcy"  # an EMCY frame with an error code other than 0
    DRIVE_FAULT = "drive-fault"  # statusword in FAULT / FAULT_REACTION_ACTIVE
    DRIVE_STATE = "drive-state"  # drive left OPERATION_ENABLED on its own (e.g. quick stop)
    FOLLOWING_ERROR = "following-error"  # |target - actual| over the window 0x6065
    TPDO_STALE = "tpdo-stale"  # no fresh TPDO for LoopTimeouts.stale_tpdo_s
    RX_THREAD = "rx-thread"  # the receive thread died
    SEND_ERROR = "send-error"  # any can.CanError while sending (ENOBUFS included)
    MISSED_CYCLES = "missed-cycles"  # a SYNC gap longer than LoopTimeouts.ride_through_s
    ENABLE_TIMEOUT = "enable-timeout"  # drives did not reach OPERATION_ENABLED in time
    LOG_WRITE = "log-write"  # the frame log could not be written (full disk)
    PATH_STOP_OVERRUN = "path-stop-overrun"  # a path stop not at standstill within its bound, or an axis blind
    INTERNAL_LIMIT = "internal-limit"  # statusword bit 11: the drive clamped its target (0x607D)
    SIGINT = "sigint"
    SIGTERM = "sigterm"
    OTHER_MASTER = "other-master"  # a SYNC or NMT command another master sent while we stream
    SIGHUP = "sighup"  # the terminal or ssh session closed: stopped like SIGTERM
    OPERATOR_STOP = "operator-stop"  # OperatorControls.stop() (the q key): a path stop, then exit 130
    NOT_FOLLOWING = "not-following"  # CSP statusword bit 12 clear while OPERATION_ENABLED (drive ignores targets)


#: kinds that end the run as "interrupted" (exit 130) instead of "fault" (exit 4)
SIGNAL_KINDS = frozenset({FaultKind.SIGINT, FaultKind.SIGTERM, FaultKind.SIGHUP, FaultKind.OPERATOR_STOP})


@dataclass
class Fault:
    """One detected fault (a row of the report's ``faults``).

    ``time_s`` is seconds since the first deadline of the cyclic phase,
    ``node`` the CANopen node id or None for executor-side faults, ``cycle``
    the cycle that detected it (-1 outside the loop).
    """

    time_s: float
    node: int | None
    kind: str
    detail: str = ""
    cycle: int = -1

    def as_dict(self) -> dict[str, Any]:
        """The report row ``{time_s, node, kind, detail}``."""
        return {"time_s": round(self.time_s, 6), "node": self.node, "kind": str(self.kind), "detail": self.detail}

    def line(self) -> str:
        """One line for messages: kind, node, time and detail."""
        node = f" (node {self.node})" if self.node is not None else ""
        return f"{self.kind}{node} at {self.time_s:.3f} s: {self.detail}"


class FaultLog:
    """The faults of one run, the first of each (node, kind); knows when the first one came.

    Parameters
    ----------
    nodes : sequence of int
        Node id per axis (axis index -> node in the rows).
    t0_ns : int
        Time origin of ``time_s`` (the first deadline), ns.
    """

    def __init__(self, nodes: Sequence[int], t0_ns: int = 0):
        self.nodes = list(nodes)
        self.t0_ns = t0_ns
        self.rows: list[Fault] = []
        self.first_ns: int | None = None
        self._seen: set[tuple[int | None, str]] = set()

    def report(self, kind: str, axis: int | None, detail: str, now_ns: int, k: int) -> Fault | None:
        """Record a fault (ignored when this (node, kind) is already in); returns the new row or None."""
        node = None if axis is None else self.nodes[axis]
        key = (node, kind)
        if key in self._seen:
            return None
        self._seen.add(key)
        row = Fault((now_ns - self.t0_ns) / 1e9, node, kind, detail, k)
        self.rows.append(row)
        if self.first_ns is None or now_ns < self.first_ns:
            self.first_ns = now_ns
        return row

    @property
    def any(self) -> bool:
        """True once a fault was recorded."""
        return self.first_ns is not None

    def sorted(self) -> list[Fault]:
        """The rows by time (the first detection first)."""
        return sorted(self.rows, key=lambda f: f.time_s)

    def first(self) -> Fault | None:
        """The earliest fault, or None."""
        rows = self.sorted()
        return rows[0] if rows else None

    def exit_reason(self) -> str:
        """ "interrupted" when the first fault is a signal, "fault" otherwise, "completed" without faults."""
        first = self.first()
        if first is None:
            return "completed"
        return "interrupted" if first.kind in SIGNAL_KINDS else "fault"
