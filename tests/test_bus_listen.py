"""One master per bus (woodctl.bus.listen): the executor listens before it sends anything (issue 20).

Real frames on a real localcan bus: another participant sends SYNC or an NMT command, and ``execute``
must refuse (exit 2, naming what it heard) with not one frame sent (its own frame log holds only
received frames).  The watch's rules are checked on ``can.Message`` objects as the receive thread
gets them.
"""

from __future__ import annotations

import os
import pathlib
import threading
import time

import can
import pytest

from woodctl.cia402 import profile as cia402
from woodctl.bus.listen import MIN_LISTEN_S, MasterWatch, listen_window_s, refuse_other_master
from woodctl.errors import UsageError

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHORT_TASK = ROOT / "hil" / "data" / "short.toml"


def _msg(cid: int, data: bytes = b"", is_rx: bool = True) -> can.Message:
    m = can.Message(arbitration_id=cid, data=data, is_extended_id=False)
    m.is_rx = is_rx
    return m


def test_window_is_at_least_a_heartbeat_period_and_a_floor():
    assert listen_window_s(50, 0.002) == pytest.approx(max(MIN_LISTEN_S, 0.075 + 0.004))
    assert listen_window_s(1000, 0.002) == pytest.approx(1.5 + 0.004)   # 1.5 heartbeat periods
    assert listen_window_s(10, 0.001) == MIN_LISTEN_S


def test_watch_before_bring_up_hears_sync_heartbeat_nmt_and_requests_to_our_drives():
    w = MasterWatch([1, 2])
    for cid, data, needle in [(0x080, b"", "SYNC (0x080)"), (0x77F, b"\x05", "executor heartbeat (0x77F)"),
                              (0x000, b"\x82\x00", "NMT command 0x82 (reset communication) to all nodes"),
                              (0x602, b"\x40\x41\x60\x00", "SDO request to node 2 (0x602)"),
                              (0x201, b"\x0f\x00", "RPDO to node 1 (0x201)")]:
        w.heard.clear()
        w.saw(_msg(cid, data))
        assert w.first() is not None and needle in w.first(), (cid, w.first())


def test_watch_ignores_own_echo():
    w = MasterWatch([1])
    w.saw(_msg(0x080, is_rx=False))
    assert w.first() is None


def test_armed_watch_faults_on_foreign_sync_and_nmt_only_once_each():
    w = MasterWatch([1])
    w.arm()
    w.saw(_msg(0x601, b"\x40\x41\x60\x00"))            # an SDO request while streaming: not the rule's business
    assert w.new_fault() is None
    w.saw(_msg(0x000, b"\x82\x01"))
    f = w.new_fault()
    assert f is not None and "NMT command 0x82 (reset communication) to node 1" in f
    assert w.new_fault() is None                       # reported once
    w.saw(_msg(0x080))
    assert "SYNC (0x080)" in (w.new_fault() or "")


def test_feedback_feeds_the_watch():
    from woodctl.bus.log import FrameLog
    from woodctl.bus.loop.receiver import Feedback

    fb = Feedback([1, 2, 3, 4], FrameLog(None))
    fb.on_message_received(_msg(cia402.tpdo1_cob_id(1), bytes(6)))
    assert fb.watch.first() is None
    fb.on_message_received(_msg(0x080))
    assert fb.watch.first() == "SYNC (0x080)"


def test_quiet_bus_listens_the_whole_window():
    w = MasterWatch([1])
    t = refuse_other_master(w, 0.05, "here", lambda: None)
    assert t >= 0.05


@pytest.fixture
def channel(tmp_path, monkeypatch):
    d = tmp_path / "lc"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("WOODCTL_LOCALCAN_DIR", str(d))
    return f"listen-{os.getpid()}"


def _other_master(channel: str, frame: can.Message, stop: threading.Event) -> threading.Thread:
    bus = can.Bus(interface="localcan", channel=channel)

    def run():
        try:
            while not stop.is_set():
                bus.send(frame)
                time.sleep(0.002)
        finally:
            bus.shutdown()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


@pytest.mark.parametrize("frame, needle", [(_msg(0x080), "SYNC (0x080)"),
                                           (_msg(0x000, b"\x82\x00"), "NMT command 0x82 (reset communication)")])
def test_execute_refuses_with_another_master_and_sends_nothing(channel, tmp_path, frame, needle):
    from woodctl.bus.executor import execute, options_from_task, prepare
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    task = load_task(SHORT_TASK)
    plan = plan_from_times(task, (0.69, 0.9, 0.78))
    log = tmp_path / "frames.asc"
    opts = options_from_task(task, interface="localcan", channel=channel, bitrate=0, log_path=str(log),
                             realtime=False)
    prep = prepare(plan, opts)
    stop = threading.Event()
    th = _other_master(channel, frame, stop)
    try:
        with pytest.raises(UsageError) as ei:
            execute(prep)
    finally:
        stop.set()
        th.join(5)
    msg = str(ei.value)
    assert ei.value.exit_code == 2 and "\n" not in msg
    assert "another master is on the bus" in msg and needle in msg and f"--channel {channel}" in msg, msg
    frames = list(can.LogReader(str(log)))
    assert frames, "the log holds what was heard"
    assert [m for m in frames if not m.is_rx] == [], "the executor sent frames"
