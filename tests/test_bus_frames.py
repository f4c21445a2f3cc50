"""Frame layouts in bytes, the PDO map read from canopen, the controlword logic, the log and the fast virtual bus."""

from __future__ import annotations

import struct

import can
import pytest

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.bringup import PdoLayout, executor_od, interpolation_period, _sdo_steps, DriveSettings
from woodctl.bus.loop.phases import blend as _blend, cw_toward as _cw_toward
from woodctl.cia402.profile import State
from woodctl.bus.log import CountingBus, FrameLog
from woodctl.canbus.vbus import FastVirtualBus


def test_rpdo_and_tpdo_bytes():
    # controlword 0x000F, target -2 counts: 0F 00 | FE FF FF FF
    assert cia402.pack_rpdo(0x000F, -2) == bytes([0x0F, 0x00, 0xFE, 0xFF, 0xFF, 0xFF])
    # statusword 0x1237 (OPERATION_ENABLED + bits), position 1 000 000 = 0x000F4240
    assert cia402.pack_tpdo(0x1237, 1_000_000) == bytes([0x37, 0x12, 0x40, 0x42, 0x0F, 0x00])
    assert cia402.unpack_tpdo(bytes([0x37, 0x12, 0x40, 0x42, 0x0F, 0x00])) == (0x1237, 1_000_000)


def test_pdo_layout_from_canopen_map():
    import canopen
    node = canopen.RemoteNode(3, executor_od(3))
    m = node.rpdo[1]
    m.clear()
    for index, sub, bits in cia402.RPDO1_MAP:
        m.add_variable(index, sub, bits)
    m.cob_id = cia402.rpdo1_cob_id(3)
    lay = PdoLayout.from_map(m)
    assert lay.entries() == cia402.RPDO1_MAP
    assert lay.fields == ((0x6040, 0, 0, 16), (0x607A, 0, 16, 32))
    assert lay.struct_format == "<Hi"
    msg = can.Message(arbitration_id=0x203, data=bytearray(6), is_extended_id=False)
    struct.Struct(lay.struct_format).pack_into(msg.data, 0, 0x0002, 123456)
    assert bytes(msg.data) == cia402.pack_rpdo(0x0002, 123456)
    t = node.tpdo[1]
    t.clear()
    for index, sub, bits in cia402.TPDO1_MAP:
        t.add_variable(index, sub, bits)
    t.cob_id = cia402.tpdo1_cob_id(3)
    assert PdoLayout.from_map(t).struct_format == "<Hi"


def test_sdo_payloads():
    s = DriveSettings(cycle_us=2000, heartbeat_ms=50, heartbeat_timeout_ms=150, following_error_counts=10000,
                      following_error_timeout_ms=20)
    steps = {(i, sub): data for _, i, sub, data in _sdo_steps(s, 1)}
    assert steps[(0x6060, 0)] == b"\x08"
    assert steps[(0x60C2, 1)] == b"\x02" and steps[(0x60C2, 2)] == b"\xfd"           # 2 x 10^-3 s
    assert steps[(0x1006, 0)] == (2000).to_bytes(4, "little")
    assert steps[(0x1017, 0)] == (50).to_bytes(2, "little")
    assert steps[(0x1016, 1)] == bytes([150, 0, 0x7F, 0])                           # node 0x7F, 150 ms
    assert steps[(0x6065, 0)] == (10000).to_bytes(4, "little")
    assert steps[(0x605A, 0)] == (6).to_bytes(2, "little")
    assert interpolation_period(1000) == (1, -3)
    assert interpolation_period(500) == (50, -5) or interpolation_period(500) == (5, -4)
    assert interpolation_period(250) == (25, -5) or interpolation_period(250)[0] * 10.0 ** interpolation_period(250)[1] == pytest.approx(250e-6)


def test_sync_heartbeat_frames():
    assert cia402.SYNC_COB_ID == 0x80 and cia402.EXECUTOR_HEARTBEAT_COB_ID == 0x77F
    assert cia402.heartbeat_cob_id(2) == 0x702 and cia402.emcy_cob_id(4) == 0x84


@pytest.mark.parametrize("state,target,last,expect", [
    (State.SWITCH_ON_DISABLED, State.OPERATION_ENABLED, 0, 0x0006),
    (State.READY_TO_SWITCH_ON, State.OPERATION_ENABLED, 6, 0x0007),
    (State.SWITCHED_ON, State.OPERATION_ENABLED, 7, 0x000F),
    (State.OPERATION_ENABLED, State.OPERATION_ENABLED, 0xF, 0x000F),
    (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, 0xF, 0x0002),
    (State.QUICK_STOP_ACTIVE, State.QUICK_STOP_ACTIVE, 2, 0x0002),       # hold: never re-enable
    (State.FAULT, State.QUICK_STOP_ACTIVE, 0xF, 0x0002),
    (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, 2, 0x0000),
    (State.FAULT, State.SWITCH_ON_DISABLED, 0x0002, 0x0080),            # bit 7 rises
    (State.FAULT, State.SWITCH_ON_DISABLED, 0x0080, 0x0000),            # bit 7 low first
    (None, State.OPERATION_ENABLED, 0, 0x0000),
])
def test_controlword_toward(state, target, last, expect):
    assert _cw_toward(state, target, last) == expect


def test_preroll_blend_within_half_the_limits():
    rows = _blend([0, 0], [1000, -500], [1e6, 1e6], [0.6, 0.6], [0.8, 0.8], 2e-3)
    assert rows[-1] == [1000, -500]
    d1 = [abs(b[0] - a[0]) / 1e6 / 2e-3 for a, b in zip(rows, rows[1:])]
    assert max(d1) <= 0.3 + 1e-3
    assert _blend([5, 5], [5, 5], [1e6] * 2, [1] * 2, [1] * 2, 1e-3) == []


def test_fast_virtual_bus_delivers_independent_copies():
    ch = "test-fast-vbus"
    tx = FastVirtualBus(channel=ch)
    rx = can.Bus(interface="virtual", channel=ch)
    try:
        m = can.Message(arbitration_id=0x201, data=bytearray(cia402.pack_rpdo(0xF, 7)), is_extended_id=False)
        tx.send(m)
        m.data[0] = 0x02                          # the sender reuses its prebuilt frame
        got = rx.recv(1.0)
        assert got.arbitration_id == 0x201 and bytes(got.data) == cia402.pack_rpdo(0xF, 7)
        assert got.is_rx and got.dlc == 6 and got.channel == ch
        assert tx.recv(0.01) is None              # no echo to the sender
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_frame_log_counts_and_reads_back(tmp_path, suffix):
    ch = "test-log"
    path = tmp_path / f"f{suffix}"
    bus = FastVirtualBus(channel=ch)
    peer = can.Bus(interface="virtual", channel=ch)
    log = FrameLog(path)
    try:
        cb = CountingBus(bus, log)
        for i in range(50):
            cb.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
            log.received(can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=False, is_rx=True))
    finally:
        log.close()
        log.close()                                # idempotent
        bus.shutdown()
        peer.shutdown()
    frames = list(can.LogReader(str(path)))
    assert log.n_sent == 50 and log.n_received == 50 and log.n_written == 100 == len(frames)
    assert sum(1 for f in frames if f.arbitration_id == 0x80 and not f.is_rx) == 50


def test_frame_log_rejects_other_suffixes(tmp_path):
    from woodctl.errors import UsageError
    with pytest.raises(UsageError, match="--log"):
        FrameLog(tmp_path / "x.txt")


def test_feedback_listener_decodes_tpdo_heartbeat_emcy_sdo():
    from woodctl.bus.loop.receiver import Feedback
    log = FrameLog(None)
    try:
        fb = Feedback([1, 2], log)
        fb.sync_index = 41
        fb.on_message_received(can.Message(arbitration_id=0x182, data=cia402.pack_tpdo(0x0237, -5),
                                           is_extended_id=False))
        assert fb.latest == [(0, 0, -1, 0), (0x0237, -5, 41, 1)] and fb.tpdo_count == [0, 1]
        fb.on_message_received(can.Message(arbitration_id=0x701, data=[0x00], is_extended_id=False))
        fb.on_message_received(can.Message(arbitration_id=0x701, data=[0x85], is_extended_id=False))  # toggle bit
        assert fb.hb_state[0] == 0x05 and fb.bootup_ns[0] > 0
        fb.on_message_received(can.Message(arbitration_id=0x82, data=bytes([0x00, 0x87, 0x11, 0, 0, 0, 0, 0]),
                                           is_extended_id=False))
        fb.on_message_received(can.Message(arbitration_id=0x82, data=bytes(8), is_extended_id=False))  # reset: kept
        assert len(fb.emcy) == 2  # the error reset is queued too (reported, never a fault: woodctl.bus.loop.emcy)
        _, axis, code, reg, _raw = fb.emcy[0]
        assert (axis, code, reg) == (1, 0x8700, 0x11) and fb.emcy[1][1:4] == (1, 0x0000, 0x00)
        # expedited upload response of 0x6041:0 = 0x0008 (FAULT) from node 2 (CiA 301: 0x4B, index LE, sub, data)
        fb.on_message_received(can.Message(arbitration_id=0x582, data=bytes([0x4B, 0x41, 0x60, 0, 0x08, 0, 0, 0]),
                                           is_extended_id=False))
        assert fb.sdo_status[1][0] == 0x0008
        assert log.n_received == 6
    finally:
        log.close()


def test_sdo_request_frames():
    from woodctl.bus.loop.receiver import sdo_read_request, sdo_write_u16_request
    # CiA 301 initiate upload: ccs 2 (0x40), index 0x6041 LE, sub 0; download 2 bytes expedited: 0x2B
    assert bytes(sdo_read_request(3, 0x6041).data) == bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])
    assert sdo_read_request(3, 0x6041).arbitration_id == 0x603
    assert bytes(sdo_write_u16_request(3, 0x6040, 0, 0x0080).data) == bytes([0x2B, 0x40, 0x60, 0, 0x80, 0, 0, 0])
