"""Foreign drives: ros2_canopen's ``cia402_slave.eds`` (tests/data), end to end.

The simulated drive built from it follows its PDO defaults (TPDO1-3 on every
SYNC); bring-up disables the PDOs it does not use and maps the two it uses;
the executor streams a plan; the frame log then shows exactly the frames the
bus-load estimate counts.  Bad EDS files give one line naming the field.
References: CiA 301 PDO rules and frame lengths (docs/busload.md), the EDS file itself.
"""

from __future__ import annotations

import itertools
import pathlib
import time

import can
import canopen
import pytest

from woodctl.cia402 import busload
from woodctl.cia402 import profile as c4
from woodctl.bus.drive.bringup import DriveSettings, configure_drive, describe, disable_unused_pdos, executor_od
from woodctl.cia402.eds import check_eds, default_tpdos, load_eds, missing_objects, skipped_objects
from woodctl.errors import BusError, TaskError
from woodctl.sim.node import EDS_PATH
from woodctl.sim.rig import sim_sync_timeout_factor, start_drives

ROOT = pathlib.Path(__file__).resolve().parents[1]
FOREIGN = str(ROOT / "tests" / "data" / "cia402_slave.eds")
SHORT_TASK = ROOT / "hil" / "data" / "short.toml"
NODES = [1, 2, 3, 4]
_ids = itertools.count()


@pytest.fixture
def channel(request):
    return f"test-eds-{request.node.name}-{next(_ids)}"


def frame(cob: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def drain(bus: can.BusABC, wait: float) -> list[can.Message]:
    out, end = [], time.monotonic() + wait
    while (m := bus.recv(max(0.0, end - time.monotonic()))) is not None:
        out.append(m)
    return out


SETTINGS = DriveSettings(
    cycle_us=2000, heartbeat_ms=0, heartbeat_timeout_ms=0, following_error_counts=10_000, following_error_timeout_ms=20
)


# --------------------------------------------------------------------------- the EDS checks


def test_foreign_eds_has_what_bring_up_needs_but_two_optional_objects():
    check_eds(FOREIGN, 3)
    od = load_eds(FOREIGN, 3)
    assert missing_objects(od) == []
    # the two optional objects, and the drive limits it lacks (0x607F, 0x60C5/0x60C6: woodctl.bus.drive.drivelimits)
    assert skipped_objects(od) == [0x1006, 0x6066, 0x607F, 0x60C5, 0x60C6]
    assert od[0x1800][1].default == 0x40000183  # $NODEID resolved
    assert default_tpdos(od) == [(2, 1), (3, 1), (6, 1)]
    assert skipped_objects(executor_od(3)) == [0x60C5, 0x60C6]  # without an EDS: not known, not written
    assert skipped_objects(load_eds(EDS_PATH, 3)) == []


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("kind", ["garbage", "empty", "directory", "missing", "binary"])
def test_unparsable_eds_is_one_line_exit_2(tmp_path, kind):
    path = {
        "garbage": lambda: _write(tmp_path, "g.eds", "this is [not an\nEDS = file\n[[["),
        "empty": lambda: _write(tmp_path, "e.eds", ""),
        "directory": lambda: str(tmp_path),
        "missing": lambda: str(tmp_path / "nope.eds"),
        "binary": lambda: str(tmp_path / "b.eds") if (tmp_path / "b.eds").write_bytes(bytes(range(256)) * 9) else "",
    }[kind]()
    with pytest.raises(TaskError) as info:
        check_eds(path, 1)
    msg = str(info.value)
    assert info.value.exit_code == 2 and "\n" not in msg
    assert msg.startswith("can.eds: ") and path in msg


def test_eds_missing_objects_named(tmp_path):
    text = pathlib.Path(EDS_PATH).read_text()
    for section in ("[6060]", "[6065]"):  # drop two objects bring-up writes (0x605A is optional: CiA 402)
        text = text.replace(section, "[2" + section[2:])
    path = _write(tmp_path, "lacking.eds", text)
    with pytest.raises(TaskError) as info:
        check_eds(path, 1)
    msg = str(info.value)
    assert "can.eds" in msg and path in msg and "\n" not in msg
    assert "0x6060:0 (modes of operation)" in msg and "0x6065:0 (following error window)" in msg


def test_simulated_drive_refuses_a_bad_eds_with_one_line(tmp_path, channel):
    garbage = _write(tmp_path, "g.eds", "[[[")
    with pytest.raises(TaskError) as info:
        start_drives({"interface": "virtual", "channel": channel}, [1], 0.002, eds=garbage)
    assert str(info.value).startswith("eds: ") and "\n" not in str(info.value)
    text = pathlib.Path(EDS_PATH).read_text().replace("[6041]", "[2041]")
    lacking = _write(tmp_path, "l.eds", text)
    with pytest.raises(TaskError, match=r"lacks objects a simulated drive needs: 0x6041:0"):
        start_drives({"interface": "virtual", "channel": channel}, [1], 0.002, eds=lacking)


# --------------------------------------------------------------------------- the drive follows its EDS


def test_defaults_send_three_tpdos_per_sync_which_is_894_percent(channel):
    """The drive as the EDS leaves it: the issue's 89.4 % at 2 ms and 1 Mbit/s, observed frame by frame."""
    ex = can.Bus(interface="virtual", channel=channel)
    try:
        with start_drives(
            {"interface": "virtual", "channel": channel}, NODES, 0.002, eds=FOREIGN, heartbeat_ms=0, threaded=False
        ) as drives:
            drives.feed(frame(0x000, bytes([0x01, 0x00])))  # NMT start
            drain(ex, 0.0)
            drives.sync()
            got = drain(ex, 0.0)
        assert sorted(m.arbitration_id for m in got) == sorted(
            base + n for base in (0x180, 0x280, 0x380) for n in NODES
        )
        # TPDO1 as bring-up maps it (6 bytes) plus TPDO2 and TPDO3 left on
        observed = (
            busload.frame_bits(0)
            + 4 * busload.frame_bits(6)
            + sum(busload.frame_bits(6 if 0x181 <= m.arbitration_id <= 0x184 else len(m.data)) for m in got)
        )
        left_on = [(6, 1)] + default_tpdos(load_eds(FOREIGN, 1))[1:]
        est = busload.estimate(4, 0.002, 1_000_000, 0.05, tpdos=left_on)
        assert est.bits_per_cycle == pytest.approx(observed + 5 * 65 * 0.002 / 0.05)
        assert round(100 * est.load, 1) == 89.4
        assert round(100 * busload.estimate(4, 0.002, 1_000_000, 0.05).load, 1) == 49.4
    finally:
        ex.shutdown()


@pytest.fixture
def net(channel):
    """The executor's side: a canopen network on its own virtual bus (for SDO)."""
    network = canopen.Network(can.Bus(interface="virtual", channel=channel))
    network.connect()
    yield network
    network.disconnect()


def test_bring_up_maps_pdo1_and_disables_the_rest(channel, net):
    with start_drives({"interface": "virtual", "channel": channel}, [2], 0.002, eds=FOREIGN, heartbeat_ms=0) as drives:
        node = canopen.RemoteNode(2, load_eds(FOREIGN, 2))
        net.add_node(node)
        rl, tl = configure_drive(node, SETTINGS)
        assert rl.entries() == c4.RPDO1_MAP and tl.entries() == c4.TPDO1_MAP
        d = drives[2]
        for comm in (0x1401, 0x1402, 0x1403, 0x1801, 0x1802, 0x1803):
            assert d.od_read(comm, 1) & (1 << 31), hex(comm)
        assert not d.od_read(0x1400, 1) & (1 << 31) and not d.od_read(0x1800, 1) & (1 << 31)
        assert [p.cob_id for p in d.store.tpdos] == [0x182] and list(d.store.rpdos) == [0x202]
        assert d.od_read(0x6065) == 10_000 and d.od_read(0x605A) == 6
        assert disable_unused_pdos(node) == []  # nothing left to disable
        lines = describe([2], [SETTINGS], [node.object_dictionary])
        assert "  skip 0x1006:0 communication cycle period: the EDS has no such object" in lines
        assert any("every other RPDO and TPDO" in line for line in lines)
        # a drive that refuses to disable a PDO stops bring-up with one line
        d.od_write(0x1802, 1, 0x40000382)  # TPDO3 valid again ...

        def refuse(sub, value):
            raise canopen.SdoAbortedError(0x08000020)

        d.store.write_checks[0x1802] = refuse  # ... and the drive refuses to let go
        with pytest.raises(BusError, match="node 2: SDO disabling the other PDOs aborted"):
            configure_drive(node, SETTINGS)


def test_own_drive_has_no_other_pdos_to_disable(channel, net):
    with start_drives({"interface": "virtual", "channel": channel}, [4], 0.002, heartbeat_ms=0):
        node = canopen.RemoteNode(4, executor_od(4))  # no EDS: predefined set probed
        net.add_node(node)
        configure_drive(node, SETTINGS)
        assert disable_unused_pdos(node) == []


# --------------------------------------------------------------------------- end to end


def _per_cycle(frames: list[can.Message]) -> list[list[can.Message]]:
    """The frames between consecutive SYNCs (SYNC first), for cycles with a full set of RPDOs."""
    cycles, cur = [], None
    for f in frames:
        if f.arbitration_id == c4.SYNC_COB_ID:
            if cur is not None:
                cycles.append(cur)
            cur = [f]
        elif cur is not None:
            cur.append(f)
    return cycles


def test_foreign_drives_end_to_end_load_estimate_equals_the_frame_log(channel, tmp_path):
    from woodctl.bus.executor import execute, options_from_task, prepare
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    task = load_task(SHORT_TASK)
    plan = plan_from_times(task, (0.69, 0.9, 0.78))
    cyc = 0.010  # timing is not what this test is about
    log = tmp_path / "frames.blf"
    opts = options_from_task(
        task,
        interface="virtual",
        channel=channel,
        bitrate=0,
        cycle_s=cyc,
        eds=FOREIGN,
        log_path=str(log),
        ride_through_s=0.1,  # as the demo: drives on this host freeze with it
    )
    check_eds(FOREIGN, 1)
    prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
    factor = max(sim_sync_timeout_factor(cyc), prep.timeouts.drive_sync_timeout_s / cyc)
    with start_drives(
        {"interface": "virtual", "channel": channel},
        list(opts.nodes),
        cyc,
        [a.counts_per_unit for a in opts.axes],
        [float(x) for x in task.waypoints[0]],
        eds=FOREIGN,
        heartbeat_ms=task.can.heartbeat_ms,
        sync_timeout_factor=factor,
    ) as d:
        out = execute(prep)
        disabled = {
            n: [hex(c) for c in (0x1401, 0x1402, 0x1801, 0x1802) if d[n].od_read(c, 1) & (1 << 31)] for n in NODES
        }
    assert out.exit_code == 0, out.report["faults"]
    assert all(j["final_state"] == "SWITCH_ON_DISABLED" for j in out.report["joints"])
    assert disabled == {n: ["0x1401", "0x1402", "0x1801", "0x1802"] for n in NODES}
    frames = list(can.LogReader(str(log)))
    cycles = _per_cycle(frames)
    streaming = [c for c in cycles if sum(1 for f in c if 0x201 <= f.arbitration_id <= 0x204) == 4][5:-5]
    assert len(streaming) > 100
    # the window: whole cycles of the streaming phase; a TPDO belongs to the cycle of the SYNC before it
    t0, t1 = streaming[0][0].timestamp, streaming[-1][-1].timestamp
    window = [f for f in frames if t0 <= f.timestamp <= t1]
    n = len(streaming)
    count = {cob: sum(1 for f in window if f.arbitration_id == cob) for cob in {f.arbitration_id for f in window}}
    assert count.pop(0x80) == n
    for node in NODES:
        assert count.pop(0x200 + node) == n  # RPDO1, sent by the executor
        assert abs(count.pop(0x180 + node) - n) <= 1  # TPDO1: one per SYNC (one may fall outside the window)
    tpdo_others = {hex(cob): k for cob, k in count.items() if 0x181 <= cob <= 0x57F}
    assert tpdo_others == {}  # TPDO2/TPDO3 (0x280+n, 0x380+n) stay off
    observed = sum(busload.frame_bits(len(f.data)) for f in window if f.arbitration_id <= 0x57F) / n
    est = prep.load_at_task_bitrate
    hb_bits = (len(NODES) + 1) * busload.frame_bits(1) * cyc / (task.can.heartbeat_ms * 1e-3)
    assert observed == pytest.approx(est.bits_per_cycle - hb_bits, abs=len(NODES) * busload.frame_bits(6) / n)
    # heartbeats: drives and executor, one each per heartbeat period
    hb = sum(k for cob, k in count.items() if 0x701 <= cob <= 0x77F)
    expected = (len(NODES) + 1) * (t1 - t0) / (task.can.heartbeat_ms * 1e-3)
    assert abs(hb - expected) <= len(NODES) + 1 + 0.05 * expected
