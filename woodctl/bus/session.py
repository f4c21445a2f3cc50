"""The bus session: the open bus and everything attached to it, closed in order on every exit path.

:class:`BusSession` opens the python-can bus, the frame log, the feedback
decoder, the one receive thread, the canopen network used for SDO (through
a :class:`~woodctl.bus.log.CountingBus`, so SDO and NMT frames are logged
too) and, when asked, the freeze probes (:mod:`woodctl.bus.host.hostwatch`).  On
exit the receive thread stops, the frame log is written and renamed into
place, the bus is shut down and the probes end.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import can

from ..errors import UsageError
from .host.hostwatch import FreezeProbe, probe_phase
from .log import CountingBus, FrameLog
from .loop.receiver import Feedback, Receiver

__all__ = ["BusSession", "open_bus"]


def open_bus(interface: str, channel: str, bitrate: int = 0, **kwargs: Any) -> can.BusABC:
    """``can.Bus`` (the cheap-copy virtual bus for ``virtual``); exit 2 when it cannot be opened."""
    kw = dict(kwargs)
    if interface not in ("virtual", "socketcan") and bitrate:
        kw.setdefault("bitrate", bitrate)
    try:
        if interface == "virtual":
            from ..canbus.vbus import FastVirtualBus

            return FastVirtualBus(channel=channel, **kw)
        return can.Bus(interface=interface, channel=channel, **kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise UsageError(f"--interface {interface} --channel {channel}: cannot open the bus ({exc})") from None


class BusSession:
    """Context manager holding bus, log, feedback, receive thread, canopen network and freeze probes.

    Parameters
    ----------
    interface, channel, bitrate : python-can bus
    nodes : sequence of int
    log_path : str or None
        Frame log (``.blf`` / ``.asc``); None: frames are counted only.
    probes : bool
        Start a freeze probe on every CPU (only useful with SCHED_FIFO).
    """

    bus: can.BusABC
    log: FrameLog
    feedback: Feedback
    receiver: Receiver
    network: Any

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int,
        nodes: Sequence[int],
        log_path: str | None,
        probes: bool = False,
        bus_kwargs: dict[str, Any] | None = None,
        log_flag: str = "--log",
        cycle_ns: int = 1_000_000,
    ):
        self.log_flag = log_flag
        self.cycle_ns = cycle_ns
        self.args = (interface, channel, bitrate, dict(bus_kwargs or {}))
        self.nodes = list(nodes)
        self.log_path = log_path
        self.want_probes = probes
        self.probes: list[FreezeProbe] = []
        self.sdo_nodes: dict[int, Any] = {}
        self.drive_notes: dict[int, dict[str, Any]] = {}  # what bring-up found per node (executor)

    def __enter__(self) -> BusSession:
        import canopen  # here, not at module level: ``--dry-run`` and ``--help`` never need it

        interface, channel, bitrate, kw = self.args
        # everything that needs no bus first: on localcan a participant that has joined but does not read
        # yet blocks the others' sends once its queue (net.unix.max_dgram_qlen frames) is full
        self.log = FrameLog(self.log_path, self.log_flag)
        try:
            self.feedback = Feedback(self.nodes, self.log)
            self.network = canopen.Network()
            try:
                self.bus = open_bus(interface, channel, bitrate, **kw)
            except BaseException:
                self.log.discard()  # no bus, no log file (as before the order changed)
                raise
            self.network.bus = CountingBus(self.bus, self.log)
            self.receiver = Receiver(self.bus, self.feedback, self.log, self.network).start()
            if self.want_probes:
                for cpu in sorted(os.sched_getaffinity(0)):
                    p = FreezeProbe.start(cpu, self.cycle_ns, probe_phase(self.cycle_ns))  # the loop sleeps then
                    if p is not None:
                        self.probes.append(p)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        receiver = getattr(self, "receiver", None)
        if receiver is not None:
            receiver.stop()
        # leave the bus before writing the log: on localcan a participant that stops reading blocks the
        # others' sends once its queue (net.unix.max_dgram_qlen, 10 frames here) is full
        bus = getattr(self, "bus", None)
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # closing on the way out
                pass
        log = getattr(self, "log", None)
        if log is not None:
            log.close()
        for p in self.probes:
            p.close()
        self.probes = []
