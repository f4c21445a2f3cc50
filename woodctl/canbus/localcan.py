"""``localcan``: a python-can interface that crosses processes on this machine over Unix-domain sockets.

Every participant (one ``LocalCanBus``) listens on a ``SOCK_SEQPACKET``
socket in the channel's private directory (mode 0700, owned by the user; see
:func:`channel_directory`) and holds one connection to every other
participant: a joining bus connects to those already there, under an
``flock`` so that each pair is connected once.  A frame is sent on every
connection (and, with ``receive_own_messages``, to itself): broadcast like a
CAN bus, ordered per sender, reliable (the kernel blocks a sender whose peer
does not read instead of dropping).  A send that cannot complete within its
timeout raises ``can.CanOperationError`` (like ENOBUFS on SocketCAN); a peer
that died is dropped silently.  ``fileno()`` is an epoll descriptor over all
connections, for python-can's Notifier on an event loop.  No broker process,
nothing on a network interface.  Paths are opened without following links
through held directory descriptors (:func:`open_channel_directory`).  Design,
path checks and measurements: ``docs/localcan.md``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import itertools
import os
import re
import secrets
import select
import socket
import stat
import struct
import time
from collections import deque
from typing import Any

import can
from can import CanInitializationError, CanOperationError, Message

__all__ = ["LocalCanBus", "channel_directory", "open_channel_directory", "base_directory", "INTERFACE"]

#: the interface name python-can knows it by (entry point ``can.interface``)
INTERFACE = "localcan"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
_SUN_PATH_MAX = 107
_KIND_FRAME, _KIND_HELLO = 1, 2
_F_EXT, _F_RTR, _F_ERR, _F_FD, _F_BRS, _F_ESI, _F_ECHO = (1 << i for i in range(7))
_HEADER = struct.Struct("<BBBxId")  # kind, flags, dlc, -, arbitration id, timestamp
_HDR_SIZE = _HEADER.size
_MAX_PACKET = _HDR_SIZE + 64
_JOIN_TIMEOUT_S = 5.0
_SNDBUF = 1 << 20
_ACCEPT_PERIOD_S = 0.005
_counter = itertools.count()
_new_message = Message.__new__


def base_directory() -> str:
    """Where channel directories live: ``$WOODCTL_LOCALCAN_DIR``, else ``$XDG_RUNTIME_DIR/woodctl-localcan``,
    else ``/tmp/woodctl-localcan-<uid>``."""
    explicit = os.environ.get("WOODCTL_LOCALCAN_DIR")
    if explicit:
        return explicit
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return os.path.join(runtime, "woodctl-localcan")
    return f"/tmp/woodctl-localcan-{os.geteuid()}"


def _check_ancestors(parent: str, channel: str) -> str:
    """The resolved ``parent``, after checking each of its components (see the module docstring)."""
    real = os.path.realpath(parent)
    me = os.geteuid()
    comp = "/"
    for part in [""] + [p for p in real.split("/") if p]:
        comp = os.path.join(comp, part) if part else "/"
        try:
            st = os.stat(comp)
        except OSError as exc:
            if exc.errno == errno.ENOENT:
                return real  # created below, by us, through the descriptors
            raise CanInitializationError(f"localcan channel {channel!r}: {comp}: {exc.strerror or exc}") from None
        if st.st_uid not in (0, me):
            raise CanInitializationError(
                f"localcan channel {channel!r}: {comp} belongs to uid {st.st_uid}, not to root or this user "
                f"(uid {me}): refused, another user could change the path"
            )
        if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            raise CanInitializationError(
                f"localcan channel {channel!r}: {comp} is writable by group or other (mode "
                f"{st.st_mode & 0o7777:04o}) without the sticky bit: refused, another user could change the path"
            )
    return real


def _open_private(parent_fd: int, name: str, shown: str, channel: str, create: bool) -> int:
    """Create (mode 0700) and open ``name`` in ``parent_fd`` without following links; check it by ``fstat``."""
    for _ in range(100):  # a last participant may remove the directory between mkdir and open
        if create:
            with contextlib.suppress(FileExistsError):
                os.mkdir(name, 0o700, dir_fd=parent_fd)
        try:
            fd = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=parent_fd)
            break
        except FileNotFoundError:
            if not create:
                raise CanInitializationError(f"localcan channel {channel!r}: {shown} does not exist") from None
            continue
        except OSError as exc:
            if exc.errno in (errno.ELOOP, errno.ENOTDIR):
                raise CanInitializationError(
                    f"localcan channel {channel!r}: {shown} is not a directory (a symlink or file)"
                ) from None
            raise CanInitializationError(f"localcan channel {channel!r}: {shown}: {exc.strerror or exc}") from None
    else:
        raise CanInitializationError(f"localcan channel {channel!r}: {shown} keeps disappearing")
    st = os.fstat(fd)
    problem = None
    if st.st_uid != os.geteuid():
        problem = (
            f"{shown} belongs to uid {st.st_uid}, not to this user (uid {os.geteuid()}): refused, another "
            "user could inject frames"
        )
    elif st.st_mode & 0o077:
        problem = f"{shown} has mode {st.st_mode & 0o777:04o}; it must be 0700 (no group/other access): refused"
    if problem is not None:
        os.close(fd)
        raise CanInitializationError(f"localcan channel {channel!r}: {problem}")
    return fd


def open_channel_directory(channel: str, create: bool = True) -> tuple[str, int]:
    """``(path, descriptor)`` of the channel's private directory, opened without following links.

    Every folder above it is checked as ssh checks a key file's folders (resolved, then each component
    owned by root or this user and not writable by group/other unless sticky, like ``/tmp``); the base
    and channel directories are created and opened one by one relative to the parent's descriptor with
    ``O_NOFOLLOW | O_DIRECTORY`` and checked by ``fstat`` (ours, mode 0700).  The bus keeps the
    descriptor and reaches its socket files through ``/proc/self/fd/N/`` (bind, connect) or ``dir_fd``
    (lock, listing, unlink), so a directory swapped for a symlink later is never followed.

    Raises
    ------
    can.CanInitializationError
        One line: a bad name, a folder on the way another user can change, a base or channel directory
        that is a symlink, not ours, or open to group/other.
    """
    path = channel_directory(channel, create=False)
    private = [path] if os.path.isabs(channel) else [os.path.dirname(path), path]
    top = _check_ancestors(os.path.dirname(private[0]), channel)
    try:
        fd = os.open(top, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as exc:
        raise CanInitializationError(f"localcan channel {channel!r}: {top}: {exc.strerror or exc}") from None
    try:
        for d in private:
            nxt = _open_private(fd, os.path.basename(d), d, channel, create)
            os.close(fd)
            fd = nxt
    except BaseException:
        os.close(fd)
        raise
    return path, fd


def channel_directory(channel: str, create: bool = True) -> str:
    """The private directory of ``channel``: an absolute path as is, else a name under :func:`base_directory`.

    Raises ``can.CanInitializationError`` for a bad name, or a directory (the
    base or the channel's) that another user owns or that grants group/other
    access.
    """
    if not isinstance(channel, str) or not channel:
        raise CanInitializationError(f"localcan channel: must be a name or an absolute path, got {channel!r}")
    if os.path.isabs(channel):
        path = os.path.normpath(channel)
        parents: list[str] = []
    elif _NAME.fullmatch(channel):
        parents = [base_directory()]
        path = os.path.join(parents[0], channel)
    else:
        raise CanInitializationError(
            f"localcan channel {channel!r}: a name is 1-64 characters of A-Z a-z 0-9 . _ - "
            "(or give an absolute directory path)"
        )
    if create:
        os.close(open_channel_directory(channel)[1])
    return path


def _encode(msg: Message, echo: bool = False) -> bytes:
    flags = (
        (_F_EXT if msg.is_extended_id else 0)
        | (_F_RTR if msg.is_remote_frame else 0)
        | (_F_ERR if msg.is_error_frame else 0)
        | (_F_FD if msg.is_fd else 0)
        | (_F_BRS if msg.bitrate_switch else 0)
        | (_F_ESI if msg.error_state_indicator else 0)
        | (_F_ECHO if echo else 0)
    )
    return _HEADER.pack(_KIND_FRAME, flags, msg.dlc, msg.arbitration_id, time.time()) + bytes(msg.data)


class LocalCanBus(can.BusABC):
    """A CAN bus shared by the processes of this user on this machine (see the module docstring).

    Parameters
    ----------
    channel : str
        A channel name (``[A-Za-z0-9][A-Za-z0-9._-]{0,63}``) or an absolute
        directory path; participants with the same channel share a bus.
    receive_own_messages : bool
        Also receive this bus' own frames (``is_rx`` False), after they were
        sent to every peer.
    """

    def __init__(self, channel: Any = "default", receive_own_messages: bool = False, **kwargs: Any) -> None:
        self.channel = str(channel)
        self.directory, self._dfd = open_channel_directory(self.channel)
        self._via = f"/proc/self/fd/{self._dfd}" if os.path.isdir(f"/proc/self/fd/{self._dfd}") else self.directory
        self.channel_info = f"localcan channel {self.channel} ({self.directory})"
        self.receive_own_messages = bool(receive_own_messages)
        self._conns: dict[int, socket.socket] = {}
        self._names: dict[int, str] = {}
        self._ready: deque[int] = deque()
        self._ep = select.epoll()
        self._closed = False
        self._next_accept = 0.0
        self.name = f"{os.getpid()}-{next(_counter)}-{secrets.token_hex(3)}"
        self.path = os.path.join(self.directory, self.name + ".sock")
        if len(os.fsencode(os.path.join(self._via, self.name + ".sock"))) > _SUN_PATH_MAX:
            self._ep.close()
            os.close(self._dfd)
            raise CanInitializationError(
                f"localcan channel {self.channel!r}: socket path {self.path} is longer "
                f"than {_SUN_PATH_MAX} bytes; use a shorter directory"
            )
        self._own: tuple[socket.socket, socket.socket] | None = None
        try:
            if self.receive_own_messages:
                self._own = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
                self._add(self._own[1], "self")
            self._listener = self._join()
        except OSError as exc:  # never a bare FileNotFoundError out of a join (issue 20)
            self._close_all()
            raise CanInitializationError(f"{self.channel_info}: cannot join ({exc.strerror or exc})") from None
        except BaseException:
            self._close_all()
            raise
        super().__init__(channel=channel, **kwargs)

    # ------------------------------------------------------------------ joining

    def _lock(self, timeout_s: float, create: bool = True) -> int | None:
        """The channel directory's join lock, taken (an fd; closing it releases the lock), or None when absent.

        A directory its last participant removed while we waited is created again (``create``).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            if create and os.fstat(self._dfd).st_nlink == 0:  # removed by its last participant: again
                _, new = open_channel_directory(self.channel)
                os.dup2(new, self._dfd)  # the same number: /proc/self/fd/N stays valid
                os.close(new)
            try:
                fd = os.open(
                    ".join.lock",
                    os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC | (os.O_CREAT if create else 0),
                    0o600,
                    dir_fd=self._dfd,
                )
            except FileNotFoundError:
                if create:
                    continue
                return None
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        os.close(fd)
                        raise CanInitializationError(
                            f"localcan channel {self.channel!r}: the join lock stays taken for {timeout_s:g} s"
                        ) from None
                    time.sleep(0.001)
            try:
                if os.path.samestat(os.fstat(fd), os.stat(".join.lock", dir_fd=self._dfd, follow_symlinks=False)):
                    return fd
            except FileNotFoundError:
                pass
            os.close(fd)  # the lock file was removed with its directory meanwhile
            if not create:
                return None

    def _join(self) -> socket.socket:
        """Bind and listen, then connect to every participant already there (under the directory's lock)."""
        lock_fd = self._lock(_JOIN_TIMEOUT_S)
        assert lock_fd is not None
        try:
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            listener.bind(os.path.join(self._via, self.name + ".sock"))
            os.chmod(self.name + ".sock", 0o600, dir_fd=self._dfd, follow_symlinks=False)
            listener.listen(128)
            listener.setblocking(False)
            self._ep.register(listener.fileno(), select.EPOLLIN)
            for entry in sorted(os.listdir(self._dfd)):
                if entry.endswith(".sock") and entry != self.name + ".sock":
                    self._connect(os.path.join(self._via, entry), entry[:-5])
            return listener
        finally:
            os.close(lock_fd)  # releases the flock

    def _leave_directory(self) -> None:
        """Remove a named channel's directory when this was its last participant (under the join lock)."""
        if os.path.isabs(self.channel):
            return  # a directory the caller named is the caller's
        with contextlib.suppress(OSError, CanInitializationError):
            fd = self._lock(0.5, create=False)
            if fd is None:
                return
            try:
                if not any(e.endswith(".sock") for e in os.listdir(self._dfd)) and os.path.samestat(
                    os.lstat(self.directory), os.fstat(self._dfd)
                ):
                    os.unlink(".join.lock", dir_fd=self._dfd)
                    os.rmdir(self.directory)
            finally:
                os.close(fd)

    def _connect(self, path: str, name: str) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            sock.connect(path)
        except ConnectionRefusedError:  # nobody listens: a participant that died; its file is stale
            sock.close()
            with contextlib.suppress(OSError):
                os.unlink(os.path.basename(path), dir_fd=self._dfd)
            return
        except OSError:
            sock.close()
            return
        hello = _HEADER.pack(_KIND_HELLO, 0, 0, 0, time.time()) + self.name.encode()
        try:
            sock.send(hello)
        except OSError:
            sock.close()
            return
        self._add(sock, name)

    def _add(self, sock: socket.socket, name: str) -> None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
        sock.setblocking(False)
        fd = sock.fileno()
        self._conns[fd] = sock
        self._names[fd] = name
        self._ep.register(fd, select.EPOLLIN)

    def _accept_all(self) -> None:
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self._add(sock, "?")

    def _drop(self, fd: int) -> None:
        sock = self._conns.pop(fd, None)
        self._names.pop(fd, None)
        if sock is not None:
            with contextlib.suppress(OSError, ValueError):
                self._ep.unregister(fd)
            sock.close()

    @property
    def peers(self) -> list[str]:
        """Names of the participants this bus is connected to (``"self"`` for its own echo)."""
        return sorted(self._names.values())

    # ------------------------------------------------------------------ python-can contract

    def fileno(self) -> int:
        """An epoll descriptor, readable when a frame (or a joining participant) waits."""
        return self._ep.fileno()

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._closed:
            raise CanOperationError(f"{self.channel_info}: the bus is shut down")
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        while True:
            while self._ready:
                fd = self._ready.popleft()
                if fd == self._listener.fileno():
                    self._accept_all()
                    continue
                msg = self._read(fd)
                if msg is not None:
                    return msg, False
            wait = -1.0 if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                events = self._ep.poll(wait)
            except (OSError, ValueError):
                if self._closed:  # shut down from another thread
                    raise CanOperationError(f"{self.channel_info}: the bus is shut down") from None
                raise
            if not events:
                return None, False
            self._ready.extend(fd for fd, _ in events)

    def _read(self, fd: int) -> Message | None:
        """One packet from connection ``fd`` as a frame (None: nothing there, a hello, or the peer left)."""
        sock = self._conns.get(fd)
        if sock is None:
            return None
        try:
            data = sock.recv(_MAX_PACKET)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            self._drop(fd)
            return None
        if not data:
            self._drop(fd)  # the peer closed or died
            return None
        self._ready.append(fd)  # there may be more; other connections get their turn first
        kind, flags, dlc, can_id, ts = _HEADER.unpack_from(data)
        if kind == _KIND_HELLO:
            self._names[fd] = data[_HEADER.size :].decode(errors="replace")
            return None
        m = _new_message(Message)  # Message() re-checks every field (2.6 µs); the sender built it valid
        m.timestamp, m.arbitration_id, m.dlc, m.channel = ts, can_id, dlc, self.channel
        m.data = bytearray(data[_HDR_SIZE:])
        m.is_extended_id, m.is_remote_frame = bool(flags & _F_EXT), bool(flags & _F_RTR)
        m.is_error_frame, m.is_fd, m.bitrate_switch = bool(flags & _F_ERR), bool(flags & _F_FD), bool(flags & _F_BRS)
        m.error_state_indicator, m.is_rx = bool(flags & _F_ESI), not flags & _F_ECHO
        return m

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """Send ``msg`` to every participant; raise ``can.CanOperationError`` when one does not take it in time.

        ``timeout`` None waits as long as it takes.  A frame that timed out
        may have reached the participants before the one that did not read.
        """
        if self._closed:
            raise CanOperationError(f"{self.channel_info}: the bus is shut down")
        now = time.monotonic()
        if now >= self._next_accept:  # joiners are accepted by recv at once, by a sender within 5 ms
            self._next_accept = now + _ACCEPT_PERIOD_S
            self._accept_all()
        packet = _encode(msg)
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        for fd, sock in list(self._conns.items()):
            if self._own is not None and sock is self._own[1]:
                continue
            self._send_one(fd, sock, packet, deadline, timeout)
        if self._own is not None:
            self._send_one(-1, self._own[0], _encode(msg, echo=True), deadline, timeout)

    def _send_one(
        self, fd: int, sock: socket.socket, packet: bytes, deadline: float | None, timeout: float | None
    ) -> None:
        while True:
            try:
                sock.send(packet)
                return
            except (BlockingIOError, InterruptedError):
                pass
            except OSError as exc:
                if exc.errno in (errno.EPIPE, errno.ECONNRESET, errno.ENOTCONN, errno.ECONNREFUSED):
                    self._drop(fd)  # that participant is gone
                    return
                raise CanOperationError(f"{self.channel_info}: send failed: {exc}", exc.errno) from None
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0:
                raise CanOperationError(
                    f"{self.channel_info}: send timed out after {timeout:g} s: participant "
                    f"{self._names.get(fd, 'self')} does not read (its queue is full)",
                    errno.ENOBUFS,
                )
            poller = select.poll()
            poller.register(sock.fileno(), select.POLLOUT)
            poller.poll(None if wait is None else max(1, int(wait * 1000)))

    def shutdown(self) -> None:
        """Leave the bus: close every connection, remove this participant's socket file.  Idempotent."""
        if self._closed:
            return
        super().shutdown()
        self._close_all()

    def _close_all(self) -> None:
        self._closed = True
        for fd in list(self._conns):
            self._drop(fd)
        listener = getattr(self, "_listener", None)
        if listener is not None:
            listener.close()
            with contextlib.suppress(OSError):
                os.unlink(self.name + ".sock", dir_fd=self._dfd)
            self._leave_directory()
        if self._own is not None:
            for s in self._own:
                s.close()
        self._ep.close()
        dfd, self._dfd = getattr(self, "_dfd", -1), -1
        if dfd >= 0:
            with contextlib.suppress(OSError):
                os.close(dfd)

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        base = base_directory()
        try:
            names = sorted(os.listdir(base))
        except OSError:
            return []
        return [{"interface": INTERFACE, "channel": n} for n in names if os.path.isdir(os.path.join(base, n))]
