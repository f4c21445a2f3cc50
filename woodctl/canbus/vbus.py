"""A python-can ``virtual`` bus whose ``send`` copies frames cheaply.

python-can 4.6.1's ``VirtualBus.send`` deep-copies the frame once per
receiver through ``Message.__deepcopy__``, which re-runs the full constructor
and its checks (≈ 15 µs per copy here, ≈ 22 µs per send with one receiver):
with SYNC, four RPDOs and the heartbeat that is over 100 µs of every cycle.
:class:`FastVirtualBus` is the same bus (same channel registry, queues,
``receive_own_messages`` and ``preserve_timestamps`` semantics, the other
virtual buses of the process see no difference) whose copy assigns the
message's slots directly (≈ 1 µs).  The executor uses it whenever the
interface is ``virtual``.
"""

from __future__ import annotations

import queue
import time

from can import CanOperationError, Message
from can.interfaces.virtual import VirtualBus

__all__ = ["FastVirtualBus", "copy_message"]

_new = Message.__new__


def copy_message(msg: Message, timestamp: float, channel, is_rx: bool) -> Message:
    """A copy of ``msg`` with its own ``bytearray`` data (what ``deepcopy`` gives, without the checks)."""
    m = _new(Message)
    m.arbitration_id = msg.arbitration_id
    m.bitrate_switch = msg.bitrate_switch
    m.channel = channel
    m.data = bytearray(msg.data)
    m.dlc = msg.dlc
    m.error_state_indicator = msg.error_state_indicator
    m.is_error_frame = msg.is_error_frame
    m.is_extended_id = msg.is_extended_id
    m.is_fd = msg.is_fd
    m.is_remote_frame = msg.is_remote_frame
    m.is_rx = is_rx
    m.timestamp = timestamp
    return m


class FastVirtualBus(VirtualBus):
    """``VirtualBus`` with a cheap per-receiver copy in :meth:`send` (see the module docstring)."""

    def send(self, msg: Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            try:
                bus_queue.put(
                    copy_message(msg, timestamp, self.channel_id, bus_queue is not self.queue),
                    block=True,
                    timeout=timeout,
                )
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise CanOperationError("Could not send message to one or more recipients")
