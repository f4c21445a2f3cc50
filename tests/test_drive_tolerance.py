"""Issue 19: what CiA 301/402 allow a drive to do, and what bring-up and the loop make of it.

References: CiA 301 (SDO abort codes, identity 0x1018, device type 0x1000 profile 402, no SDO in NMT
STOPPED, EMCY error codes and the 0x0000 reset), CiA 402 (0x6061 may follow 0x6060 late, statusword
bits 9/10/12, quick-stop option codes 0x605A), the task keys as docs/inputs.md documents them.  The
drives are the simulated drive with quirks (woodctl.sim.quirks) on python-can's virtual bus.
"""

from __future__ import annotations

import copy
import itertools
import pathlib
import struct
import time
import tomllib

import can
import canopen
import pytest

from woodctl.cia402 import profile as c4
from woodctl.bus.drive.bringup import DriveSettings, configure_drive, executor_od
from woodctl.cia402.profile import State
from woodctl.bus.drive.drivecheck import IdentityError, restore_consumers
from woodctl.bus.loop.emcy import emcy_is_warning
from woodctl.bus.loop.faultlog import FaultKind
from woodctl.errors import BusError, TaskError, UsageError
from woodctl.sim.quirks import Quirks, apply_quirks, parse_quirks
from woodctl.sim.rig import start_drives
from woodctl.task import task_from_dict
from woodctl.task.drive import parse_emcy_pattern

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHORT_TASK = ROOT / "hil" / "data" / "short.toml"
FOREIGN = str(ROOT / "tests" / "data" / "cia402_slave.eds")
_ids = itertools.count()
SETTINGS = DriveSettings(
    cycle_us=2000, heartbeat_ms=0, heartbeat_timeout_ms=150, following_error_counts=10_000,
    following_error_timeout_ms=20,
)


# --------------------------------------------------------------------------- task keys


def _task(**can):
    data = tomllib.loads(SHORT_TASK.read_text())
    data = copy.deepcopy(data)
    data.setdefault("can", {}).update(can)
    return task_from_dict(data, source="t.toml")


def test_real_drive_keys_defaults_fit_real_drives():
    c = _task().can
    assert c.enable_timeout_s >= 5.0 and c.mode_timeout_s >= 0.5
    assert c.quick_stop_options == (6, 5, 2, 1) and c.emcy_warnings == () and c.identity is None
    assert c.heartbeat_node == 0x7F and c.fault_reset is False


def test_real_drive_keys_parsed():
    c = _task(
        enable_timeout_s=8,
        mode_timeout_s=1.5,
        quick_stop_options=[2, 1],
        emcy_warnings=[0x3210, "0x42xx", "0xFxxx"],
        identity={"vendor": 0x1234, "revision": 7},
        heartbeat_node=0x70,
        fault_reset=True,
    ).can
    assert (c.enable_timeout_s, c.mode_timeout_s, c.quick_stop_options) == (8.0, 1.5, (2, 1))
    assert c.emcy_warnings == ((0x3210, 0xFFFF), (0x4200, 0xFF00), (0xF000, 0xF000))
    assert c.identity == (0x1234, None, 7) and c.heartbeat_node == 0x70 and c.fault_reset


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("emcy_warnings", ["0x32"], "can.emcy_warnings[0]"),
        ("emcy_warnings", [0], "error reset"),
        ("emcy_warnings", "0x3210", "must be a list"),
        ("identity", {"serial": 1}, "can.identity.serial"),
        ("identity", {"vendor": -1}, "can.identity.vendor"),
        ("quick_stop_options", [], "can.quick_stop_options"),
        ("quick_stop_options", [2, 2], "distinct"),
        ("heartbeat_node", 2, "must differ from every drive's node id"),
        ("heartbeat_node", 128, "can.heartbeat_node"),
        ("mode_timeout_s", 0, "can.mode_timeout_s"),
        ("enable_timeout_s", 1e6, "can.enable_timeout_s"),
        ("fault_reset", 1, "can.fault_reset"),
    ],
)
def test_real_drive_keys_bad_input_names_the_field(key, value, words):
    with pytest.raises(TaskError) as info:
        _task(**{key: value})
    msg = str(info.value)
    assert msg.startswith("t.toml: ") and words in msg and "\n" not in msg, msg


def test_emcy_warning_patterns_codes_and_classes():
    assert parse_emcy_pattern("0x32xx") == (0x3200, 0xFF00)
    assert parse_emcy_pattern("0x3XXX") == (0x3000, 0xF000)
    assert parse_emcy_pattern(0xFF01) == (0xFF01, 0xFFFF)
    assert parse_emcy_pattern("0x32") is None and parse_emcy_pattern(True) is None
    pats = [parse_emcy_pattern("0x32xx"), parse_emcy_pattern(0x4210)]
    assert emcy_is_warning(0x3211, pats) and emcy_is_warning(0x4210, pats)
    assert not emcy_is_warning(0x3311, pats) and not emcy_is_warning(0x4211, pats)
    assert not emcy_is_warning(0x0000, [(0, 0)])  # the error reset is never a warning match (nor a fault)


def test_quirk_specs_parse_per_node_and_refuse_bad_values():
    q = parse_quirks(["late-mode=0.3", "node=2:qs-options=0/1/2:no-bit10:vendor=0x1234"], [1, 2])
    assert q[1].late_mode_s == 0.3 and q[1].qs_options is None
    assert q[2].late_mode_s == 0.3 and q[2].qs_options == (0, 1, 2) and q[2].no_bit10 and q[2].identity == {1: 0x1234}
    for bad, words in (("node=3:no-bit10", "node 3"), ("lat-mode=1", "unknown quirk"), ("no-bit10=1", "no value"),
                       ("slow-enable=-1", "slow-enable"), ("boot-emcy=0x10000", "boot-emcy")):
        with pytest.raises(UsageError, match="--quirks") as info:
            parse_quirks([bad], [1, 2])
        assert words in str(info.value)


# --------------------------------------------------------------------------- bring-up against quirky drives


@pytest.fixture
def channel(request):
    return f"test-tol-{request.node.name}-{next(_ids)}"


@pytest.fixture
def net(channel):
    network = canopen.Network(can.Bus(interface="virtual", channel=channel))
    network.connect()
    yield network
    network.disconnect()


def _drive(channel, net, quirks=None, eds=None, node=2):
    drives = start_drives({"interface": "virtual", "channel": channel}, [node], 0.002, heartbeat_ms=0, eds=eds,
                          quirks={node: quirks} if quirks else None)
    rn = canopen.RemoteNode(node, canopen.import_od(eds, node) if eds else executor_od(node))
    net.add_node(rn)
    return drives, rn


def test_mode_display_late_is_polled_up_to_the_timeout(channel, net):
    drives, node = _drive(channel, net, Quirks(late_mode_s=0.2))
    with drives:
        notes = {}
        configure_drive(node, SETTINGS, notes=notes)
        # CiA 402: 0x6061 follows 0x6060 once the drive has switched; 0x6060 is the first write, so the
        # poll starts a few SDO round trips (well under 0.1 s on the virtual bus) after it
        assert 0.1 < notes["mode_wait_s"] < 0.5
        drives[2].od_write(0x6060, 0, 0)
        time.sleep(0.3)  # the display has followed to 0
        assert drives[2].od_read(0x6061) == 0
        with pytest.raises(BusError, match=r"0x6061 reads 0 after .* within can.mode_timeout_s = 0.05 s"):
            configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "mode_timeout_s": 0.05}))


def test_quick_stop_option_first_accepted_of_the_preference_list(channel, net):
    drives, node = _drive(channel, net, Quirks(qs_options=(0, 1, 2)))
    with drives:
        notes = {}
        configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "quick_stop_options": (6, 5, 2, 1)}), notes=notes)
        assert notes["quick_stop_option"] == 2 and drives[2].od_read(0x605A) == 2
        with pytest.raises(BusError) as info:
            configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "quick_stop_options": (6, 5)}))
        assert "6 (0x06090030), 5 (0x06090030)" in str(info.value) and "can.quick_stop_options" in str(info.value)


def test_identity_mismatch_names_both_values(channel, net):
    drives, node = _drive(channel, net, Quirks(identity={1: 0x1234}))
    with drives:
        with pytest.raises(IdentityError) as info:
            configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "identity": (0x0000ABCD, None, None)}))
        msg = str(info.value)
        assert info.value.exit_code == 2
        assert "0x1018:1 (vendor) reads 0x00001234, can.identity expects 0x0000ABCD" in msg, msg
        notes = {}
        configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "identity": (0x1234, None, None)}), notes=notes)
        assert notes["identity"]["vendor"] == 0x1234 and notes["identity"]["device_type"] & 0xFFFF == 402


def test_identity_checked_against_the_eds_without_a_task_identity(channel, net):
    eds_product = 0x402  # woodctl/sim/drive.eds [1018sub2] DefaultValue
    from woodctl.sim.node import EDS_PATH
    drives, node = _drive(channel, net, Quirks(identity={2: 0x999}), eds=EDS_PATH)
    want = f"0x1018:2 \\(product\\) reads 0x00000999, the EDS expects 0x{eds_product:08X}"
    with drives, pytest.raises(IdentityError, match=want):
        configure_drive(node, SETTINGS)


def test_drive_in_fault_before_enable_refused_or_reset(channel, net):
    drives, node = _drive(channel, net, Quirks(boot_fault=0x5000))
    with drives:
        deadline = time.monotonic() + 1
        while drives[2].state is not State.FAULT and time.monotonic() < deadline:
            time.sleep(0.01)
        with pytest.raises(BusError, match=r"node 2: in FAULT before enabling .*0x603F = 0x5000.*fault_reset"):
            configure_drive(node, SETTINGS)
        notes = {}
        configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "fault_reset": True}), notes=notes)
        assert "reset at bring-up" in notes["fault_reset"] and drives[2].state is State.SWITCH_ON_DISABLED


def test_consumer_heartbeat_restored_and_node_id_configurable(channel, net):
    drives, node = _drive(channel, net)
    with drives:
        old = (0x05 << 16) | 300
        drives[2].od_write(0x1016, 1, old)
        notes = {}
        configure_drive(node, DriveSettings(**{**SETTINGS.__dict__, "heartbeat_node": 0x70}), notes=notes)
        assert drives[2].od_read(0x1016, 1) == (0x70 << 16) | 150 and notes["consumer_1016"] == old
        out = restore_consumers([node], {2: notes["consumer_1016"]})
        assert drives[2].od_read(0x1016, 1) == old and "restored to 0x0005012C" in out[2]


def test_missing_1016_is_covered_not_refused(channel, net):
    drives, node = _drive(channel, net, Quirks(no_1016=True))
    with drives:
        notes = {}
        configure_drive(node, SETTINGS, notes=notes)  # the master's OD names 0x1016; the drive aborts 0x06020000
        assert any(a.startswith("0x1016: no drive-side heartbeat consumer") for a in notes["absent"])
        assert "consumer_1016" not in notes


def test_static_pdo_map_abort_reported_with_code_and_meaning(channel, net):
    drives, node = _drive(channel, net, Quirks(static_pdo=True), eds=FOREIGN)  # its RPDO1 is not the CSP layout
    with drives:
        with pytest.raises(BusError) as info:
            configure_drive(node, SETTINGS)
        msg = str(info.value)
        assert msg == "node 2: SDO RPDO1 map aborted: code 0x06010002 (Attempt to write a read only object)", msg


def test_factor_group_read_where_present_and_reported_not_checkable(channel, net):
    from woodctl.bus.drive.drywrites import default_value
    from woodctl.cia402.eds import load_eds

    od = load_eds(FOREIGN, 2)
    assert default_value(od, 0x608F, 1) is None  # the EDS gives the encoder increments no value ...
    drives, node = _drive(channel, net, eds=FOREIGN)
    with drives:
        notes = {}
        configure_drive(node, SETTINGS, notes=notes)
    fg = notes["factor_group"]
    # ... so the drive built from it cannot answer: the abort is reported, bring-up goes on
    assert list(fg["objects"]) == ["0x608F"] and fg["objects"]["0x608F"].startswith("abort 0x")
    assert fg["check"].startswith("not checkable against can.counts_per_unit")
    drives, node = _drive(channel, net, node=3)  # executor_od (no EDS): no factor group at all
    with drives:
        notes = {}
        configure_drive(node, SETTINGS, notes=notes)
    assert notes["factor_group"]["objects"] == {} and "has no factor group" in notes["factor_group"]["check"]


def test_no_sdo_in_nmt_stopped(channel, net):
    drives, node = _drive(channel, net)
    with drives:
        assert struct.unpack("<H", node.sdo.upload(0x6041, 0)[:2])[0] & c4.SW_SWITCH_ON_DISABLED
        net.send_message(0x000, bytes([0x02, 2]))  # NMT stop
        time.sleep(0.05)
        node.sdo.RESPONSE_TIMEOUT = 0.2
        with pytest.raises(canopen.SdoCommunicationError):
            node.sdo.upload(0x6041, 0)
        net.send_message(0x000, bytes([0x80, 2]))  # pre-operational: SDO again
        time.sleep(0.05)
        assert node.sdo.upload(0x6041, 0)


def test_slow_enable_and_no_bit10_quirks_on_the_axis(channel, net):
    drives, _node = _drive(channel, net, Quirks(slow_enable_s=0.3, no_bit10=True))
    with drives:
        d = drives[2]
        t0 = time.monotonic()   # a master reads the statusword first: the drive leaves NOT READY in its poll
        while d.state is not State.SWITCH_ON_DISABLED and time.monotonic() - t0 < 2:
            time.sleep(0.005)
        d.od_write(0x1006, 0, 0)  # no SYNC here: without it the drive's SYNC watchdog faults it 3 ms after enable
        d.od_write(0x6060, 0, 8)
        for cw in (0x06, 0x07, 0x0F):
            d.od_write(0x6040, 0, cw)
        t0 = time.monotonic()
        while d.state is not State.OPERATION_ENABLED and time.monotonic() - t0 < 2:
            time.sleep(0.005)
        assert 0.3 <= time.monotonic() - t0 < 1.0 and d.state is State.OPERATION_ENABLED, d.snapshot()
        d.od_write(0x6040, 0, 0x02)  # quick stop
        time.sleep(0.05)
        assert d.state is State.QUICK_STOP_ACTIVE and d.axis.halted
        assert not d.statusword & c4.SW_TARGET_REACHED  # reserved in CSP on such drives


# --------------------------------------------------------------------------- the loop: EMCY warnings, bit 10


def _lockstep(channel, injections, warnings=(), quirks=None):
    from test_loop import PLAN, Rig

    r = Rig(channel, PLAN, injections=injections)
    for n, q in (quirks or {}).items():
        apply_quirks(r.drives[n], q)
    r.logic.emcy_warnings = tuple(warnings)
    return r


def test_listed_warning_emcy_is_reported_and_nothing_stops(channel):
    from woodctl.sim.faults import parse_inject

    r = _lockstep(channel, [parse_inject("emcy:node=2:at=0.2:code=0xFF01:fault=0")], [(0xFF00, 0xFF00)])
    try:
        res = r.run()
    finally:
        r.close()
    assert res.exit_reason == "completed" and not res.faults, [f.line() for f in res.faults]
    rows = [e for e in res.emcy if e["code"] == 0xFF01]
    assert len(rows) == 1 and rows[0]["node"] == 2 and rows[0]["warning"] and not rows[0]["before_enable"]
    assert 0.0 < rows[0]["time_s"] <= res.cycles * r.cycle_s


def test_unlisted_emcy_without_fault_stops_and_bit10_absent_stop_ends_from_feedback(channel):
    from woodctl.sim.faults import parse_inject

    quirks = {1: Quirks(no_bit10=True), 2: Quirks(no_bit10=True)}
    r = _lockstep(channel, [parse_inject("emcy:node=2:at=0.2:code=0xFF01:fault=0")], [(0x3200, 0xFF00)], quirks)
    try:
        res = r.run()
    finally:
        r.close()
    assert res.exit_reason == "fault" and res.faults[0].kind == FaultKind.EMCY and res.faults[0].node == 2
    assert res.stop_kind == "quick" and res.emcy[0]["warning"] is False
    # CiA 402 leaves bit 10 reserved in QUICK STOP ACTIVE (CSP): standstill is judged from the positions
    assert res.stop_duration_s is not None and res.stop_duration_s < 0.5 < r.logic.timeouts.quick_stop_s
    assert all(s is State.SWITCH_ON_DISABLED for s in res.final_states), res.final_states


def test_listed_warning_code_with_drive_fault_is_still_a_fault(channel):
    from woodctl.sim.faults import parse_inject

    r = _lockstep(channel, [parse_inject("emcy:node=1:at=0.2:code=0xFF01")], [(0xFF00, 0xFF00)])
    try:
        res = r.run()
    finally:
        r.close()
    kinds = {f.kind for f in res.faults}
    assert res.exit_reason == "fault" and FaultKind.DRIVE_FAULT in kinds and FaultKind.EMCY not in kinds, kinds
