"""Simulated drives in their own process (woodctl.sim.rig.DrivesProcess, ``python -m woodctl.sim``) on localcan.

Protocol references as in test_sim.py (CiA 301 boot-up and EMCY, CiA 402
SYNC watchdog); the executor side is a plain python-can bus in this process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time

import can
import canopen
import pytest

from woodctl.cia402 import profile as c4
from woodctl.errors import BusError, UsageError
from woodctl.sim.faults import parse_inject
from woodctl.sim.rig import DrivesProcess, start_drives_process


@pytest.fixture
def lc(monkeypatch):
    d = tempfile.mkdtemp(prefix="lcp")
    monkeypatch.setenv("WOODCTL_LOCALCAN_DIR", d)
    yield d
    import shutil

    shutil.rmtree(d, ignore_errors=True)


def frame(cob: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def collect(bus: can.BusABC, seconds: float) -> list[can.Message]:
    out, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        m = bus.recv(left)
        if m is not None:
            out.append(m)
    return out


def test_ready_bootup_sdo_and_clean_stop(lc):
    ex = can.Bus(interface="localcan", channel="proc")
    try:
        with start_drives_process(
            "localcan", "proc", [3, 5], 0.004, [1e5, 2e5], [0.5, -0.25], heartbeat_ms=0
        ) as drives:
            assert drives.ready_line == "ready nodes=3,5 interface=localcan channel=proc cycle_ms=4"
            assert drives.returncode is None
            ex.send(frame(c4.NMT_COB_ID, bytes([0x82, 0])))  # reset communication: boot-up again
            boot = [(m.arbitration_id, bytes(m.data)) for m in collect(ex, 0.5) if m.arbitration_id in (0x703, 0x705)]
            assert sorted(boot[-2:]) == [(0x703, b"\x00"), (0x705, b"\x00")]
            net = canopen.Network(ex)
            net.connect()  # notifier on the same bus
            try:
                node = net.add_node(5, canopen.objectdictionary.ObjectDictionary())
                node.sdo.RESPONSE_TIMEOUT = 2.0
                assert int.from_bytes(node.sdo.upload(0x1006, 0), "little") == 4000
                assert int.from_bytes(node.sdo.upload(0x6064, 0), "little", signed=True) == -50_000
            finally:
                net.disconnect()
        assert drives.returncode == 0
        assert drives.stderr.strip() == "python -m woodctl.sim: stopped; 3:SWITCH_ON_DISABLED 5:SWITCH_ON_DISABLED"
        assert drives.stop() == 0  # idempotent
    finally:
        ex.shutdown()


@pytest.mark.parametrize("factor", [1.5, 10.0])
def test_sync_timeout_factor_reaches_the_drives(lc, factor):
    """Enable one drive over the bus, stop SYNC: its EMCY 0x8700 comes no sooner than factor x 0x1006."""
    cyc = 0.004
    ex = can.Bus(interface="localcan", channel=f"stf{factor:g}")
    try:
        with DrivesProcess("localcan", f"stf{factor:g}", [1], cyc, heartbeat_ms=0, sync_timeout_factor=factor):
            ex.send(frame(0x000, bytes([0x01, 0x01])))  # NMT start
            net = canopen.Network(ex)
            net.connect()
            node = net.add_node(1, canopen.objectdictionary.ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = 2.0
            node.sdo.download(0x6060, 0, bytes([8]))
            net.notifier.stop()  # the test reads the bus itself now
            for cw in (0x06, 0x07, 0x0F, 0x0F, 0x0F):
                ex.send(frame(c4.SYNC_COB_ID))
                ex.send(frame(c4.rpdo1_cob_id(1), c4.pack_rpdo(cw, 0)))
                time.sleep(0.001)
            t_last = time.monotonic()
            ex.send(frame(c4.SYNC_COB_ID))
            states = []
            emcy_at = None
            while time.monotonic() - t_last < 3.0 and emcy_at is None:
                m = ex.recv(0.5)
                if m is None:
                    continue
                if m.arbitration_id == c4.tpdo1_cob_id(1):
                    states.append(c4.decode_statusword(c4.unpack_tpdo(m.data)[0]))
                elif m.arbitration_id == c4.emcy_cob_id(1):
                    emcy_at = time.monotonic()
                    assert bytes(m.data[:3]) == b"\x00\x87\x11"
            assert c4.State.OPERATION_ENABLED in states
            assert emcy_at is not None, "no EMCY after SYNC stopped"
            assert emcy_at - t_last >= factor * cyc  # the watchdog cannot trip earlier
    finally:
        ex.shutdown()


def test_injections_and_rt_priority_are_passed_on(lc):
    injections = [parse_inject("stall:node=2:at=1"), parse_inject("sigint:at=1")]
    with DrivesProcess("localcan", "flags", [1, 2], 0.002, injections=injections, rt_priority=5, heartbeat_ms=0) as d:
        assert "--inject" in d.argv and "stall:node=2:at=1" in d.argv and "sigint:at=1" not in d.argv
        expected = " realtime=fifo:5" if os.geteuid() == 0 else " realtime=refused"
        assert d.ready_line.endswith(expected)
    assert d.returncode == 0


def test_refused_flags_raise_usage_error_with_the_sims_line(lc):
    with pytest.raises(UsageError) as info:
        DrivesProcess("localcan", "bad", [1, 2], 0.002, injections=[parse_inject("stall:node=9:at=1")])
    msg = str(info.value)
    assert msg.startswith("--inject: bad value 'stall:node=9:at=1'") and "\n" not in msg


def test_not_ready_in_time_is_a_bus_error(lc):
    with pytest.raises(BusError, match="not ready within"):
        DrivesProcess("localcan", "slow", [1], 0.002, ready_timeout_s=0.01)


def test_the_drives_exit_with_their_parent(lc):
    code = (
        "import sys, time\nfrom woodctl.sim.rig import DrivesProcess\n"
        "d = DrivesProcess('localcan', 'orphan', [1], 0.002, heartbeat_ms=0)\n"
        "print(d.pid, flush=True)\ntime.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        pid = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    if f.read().split(") ", 1)[1][0] in "ZX":
                        break  # exited (a zombie until someone reaps it)
            except FileNotFoundError:
                break
            time.sleep(0.05)
        else:
            os.kill(pid, signal.SIGKILL)
            pytest.fail("the drives process outlived its parent by 10 s")
    finally:
        if parent.poll() is None:
            parent.kill()
        parent.communicate()


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--sync-timeout-factor", "0.5"], "--sync-timeout-factor"),
        (["--sync-timeout-factor", "nan"], "--sync-timeout-factor"),
        (["--rt-priority", "100"], "--rt-priority"),
        (["--eds", "/nonexistent/drive.eds"], "--eds"),
    ],
)
def test_cli_new_flags_bad_values(argv, flag, capsys, lc):
    from woodctl.sim.__main__ import main

    assert main(["--interface", "localcan", "--channel", "cli-bad"] + argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err and "Traceback" not in err


def test_foreign_eds_in_the_drives_process(lc):
    """``--eds``: the process builds its drives from ros2_canopen's EDS (TPDO1-3 on by default)."""
    import pathlib

    eds = str(pathlib.Path(__file__).resolve().parent / "data" / "cia402_slave.eds")
    ex = can.Bus(interface="localcan", channel="foreign")
    try:
        with DrivesProcess("localcan", "foreign", [7], 0.002, heartbeat_ms=0, eds=eds) as d:
            assert "--eds" in d.argv
            ex.send(frame(0x000, bytes([0x01, 0x07])))  # NMT start
            time.sleep(0.2)
            ex.send(frame(c4.SYNC_COB_ID))
            got = sorted(
                (m.arbitration_id, bytes(m.data)[:1]) for m in collect(ex, 0.5) if m.arbitration_id & 0x7F == 7
            )
        # the boot-up frame (no heartbeat: 0x1017 = 0), then one SYNC: TPDO1, TPDO2, TPDO3 as the EDS enables them
        assert [i for i, _ in got] == [0x187, 0x287, 0x387, 0x707] and got[-1] == (0x707, b"\x00")
    finally:
        ex.shutdown()
