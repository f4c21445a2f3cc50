"""Issue 19: the frame log in bus order, and a ``--dry-run`` that lists exactly the real run's SDO writes.

References: CiA 301 (SDO is request/response: the client sends 0x600 + n, the server answers 0x580 + n;
an expedited download request is ``0x23 | (4 - size) << 2`` with index, sub-index and data; TPDOs of
transmission type 1 answer the SYNC), and the frames a real run puts on the bus (its frame log).
"""

from __future__ import annotations

import itertools
import pathlib
import re
import time

import can
import pytest

from woodctl.bus.log import FrameLog, log_clock
from woodctl.bus.logorder import order_problems

ROOT = pathlib.Path(__file__).resolve().parents[1]
FOREIGN = str(ROOT / "tests" / "data" / "cia402_slave.eds")
SHORT_TASK = ROOT / "hil" / "data" / "short.toml"
NODES = [1, 2, 3, 4]
_ids = itertools.count()
_WRITE = re.compile(r"^  write 0x([0-9A-F]{4}):(\d+) .* \(([0-9a-f]+)\)(?: \(node(?:\(s\))? ([\d, ]+)\))?$")


def f(t, cid, data=b"", rx=True):
    return can.Message(timestamp=t, arbitration_id=cid, data=data, is_rx=rx, is_extended_id=False)


def test_order_problems_finds_each_violation_and_passes_bus_order():
    good = [f(0.0, 0x602, rx=False), f(0.001, 0x582), f(0.002, 0x80, rx=False), f(0.0025, 0x182), f(0.003, 0x182 + 1)]
    assert order_problems(good) == []
    assert "SDO response of node 2" in order_problems([f(0.0, 0x582), f(0.001, 0x602, rx=False)])[0]
    assert "TPDO 0x182" in order_problems([f(0.0, 0x182), f(0.001, 0x80, rx=False)])[0]
    two = order_problems([f(0.0, 0x80, rx=False), f(0.001, 0x182), f(0.002, 0x182)])  # one SYNC, two answers
    assert len(two) == 1 and "before the SYNC it answers" in two[0]
    assert "steps back 0.500 ms" in order_problems([f(0.001, 0x80), f(0.0005, 0x80)])[0]
    assert order_problems([f(0.0, 0x202, rx=False), f(0.0, 0x80, rx=False)]) == []  # an RPDO is not a TPDO


class _Recorder:
    """A bus whose send notes the log clock when the frame goes out."""

    def __init__(self):
        self.at = []

    def send(self, msg, timeout=None):
        self.at.append(log_clock())


def test_frames_are_stamped_when_they_go_to_the_bus_and_written_in_that_order(tmp_path):
    log = FrameLog(tmp_path / "x.blf")  # BLF keeps absolute stamps (ASC writes relative ones)
    bus = _Recorder()
    before = log_clock()
    log.send(bus, f(0, 0x602, b"\x40\x41\x60\x00"), 0.1)
    rx = f(123.0, 0x582, b"\x4b\x41\x60\x00\x40\x02")  # the bus' own stamp is another clock
    log.received(rx)
    log.close()
    frames = list(can.LogReader(str(tmp_path / "x.blf")))
    assert [m.arbitration_id for m in frames] == [0x602, 0x582]
    assert before <= frames[0].timestamp <= bus.at[0] + 1e-6 <= frames[1].timestamp + 1e-6
    assert order_problems(frames) == []


def _downloads(frames, node):
    """(index, sub, data) of the expedited SDO download requests to ``node``, in log order."""
    out = []
    for m in frames:
        d = bytes(m.data)
        if m.arbitration_id == 0x600 + node and len(d) == 8 and d[0] & 0xE3 == 0x23:
            size = 4 - ((d[0] >> 2) & 3)
            out.append((int.from_bytes(d[1:3], "little"), d[3], d[4 : 4 + size]))
    return out


def _listed(lines, node):
    out = []
    for line in lines:
        m = _WRITE.match(line)
        if m is None:
            continue
        who = m.group(4)
        if who is not None and node not in [int(x) for x in who.split(",")]:
            continue
        out.append((int(m.group(1), 16), int(m.group(2)), bytes.fromhex(m.group(3))))
    return out


def test_dry_run_lists_exactly_the_sdo_writes_of_the_real_run_foreign_eds(tmp_path):
    from woodctl.bus.drive.drywrites import default_value
    from woodctl.cia402.eds import load_eds
    from woodctl.bus.executor import execute, options_from_task, prepare
    from woodctl.planner import plan_from_times
    from woodctl.sim.rig import sim_sync_timeout_factor, start_drives
    from woodctl.task import load_task

    channel = f"test-order-{time.time_ns()}-{next(_ids)}"
    task = load_task(SHORT_TASK)
    plan = plan_from_times(task, (0.69, 0.9, 0.78))
    cyc = 0.010
    log = tmp_path / "frames.blf"
    opts = options_from_task(task, interface="virtual", channel=channel, bitrate=0, cycle_s=cyc, eds=FOREIGN,
                             log_path=str(log), ride_through_s=0.1)
    prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
    lines = prep.bringup_lines()
    assert any("skip 0x1006:0" in x for x in lines) and any("skip 0x6066:0" in x for x in lines)
    factor = max(sim_sync_timeout_factor(cyc), prep.timeouts.drive_sync_timeout_s / cyc)
    with start_drives({"interface": "virtual", "channel": channel}, NODES, cyc, [a.counts_per_unit for a in opts.axes],
                      [float(x) for x in task.waypoints[0]], eds=FOREIGN, heartbeat_ms=task.can.heartbeat_ms,
                      sync_timeout_factor=factor):
        out = execute(prep)
    assert out.exit_code == 0, out.report["faults"]
    frames = list(can.LogReader(str(log)))
    assert order_problems(frames, limit=20) == []
    first_sync = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x80)
    for n in NODES:
        real = _downloads(frames[:first_sync], n)
        listed = _listed(lines, n)
        assert len(real) > 10
        assert real == listed, (n, [(hex(i), s, d.hex()) for i, s, d in real], lines)
        # at the end: 0x1016:1 back to what the drive held (its EDS default after the NMT reset)
        end = _downloads(frames[first_sync:], n)
        old = default_value(load_eds(FOREIGN, n), 0x1016, 1)
        assert end[-1] == (0x1016, 1, old.to_bytes(4, "little")), end[-3:]
    assert out.report["info"]["restored"] == dict.fromkeys(NODES, f"0x1016:1 restored to 0x{old:08X}")


@pytest.mark.parametrize("eds", [None, FOREIGN])
def test_dry_run_names_what_covers_an_absent_optional_object(eds):
    from woodctl.bus.drive.bringup import DriveSettings, describe
    from woodctl.cia402.eds import load_eds

    s = DriveSettings(cycle_us=2000, heartbeat_ms=50, heartbeat_timeout_ms=150, following_error_counts=10,
                      following_error_timeout_ms=20)
    ods = [load_eds(eds, 1)] if eds else None
    lines = describe([1], [s], ods)
    text = "\n".join(lines)
    if eds:
        assert "skip 0x1006:0" in text and "covered: the drive takes its cycle from 0x60C2" in text
        assert "write 0x1006" not in text and "write 0x6066" not in text
    else:
        assert "write 0x1006:0" in text and "write 0x6066:0" in text and "skip" not in text
