"""The ``localcan`` python-can interface (woodctl.canbus.localcan): a CAN bus across processes on this machine.

Checked against what a CAN bus does: every participant receives every other
participant's frames, in the order each sender sent them, none lost; its own
only with ``receive_own_messages``.  Participants are real processes where
it matters (two processes, a late joiner, a killed peer).
"""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import textwrap
import time

import can
import pytest

from woodctl.canbus.localcan import LocalCanBus, channel_directory

PY = sys.executable
SEQ = struct.Struct("<I")


@pytest.fixture
def base(monkeypatch):
    """A private base directory for the channels of one test (short: socket paths are limited to 107 bytes)."""
    d = tempfile.mkdtemp(prefix="lc")
    monkeypatch.setenv("WOODCTL_LOCALCAN_DIR", d)
    yield d
    os.chmod(d, 0o700)
    shutil.rmtree(d)


def frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def child(code: str, channel: str) -> subprocess.Popen:
    """A participant in its own process; it prints 'ready' once it is on the bus."""
    prog = textwrap.dedent("""
        import sys, struct, can
        bus = can.Bus(interface="localcan", channel=sys.argv[1])
        SEQ = struct.Struct("<I")
        print("ready", flush=True)
    """) + textwrap.dedent(code)
    p = subprocess.Popen(
        [PY, "-c", prog, channel],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    line = p.stdout.readline()
    assert line == "ready\n", (line, p.stderr.read() if p.poll() is not None else "")
    return p


def finish(p: subprocess.Popen, timeout: float = 30) -> str:
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    return out


def test_registered_as_a_python_can_interface(base):
    a = can.Bus(interface="localcan", channel="reg")
    b = can.Bus(interface="localcan", channel="reg")
    try:
        assert isinstance(a, LocalCanBus)
        a.send(frame(0x123, b"\x01\x02"))
        m = b.recv(2.0)
        assert (m.arbitration_id, bytes(m.data), m.is_rx, m.channel) == (0x123, b"\x01\x02", True, "reg")
        assert b.recv(0.05) is None and a.recv(0.05) is None  # one copy; the sender does not hear itself
    finally:
        a.shutdown()
        b.shutdown()


def test_two_processes_exchange_frames_in_order(base):
    p = child(
        """
        for _ in range(500):
            m = bus.recv(10)
            bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=m.data, is_extended_id=False))
        bus.shutdown()
    """,
        "two",
    )
    bus = LocalCanBus("two")
    try:
        got = []
        for i in range(500):
            bus.send(frame(0x100, SEQ.pack(i)), timeout=5)
            m = bus.recv(10)
            got.append((m.arbitration_id, SEQ.unpack(m.data)[0]))
        assert got == [(0x101, i) for i in range(500)]
    finally:
        finish(p)
        bus.shutdown()


def test_many_frames_none_lost_while_the_reader_is_slow(base):
    """50000 frames in a burst from another process; this side starts reading 0.5 s late."""
    n = 50_000
    bus = LocalCanBus("many")
    p = child(
        f"""
        sys.stdin.readline()
        for i in range({n}):
            bus.send(can.Message(arbitration_id=0x200 + i % 8, data=SEQ.pack(i), is_extended_id=False))
        print("sent", flush=True)
        sys.stdin.readline()
        bus.shutdown()
    """,
        "many",
    )
    try:
        p.stdin.write("go\n")
        p.stdin.flush()
        time.sleep(0.5)  # the sender blocks on the full queue, it does not drop
        seqs = []
        while len(seqs) < n:
            m = bus.recv(10)
            assert m is not None, f"only {len(seqs)} of {n} frames"
            seqs.append(SEQ.unpack(m.data)[0])
        assert seqs == list(range(n))
        assert p.stdout.readline() == "sent\n"
        p.stdin.write("bye\n")
        p.stdin.flush()
    finally:
        finish(p)
        bus.shutdown()


def test_broadcast_and_a_participant_joining_late(base):
    a, b = LocalCanBus("late"), LocalCanBus("late")
    try:
        a.send(frame(0x10))
        assert b.recv(2).arbitration_id == 0x10
        p = child(
            """
            m = bus.recv(10)
            print(hex(m.arbitration_id), flush=True)
            bus.send(can.Message(arbitration_id=0x30, is_extended_id=False))
            sys.stdin.readline()
            bus.shutdown()
        """,
            "late",
        )
        a.send(frame(0x20))  # after the join: all three hear it
        assert b.recv(2).arbitration_id == 0x20
        assert p.stdout.readline() == "0x20\n"  # the late joiner did not get 0x10
        assert a.recv(2).arbitration_id == 0x30 and b.recv(2).arbitration_id == 0x30
        assert len(a.peers) == 2 and len(b.peers) == 2
        p.stdin.write("bye\n")
        p.stdin.flush()
        finish(p)
    finally:
        a.shutdown()
        b.shutdown()


def test_a_killed_peer_is_dropped_and_its_socket_file_cleaned(base):
    bus = LocalCanBus("dead")
    p = child("sys.stdin.readline()", "dead")
    try:
        bus.send(frame(0x1))
        assert len(bus.peers) == 1
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        d = channel_directory("dead")
        assert len([f for f in os.listdir(d) if f.endswith(".sock")]) == 2  # the dead one's file stays
        for _ in range(3):
            bus.send(frame(0x2), timeout=1)  # no error: the peer is gone, as on a CAN bus
        assert bus.recv(0.05) is None
        assert bus.peers == []
        late = LocalCanBus("dead")  # a joiner finds the stale file and removes it
        try:
            assert sorted(os.listdir(d)) == sorted([".join.lock", bus.name + ".sock", late.name + ".sock"])
            bus.send(frame(0x3))
            assert late.recv(2).arbitration_id == 0x3
        finally:
            late.shutdown()
    finally:
        if p.poll() is None:
            p.kill()
        p.communicate()
        bus.shutdown()


def test_send_times_out_when_a_peer_does_not_read(base):
    sender, deaf = LocalCanBus("deaf"), LocalCanBus("deaf")
    try:
        sent = 0
        with pytest.raises(can.CanOperationError, match="does not read") as info:
            while sent < 1_000_000:
                sender.send(frame(0x5, SEQ.pack(sent)), timeout=0.05)
                sent += 1
        assert isinstance(info.value, can.CanError)
        assert sent > 100  # a deep queue, not SocketCAN's 10 frames
        seqs = []
        while (m := deaf.recv(0.2)) is not None:
            seqs.append(SEQ.unpack(m.data)[0])
        assert seqs == list(range(sent))  # everything accepted before the time-out arrived
        sender.send(frame(0x6, SEQ.pack(sent)), timeout=0.5)  # the reader caught up: sending works again
        assert deaf.recv(1).arbitration_id == 0x6
    finally:
        sender.shutdown()
        deaf.shutdown()


def test_receive_own_messages(base):
    a = LocalCanBus("own", receive_own_messages=True)
    b = LocalCanBus("own")
    try:
        a.send(frame(0x42, b"x"))
        mine, theirs = a.recv(1), b.recv(1)
        assert (mine.arbitration_id, mine.is_rx) == (0x42, False)
        assert (theirs.arbitration_id, theirs.is_rx) == (0x42, True)
        b.send(frame(0x43))
        assert a.recv(1).arbitration_id == 0x43 and b.recv(0.05) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_frame_fields_survive(base):
    a, b = LocalCanBus("fields"), LocalCanBus("fields")
    try:
        msgs = [
            can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\xff" * 8),
            can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4, is_extended_id=False),
            can.Message(
                arbitration_id=0x100, is_fd=True, bitrate_switch=True, data=bytes(range(64)), is_extended_id=False
            ),
            can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False),
        ]
        t0 = time.time()
        for m in msgs:
            a.send(m)
        for m in msgs:
            r = b.recv(1)
            assert r.equals(m, timestamp_delta=None, check_channel=False, check_direction=False)
            assert t0 - 1 <= r.timestamp <= time.time()
    finally:
        a.shutdown()
        b.shutdown()


def test_notifier_thread_and_event_loop(base):
    a, b = LocalCanBus("notify"), LocalCanBus("notify")
    reader = can.BufferedReader()
    notifier = can.Notifier(b, [reader], timeout=0.05)
    try:
        for i in range(100):
            a.send(frame(0x300, SEQ.pack(i)))
        got = [reader.get_message(2) for _ in range(100)]
        assert [SEQ.unpack(m.data)[0] for m in got] == list(range(100))
    finally:
        notifier.stop()

    async def on_loop():
        loop = asyncio.get_running_loop()
        areader = can.AsyncBufferedReader()
        n = can.Notifier(b, [areader], loop=loop)  # uses fileno(): no thread
        try:
            for i in range(10):
                a.send(frame(0x301, SEQ.pack(i)))
            return [SEQ.unpack((await asyncio.wait_for(areader.get_message(), 2)).data)[0] for _ in range(10)]
        finally:
            n.stop()

    try:
        assert asyncio.run(on_loop()) == list(range(10))
    finally:
        a.shutdown()
        b.shutdown()


def test_shutdown_removes_the_socket_and_peers_notice(base):
    a, b = LocalCanBus("bye"), LocalCanBus("bye")
    a.send(frame(1))
    assert b.recv(1) is not None and len(b.peers) == 1
    path = a.path
    a.shutdown()
    a.shutdown()  # idempotent
    assert not os.path.exists(path)
    assert b.recv(0.1) is None and b.peers == []
    with pytest.raises(can.CanOperationError):
        a.send(frame(2))
    b.shutdown()


def test_directories_are_private(base):
    a = LocalCanBus("priv")
    try:
        d = channel_directory("priv")
        for path in (base, d):
            st = os.lstat(path)
            assert stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.geteuid()
        assert stat.S_IMODE(os.stat(a.path).st_mode) == 0o600
    finally:
        a.shutdown()


@pytest.mark.parametrize("problem", ["group-readable", "world-writable", "other-owner", "symlink", "file"])
def test_unsafe_directories_refused(base, problem):
    path = os.path.join(base, "unsafe")
    if problem == "symlink":
        os.mkdir(path + "-real", 0o700)
        os.symlink(path + "-real", path)
    elif problem == "file":
        open(path, "w").close()
    else:
        os.mkdir(path, 0o700)
        if problem == "group-readable":
            os.chmod(path, 0o750)
        elif problem == "world-writable":
            os.chmod(path, 0o703)
        else:
            if os.geteuid() != 0:
                pytest.skip("chown to another user needs root")
            os.chown(path, 65534, 65534)
    with pytest.raises(can.CanInitializationError) as info:
        LocalCanBus("unsafe")
    msg = str(info.value)
    assert "unsafe" in msg and "\n" not in msg
    assert os.listdir(path if problem not in ("symlink", "file") else base) in (
        [],
        ["unsafe", "unsafe-real"],
        ["unsafe"],
    )  # nothing was created inside


def test_unsafe_base_directory_refused(base):
    os.chmod(base, 0o755)
    try:
        with pytest.raises(can.CanInitializationError, match="0755"):
            LocalCanBus("x")
    finally:
        os.chmod(base, 0o700)


@pytest.mark.parametrize("channel", ["", "a/b", "../x", "x" * 65, "-x"])
def test_bad_channel_names(base, channel):
    with pytest.raises(can.CanInitializationError):
        LocalCanBus(channel)


def test_absolute_channel_directory(base):
    d = os.path.join(base, "abs")
    a, b = LocalCanBus(d), LocalCanBus(d)
    try:
        assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
        a.send(frame(7))
        assert b.recv(1).arbitration_id == 7
    finally:
        a.shutdown()
        b.shutdown()


def test_the_last_participant_removes_the_channel_directory(base):
    a, b = LocalCanBus("tidy"), LocalCanBus("tidy")
    d = channel_directory("tidy", create=False)
    a.shutdown()
    assert os.path.isdir(d)  # b is still there
    b.shutdown()
    assert not os.path.exists(d)
    absolute = os.path.join(base, "mine")
    c = LocalCanBus(absolute)
    c.shutdown()
    assert os.listdir(absolute) == [".join.lock"]  # a directory the caller named stays


def test_joining_and_leaving_concurrently(base):
    """Participants come and go from 8 threads: no join fails while the last one to leave removes the
    channel directory and the next one creates it again; at the end it is gone."""
    import threading

    errors: list[BaseException] = []

    def churn(k: int) -> None:
        try:
            for _ in range(25):
                bus = LocalCanBus("churn")
                bus.send(frame(0x100 + k))
                bus.shutdown()
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=churn, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert errors == []
    assert not os.path.exists(channel_directory("churn", create=False))
