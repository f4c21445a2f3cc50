"""Frame log: every frame sent and received, in bus order, written off the loop's deadlines.

Sent frames never come back on python-can's ``virtual`` bus (nor, by default, on SocketCAN), so
every ``send`` (:class:`CountingBus`, the cyclic loop) goes through :meth:`FrameLog.send`, which
stamps the frame just before it goes to the bus; the receive thread stamps a frame when it takes
it (:meth:`FrameLog.received`).  One monotonic clock (:func:`log_clock`) for both, so a response is
stamped after its request and a TPDO after its SYNC; :meth:`FrameLog.pump` writes in stamp order
through a reorder heap (docs/executor.md, "Frame log in bus order").  No ``receive_own_messages``.

Both only append to a deque; :meth:`FrameLog.pump` writes with ``can.Logger`` (``.blf``
uncompressed or ``.asc``) from the receive thread while the loop is idle (:attr:`FrameLog.gate`),
so writing never holds the GIL at a deadline.  The file is written under a temporary name and
renamed at :meth:`close`: a run that ends early leaves the complete log or none.  A write error
(full disk) is kept in :attr:`FrameLog.error` -- the loop turns it into a fault -- and the partial
file is removed.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import itertools
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from ..base.outputs import file_mode
from ..errors import UsageError

__all__ = ["FrameLog", "CountingBus", "LOG_SUFFIXES", "check_log_path", "log_clock", "ORDER_HORIZON_S"]

LOG_SUFFIXES = (".blf", ".asc")
_CHUNK = 64
_EPOCH_SHIFT = time.time() - time.perf_counter()
#: frames younger than this stay in the reorder heap (a send blocks at most 0.1 s: CountingBus' timeout)
ORDER_HORIZON_S = 0.25


def log_clock() -> float:
    """The frame log's clock, s: monotonic (``perf_counter``), shifted once to the epoch."""
    return _EPOCH_SHIFT + time.perf_counter()


def check_log_path(path: str | os.PathLike[str], flag: str = "--log") -> Path:
    """A frame-log path with a known suffix in a writable folder (exit 2 otherwise)."""
    from ..base.outputs import check_writable

    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise UsageError(f"{flag}: {str(p)!r}: use a .blf or .asc file, got suffix {suffix or '(none)'!r}")
    return check_writable(p, flag)


class FrameLog:
    """Frame log fed from any thread, written by :meth:`pump` (see the module docstring).

    Parameters
    ----------
    path : str or Path or None
        ``.blf`` or ``.asc`` file; None counts frames without writing a file.
    flag : str
        Flag naming the path, for messages.
    """

    def __init__(self, path: str | Path | None, flag: str = "--log"):
        self.path = None if path is None else Path(path)
        self.flag = flag
        self.n_sent = 0
        self.n_received = 0
        self.n_written = 0
        self.gate: Callable[[], bool] = _always
        self.error: OSError | None = None
        self._q: collections.deque = collections.deque()
        self._lock = threading.Lock()
        self._heap: list[tuple[float, int, Any]] = []  # (stamp, arrival, entry): the reorder buffer
        self._seq = itertools.count()
        self._closed = False
        self._writer: Any = None
        self._tmp: str | None = None
        if self.path is not None:
            check_log_path(self.path, flag)
            suffix = self.path.suffix.lower()
            parent = self.path.parent if str(self.path.parent) else Path(".")
            try:
                fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=suffix, dir=parent)
                os.close(fd)
                kwargs = {"compression_level": 0} if suffix == ".blf" else {}
                self._writer = can.Logger(self._tmp, **kwargs)
            except OSError as exc:
                self.discard()
                raise UsageError(f"{flag}: {self.path}: cannot write ({exc.strerror or exc})") from None

    # -- producers (any thread) -------------------------------------------
    def send(self, bus: Any, msg: can.Message, timeout: float | None) -> None:
        """Stamp, send on ``bus`` and record ``msg``, in bus order; a failing send raises and is not logged."""
        ts = log_clock()
        bus.send(msg, timeout=timeout)
        self.n_sent += 1
        self._q.append((ts, msg.arbitration_id, bytes(msg.data)))

    def sent(self, arbitration_id: int, data: bytes, timestamp: float | None = None) -> None:
        """Record a frame this process sent (``data`` must be an immutable copy)."""
        self.n_sent += 1
        self._q.append((log_clock() if timestamp is None else timestamp, arbitration_id, data))

    def received(self, msg: can.Message) -> None:
        """Record a received frame (python-can gives each receiver its own object)."""
        msg.timestamp = log_clock()  # when the receive thread took it (the bus' own stamp: another clock)
        self.n_received += 1
        self._q.append(msg)

    # -- writing -----------------------------------------------------------
    @property
    def pending(self) -> int:
        """Entries not written yet."""
        return len(self._q) + len(self._heap)

    def pump(self, limit: int | None = _CHUNK) -> int:
        """Write up to ``limit`` queued entries (None: all) when the gate is open; returns how many."""
        if not self._q or self._closed or not self.gate():
            return 0
        with self._lock:
            return self._write_some(limit)

    def _write_some(self, limit: int | None) -> int:
        """Write up to ``limit`` entries in stamp order; None: everything (at close), else only the ripe."""
        q, heap, seq = self._q, self._heap, self._seq
        while q:
            item = q.popleft()
            heapq.heappush(heap, (item.timestamp if isinstance(item, can.Message) else item[0], next(seq), item))
        cut = None if limit is None else log_clock() - ORDER_HORIZON_S
        n = 0
        w = self._writer if self.error is None else None
        try:
            while heap and (limit is None or n < limit) and (cut is None or heap[0][0] <= cut):
                item = heapq.heappop(heap)[2]
                if w is not None:
                    w.on_message_received(_to_message(item))
                n += 1
        except OSError as exc:  # full disk, file too large, I/O error: a fault for the loop
            self.error = exc
        if w is not None or self.path is None:
            self.n_written += n
        return n

    # -- end ---------------------------------------------------------------
    def close(self) -> None:
        """Write everything still queued, flush, close and rename into place (idempotent).

        On a write error the partial file is removed and ``error`` is set; never raises.
        """
        if self._closed:
            return
        with self._lock:
            self._closed = True
            self._write_some(None)
            if self._writer is not None:
                try:
                    self._writer.stop()
                except OSError as exc:
                    self.error = self.error or exc
                except ValueError:  # a writer whose file already failed
                    pass
                fh = getattr(self._writer, "file", None)
                if fh is not None:  # closed even when stop() failed: a removed file frees its space
                    with contextlib.suppress(OSError, ValueError):
                        fh.close()
            if self._tmp is not None:
                if self.error is None:
                    try:
                        os.chmod(self._tmp, file_mode())  # 0666 less the umask, as open() would
                        os.replace(self._tmp, str(self.path))
                        self._tmp = None
                    except OSError as exc:
                        self.error = exc
                self.discard()

    def discard(self) -> None:
        if self._tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(self._tmp)
            self._tmp = None

    @property
    def written(self) -> bool:
        """True when the file is complete at ``path`` (after :meth:`close`)."""
        return self.path is not None and self._closed and self.error is None

    def describe_error(self) -> str:
        """One line for the fault detail."""
        exc = self.error
        return f"{self.flag} {self.path}: cannot write ({getattr(exc, 'strerror', None) or exc})"


def _to_message(item: Any) -> can.Message:
    # one bus per log: every frame is written as channel 0 (BLF/ASC channel 1); python-can would otherwise
    # turn the digits of a channel name ("vcan0", "demo-1746...") into the channel number
    if isinstance(item, can.Message):
        item.channel = 0
        return item
    ts, arb, data = item
    return can.Message(timestamp=ts, arbitration_id=arb, data=data, is_extended_id=arb > 0x7FF, is_rx=False, channel=0)


def _always() -> bool:
    return True


class CountingBus:
    """A python-can bus wrapper whose ``send`` also records the frame in a :class:`FrameLog`.

    Handed to canopen (``Network.bus``) so that SDO and NMT frames are counted
    and logged like the cyclic ones.  Everything else is delegated.
    """

    def __init__(self, bus: can.BusABC, log: FrameLog):
        self._bus = bus
        self._log = log
        self.send_errors = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send and record; a failing send is counted and re-raised (not logged)."""
        try:
            self._log.send(self._bus, msg, timeout if timeout is not None else 0.1)
        except can.CanError:
            self.send_errors += 1
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)
