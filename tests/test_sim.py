"""Simulated CiA 402 drives (woodctl.sim) on python-can's virtual bus.

Two harnesses:

* threaded: ``start_drives`` with its notifier and watchdog threads, an
  "executor" bus on the same virtual channel, canopen ``RemoteNode`` for SDO;
  only generous functional timeouts.
* lock-step: ``threaded=False`` and a fake clock; the test delivers frames and
  SYNCs itself, so the timing references (1.5 x 0x1006, 0x1016, 0x6066, ramp
  times) are checked exactly, not against wall time.

References: CiA 301 (boot-up, heartbeat, EMCY layout, PDO objects), CiA 402
(state coding, 0x605A, CSP), closed-form second-order responses.
"""

from __future__ import annotations

import itertools
import math
import time

import can
import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from woodctl.cia402 import profile as c4
from woodctl.cia402.profile import State as S
from woodctl.errors import UsageError
from woodctl.sim.faults import parse_inject
from woodctl.sim.node import EDS_PATH
from woodctl.sim.rig import start_drives
from woodctl.sim.servo import ServoParams

_channel_ids = itertools.count()
NODES = [1, 2, 3, 4]


@pytest.fixture
def channel(request):
    return f"test-sim-{request.node.name}-{next(_channel_ids)}"


def frame(cob: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def drain(bus: can.BusABC, wait: float = 0.0) -> list[can.Message]:
    out, end = [], time.monotonic() + wait
    while True:
        m = bus.recv(max(0.0, end - time.monotonic()) if wait else 0.0)
        if m is None:
            return out
        out.append(m)


def wait_for(pred, timeout: float = 3.0, what: str = "condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.002)
    raise AssertionError(f"timed out waiting for {what}")


# --------------------------------------------------------------------------- closed forms


def step2(wn: float, zeta: float, t: float) -> float:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2) (underdamped or critical)."""
    if t <= 0:
        return 0.0
    if zeta < 1:
        wd = wn * math.sqrt(1 - zeta * zeta)
        return 1 - math.exp(-zeta * wn * t) * (math.cos(wd * t) + zeta / math.sqrt(1 - zeta * zeta) * math.sin(wd * t))
    return 1 - math.exp(-wn * t) * (1 + wn * t)


def quintic(d: float, tm: float, t: float) -> float:
    s = min(max(t / tm, 0.0), 1.0)
    return d * (10 * s**3 - 15 * s**4 + 6 * s**5)


# --------------------------------------------------------------------------- lock-step harness


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Lockstep:
    """Executor side of a lock-step test: SYNC, then one RPDO per drive, per cycle."""

    def __init__(self, channel: str, nodes=(1,), cycle_s=0.002, cpu=1e6, **opts):
        self.rx = can.Bus(interface="virtual", channel=channel)
        self.clock = Clock()
        self.T = cycle_s
        opts.setdefault("heartbeat_ms", 0)
        self.d = start_drives(
            {"interface": "virtual", "channel": channel},
            list(nodes),
            cycle_s,
            cpu,
            threaded=False,
            clock=self.clock,
            **opts,
        )
        self.nodes = list(nodes)
        self.frames: list[can.Message] = []

    def close(self):
        self.d.stop()
        self.rx.shutdown()

    def collect(self) -> list[can.Message]:
        new = drain(self.rx)
        self.frames += new
        return new

    def nmt_start(self):
        self.d.feed(frame(0x000, bytes([0x01, 0x00])))

    def cycle(self, cw=None, targets=None):
        """Advance the clock one cycle, SYNC, then RPDOs (applied at the next SYNC)."""
        self.clock.t += self.T
        self.d.sync()
        if cw is not None:
            for n in self.nodes:
                t = (
                    targets[n]
                    if isinstance(targets, dict)
                    else (targets if targets is not None else self.d[n].position_counts)
                )
                self.d.feed(frame(c4.rpdo1_cob_id(n), c4.pack_rpdo(cw, int(t))))
        return self.collect()

    def enable(self):
        self.nmt_start()
        for n in self.nodes:
            self.d[n].od_write(0x6060, 0, c4.MODE_CSP)
        for cw in (0x06, 0x07, 0x0F):
            self.cycle(cw)
        self.cycle(0x0F)
        assert all(self.d[n].state is S.OPERATION_ENABLED for n in self.nodes)

    def emcy(self, node):
        return [bytes(m.data) for m in self.frames if m.arbitration_id == c4.emcy_cob_id(node)]


@pytest.fixture
def lockstep(channel):
    made = []

    def make(**kw):
        ls = Lockstep(f"{channel}-{len(made)}", **kw)
        made.append(ls)
        return ls

    yield make
    for ls in made:
        ls.close()


def emcy_code(data: bytes) -> tuple[int, int]:
    """(error code, error register) of an EMCY payload (CiA 301: u16 LE code, u8 register, 5 bytes)."""
    assert len(data) == 8
    return data[0] | data[1] << 8, data[2]


# --------------------------------------------------------------------------- threaded harness


@pytest.fixture
def bench(channel):
    """Executor bus + canopen network (for SDO) + 4 threaded drives."""
    ex = can.Bus(interface="virtual", channel=channel)
    raw: list[can.Message] = []

    class Rec(can.Listener):
        def on_message_received(self, msg):
            raw.append(msg)

    net = canopen.Network(ex)
    net.listeners.append(Rec())
    net.connect()
    drives = start_drives(
        {"interface": "virtual", "channel": channel}, NODES, 0.002, 1e6, [0.8, 1.2, 3.141, 0.0], heartbeat_ms=20
    )
    remotes = {n: net.add_node(n, EDS_PATH) for n in NODES}
    yield drives, net, remotes, raw, ex
    drives.stop()
    net.disconnect()


def test_boot_sends_bootup_frames_and_enters_pre_operational(bench):
    drives, _net, _remotes, raw, _ex = bench
    for n in NODES:
        wait_for(
            lambda n=n: (
                any(m.arbitration_id == 0x700 + n and bytes(m.data) == b"\x00" for m in raw)
                or drives[n].nmt_state == "PRE-OPERATIONAL"
            ),
            what=f"boot of {n}",
        )
        assert drives[n].nmt_state == "PRE-OPERATIONAL"
        assert drives[n].state is S.SWITCH_ON_DISABLED
        # heartbeat (0x1017 = 20 ms) reports PRE-OPERATIONAL (0x7F)
        wait_for(
            lambda n=n: any(m.arbitration_id == 0x700 + n and bytes(m.data) == b"\x7f" for m in raw),
            what=f"heartbeat of {n}",
        )


def test_bootup_frame_is_the_first_frame(channel):
    ex = can.Bus(interface="virtual", channel=channel)
    try:
        with start_drives({"interface": "virtual", "channel": channel}, [5, 6], 0.002, 1e6, heartbeat_ms=0):
            got = drain(ex, 0.05)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x705, b"\x00"), (0x706, b"\x00")]
    finally:
        ex.shutdown()


def test_sdo_reads_and_writes(bench):
    drives, _net, remotes, _raw, _ex = bench
    r = remotes[3]
    assert r.sdo[0x1000].raw == 0x00020192  # CiA 402 servo drive
    assert r.sdo[0x1018][2].raw == 0x402
    assert r.sdo[0x1018][4].raw == 0x57D00003
    assert r.sdo[0x6502].raw & 0x80  # CSP supported
    assert r.sdo[0x1005].raw == 0x80
    assert r.sdo[0x1006].raw == 2000  # stored cycle, µs
    assert (r.sdo[0x60C2][1].raw, r.sdo[0x60C2][2].raw) == (2, -3)
    assert r.sdo[0x1017].raw == 20
    assert r.sdo[0x6064].raw == round(3.141 * 1e6)  # initial position in counts
    assert c4.decode_statusword(r.sdo[0x6041].raw) is S.SWITCH_ON_DISABLED
    assert r.sdo[0x6061].raw == 0
    r.sdo[0x6060].raw = 8
    assert r.sdo[0x6061].raw == 8
    with pytest.raises(SdoAbortedError):
        r.sdo[0x6060].raw = 1  # profile position: not supported
    r.sdo[0x1006].raw = 1000
    r.sdo[0x60C2][1].raw = 1
    assert drives[3].cycle_s == pytest.approx(0.001)
    r.sdo[0x6065].raw = 1234
    assert r.sdo[0x6065].raw == 1234
    r.sdo[0x1016][1].raw = (0x7F << 16) | 150
    assert r.sdo[0x1016][1].raw == 0x007F0096
    with pytest.raises(SdoAbortedError):
        r.sdo[0x1005].raw = 0x40000080  # the drive is no SYNC producer
    assert r.sdo[0x1001].raw == 0


def test_pdo_maps_read_back_and_save(bench):
    _drives, _net, remotes, _raw, _ex = bench
    for n in NODES:
        r = remotes[n]
        r.tpdo.read()
        r.rpdo.read()
        t, rx = r.tpdo[1], r.rpdo[1]
        assert [(v.index, v.subindex, v.length) for v in t.map] == [(0x6041, 0, 16), (0x6064, 0, 32)]
        assert [(v.index, v.subindex, v.length) for v in rx.map] == [(0x6040, 0, 16), (0x607A, 0, 32)]
        assert (t.cob_id, t.trans_type, t.enabled) == (0x180 + n, 1, True)
        assert (rx.cob_id, rx.trans_type, rx.enabled) == (0x200 + n, 1, True)
    remotes[1].tpdo[1].save()  # same layout written back: accepted
    remotes[1].rpdo[1].save()
    with pytest.raises(SdoAbortedError):
        remotes[1].sdo[0x1A00][2].raw = 0x606C0020  # other objects: refused (fixed map)
    with pytest.raises(SdoAbortedError):
        remotes[1].sdo[0x1800][2].raw = 254  # TPDO is synchronous (type 1) only


def test_nmt_gating_and_one_tpdo_per_sync(bench):
    drives, net, _remotes, raw, ex = bench
    wait_for(lambda: all(d.nmt_state == "PRE-OPERATIONAL" for d in drives), what="boot")
    raw.clear()
    for _ in range(5):
        ex.send(frame(0x80))
        time.sleep(0.003)
    time.sleep(0.05)
    assert not [m for m in raw if 0x181 <= m.arbitration_id <= 0x184]  # PRE-OPERATIONAL: no TPDO
    net.nmt.send_command(0x01)
    wait_for(lambda: all(d.nmt_state == "OPERATIONAL" for d in drives), what="NMT start")
    raw.clear()
    n_sync = 10
    for _ in range(n_sync):
        ex.send(frame(0x80))
        time.sleep(0.003)
    wait_for(lambda: sum(1 for m in raw if 0x181 <= m.arbitration_id <= 0x184) >= 4 * n_sync, what="TPDOs")
    time.sleep(0.05)
    counts = {n: sum(1 for m in raw if m.arbitration_id == 0x180 + n) for n in NODES}
    assert counts == dict.fromkeys(NODES, n_sync)
    sw, pos = c4.unpack_tpdo(next(m.data for m in raw if m.arbitration_id == 0x182))
    assert c4.decode_statusword(sw) is S.SWITCH_ON_DISABLED and pos == 1_200_000
    net.nmt.send_command(0x02)  # STOPPED: no TPDO either
    wait_for(lambda: all(d.nmt_state == "STOPPED" for d in drives), what="NMT stop")
    raw.clear()
    ex.send(frame(0x80))
    time.sleep(0.05)
    assert not [m for m in raw if 0x181 <= m.arbitration_id <= 0x184]


def test_state_machine_to_operation_enabled_over_the_bus(bench):
    drives, net, remotes, raw, ex = bench
    wait_for(lambda: all(d.nmt_state == "PRE-OPERATIONAL" for d in drives), what="boot")
    for r in remotes.values():
        r.sdo[0x6060].raw = 8
        r.sdo[0x1006].raw = 0  # SYNC watchdog off: this loop is paced by a loaded test machine
    net.nmt.send_command(0x01)
    wait_for(lambda: all(d.nmt_state == "OPERATIONAL" for d in drives), what="NMT start")
    start = {n: drives[n].position_counts for n in NODES}
    seen: dict[int, list[S]] = {n: [] for n in NODES}
    for _k, cw in enumerate([0x06, 0x06, 0x07, 0x07, 0x0F, 0x0F, 0x0F, 0x0F]):
        raw.clear()
        ex.send(frame(0x80))
        for n in NODES:
            ex.send(frame(0x200 + n, c4.pack_rpdo(cw, start[n])))
        wait_for(lambda: sum(1 for m in list(raw) if 0x181 <= m.arbitration_id <= 0x184) >= 4, what="TPDOs")
        for m in list(raw):
            if 0x181 <= m.arbitration_id <= 0x184:
                seen[m.arbitration_id - 0x180].append(c4.decode_statusword(c4.unpack_tpdo(m.data)[0]))
        time.sleep(0.002)
    for n in NODES:
        states = [s for i, s in enumerate(seen[n]) if i == 0 or s is not seen[n][i - 1]]
        assert states == [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED]
        assert drives[n].state is S.OPERATION_ENABLED
        sw = remotes[n].sdo[0x6041].raw
        assert sw & 0x6F == 0x27 and sw & (1 << 12)  # operation enabled, CSP: following the target


def test_nmt_reset_communication_and_node(bench):
    drives, _net, remotes, raw, _ex = bench
    wait_for(lambda: all(d.nmt_state == "PRE-OPERATIONAL" for d in drives), what="boot")
    r = remotes[2]
    r.sdo[0x1006].raw = 1000
    r.sdo[0x6060].raw = 8
    raw.clear()
    r.nmt.send_command(0x82)  # reset communication
    wait_for(lambda: any(m.arbitration_id == 0x702 and bytes(m.data) == b"\x00" for m in raw), what="boot-up")
    wait_for(lambda: drives[2].nmt_state == "PRE-OPERATIONAL", what="pre-operational")
    assert r.sdo[0x1006].raw == 2000  # communication area restored
    assert r.sdo[0x6061].raw == 8  # application area kept
    raw.clear()
    r.nmt.send_command(0x81)  # reset node
    wait_for(lambda: any(m.arbitration_id == 0x702 and bytes(m.data) == b"\x00" for m in raw), what="boot-up")
    assert r.sdo[0x6061].raw == 0
    assert drives[2].state is S.SWITCH_ON_DISABLED
    assert drives[1].nmt_state == "PRE-OPERATIONAL"  # the others untouched


def test_sync_timeout_threaded(bench):
    drives, net, remotes, raw, ex = bench
    wait_for(lambda: all(d.nmt_state == "PRE-OPERATIONAL" for d in drives), what="boot")
    remotes[1].sdo[0x6060].raw = 8
    net.nmt.send_command(0x01)
    wait_for(lambda: drives[1].nmt_state == "OPERATIONAL", what="NMT start")
    for cw in (0x06, 0x07, 0x0F, 0x0F):
        ex.send(frame(0x80))
        ex.send(frame(0x201, c4.pack_rpdo(cw, drives[1].position_counts)))
        time.sleep(0.002)
    wait_for(lambda: drives[1].oe_since is not None, what="enabled")  # (it may have tripped already)
    # SYNC stops: the watchdog thread trips after 1.5 x 0x1006
    wait_for(lambda: drives[1].state is S.FAULT, what="fault on SYNC timeout")
    wait_for(lambda: any(m.arbitration_id == 0x81 for m in raw), what="EMCY")
    code, reg = emcy_code(next(bytes(m.data) for m in raw if m.arbitration_id == 0x81))
    assert code == 0x8700 and reg & 0x11 == 0x11
    assert remotes[1].sdo[0x603F].raw == 0x8700
    assert remotes[1].sdo[0x1001].raw & 0x11 == 0x11
    # fault reset over SDO (rising edge of bit 7)
    remotes[1].sdo[0x6040].raw = 0x00
    remotes[1].sdo[0x6040].raw = 0x80
    assert drives[1].state is S.SWITCH_ON_DISABLED
    wait_for(
        lambda: [m for m in raw if m.arbitration_id == 0x81 and bytes(m.data[:2]) == b"\x00\x00"],
        what="EMCY error reset",
    )
    assert remotes[1].sdo[0x1001].raw == 0


# --------------------------------------------------------------------------- servo model


@pytest.mark.parametrize("k_ff", [0.0, 1.0])
@pytest.mark.parametrize("cycle_s", [0.001, 0.002])
def test_step_response_matches_closed_form(lockstep, k_ff, cycle_s):
    params = ServoParams(wn=2 * math.pi * 40, zeta=0.9, k_ff=k_ff)
    ls = lockstep(cycle_s=cycle_s, servo=params, initial_positions=0.25)
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x6065, 0, 0xFFFFFFFF)  # following-error monitoring off
    p0 = drive.model.position
    assert p0 == 250_000
    step = 100_000.0
    ls.cycle(0x0F, p0 + step)  # RPDO: new target ...
    ls.cycle(0x0F, p0 + step)  # ... applied at this SYNC
    T, wn, z = cycle_s, params.wn, params.zeta
    worst = 0.0
    for m in range(1, 120):
        ls.cycle(0x0F, p0 + step)
        t = m * T
        expect = step * step2(wn, z, t) + k_ff * (step / T) * (2 * z / wn) * (step2(wn, z, t) - step2(wn, z, t - T))
        worst = max(worst, abs(drive.model.position - p0 - expect))
        assert abs(drive.position_counts - round(p0 + expect)) <= 1
    assert worst < 1e-6 * step


@pytest.mark.parametrize("cycle_s", [0.001, 0.002])
def test_tracks_a_sampled_plan_within_limits(lockstep, cycle_s):
    """Rest-to-rest quintic: final error, sampled velocity and acceleration against the plan's exact peaks."""
    d_move, tm = 0.5, 2.0
    v_max, a_max = 1.875 * d_move / tm, 10 / math.sqrt(3) * d_move / tm**2
    cpu = 1e6
    ls = lockstep(cycle_s=cycle_s, cpu=cpu, initial_positions=0.1)
    ls.enable()
    drive = ls.d[1]
    q0 = 0.1
    n_plan = round(tm / cycle_s)
    xs = []
    for k in range(n_plan + int(0.2 / cycle_s)):
        target = (q0 + quintic(d_move, tm, k * cycle_s)) * cpu
        ls.cycle(0x0F, round(target))
        xs.append(drive.model.position / cpu)
    assert drive.state is S.OPERATION_ENABLED
    assert abs(xs[-1] - (q0 + d_move)) <= 1e-5
    assert abs(drive.position_counts / cpu - (q0 + d_move)) <= 1e-5
    # estimates over a 20 ms stencil: the targets are whole counts, and a one-cycle
    # second difference of a response to 1-count steps is quantisation noise
    # (1 count / T^2 = 1 m/s^2 at 1 ms), not motion; the executor filters likewise
    h = round(0.02 / cycle_s)
    v = [(xs[i + h] - xs[i - h]) / (2 * h * cycle_s) for i in range(h, len(xs) - h)]
    a = [(xs[i + h] - 2 * xs[i] + xs[i - h]) / (h * cycle_s) ** 2 for i in range(h, len(xs) - h)]
    assert max(map(abs, v)) <= 1.02 * v_max
    assert max(map(abs, a)) <= 1.05 * a_max


# --------------------------------------------------------------------------- watchdogs (lock-step)


def test_sync_timeout_is_one_and_a_half_cycles(lockstep):
    ls = lockstep(cycle_s=0.002)
    ls.enable()
    drive = ls.d[1]
    assert drive.od_read(0x1006) == 2000
    t_last = ls.clock.t
    ls.clock.t = t_last + 1.4 * 0.002
    ls.d.poll()
    assert drive.state is S.OPERATION_ENABLED and not ls.emcy(1)
    ls.clock.t = t_last + 1.6 * 0.002
    ls.d.poll()
    ls.collect()
    assert drive.state in (S.FAULT_REACTION_ACTIVE, S.FAULT)
    ls.clock.t += 0.001
    ls.d.poll()
    assert drive.state is S.FAULT
    ((code, reg),) = [emcy_code(e) for e in ls.emcy(1)]
    assert code == 0x8700 and reg == 0x11  # generic + communication
    assert drive.od_read(0x603F) == 0x8700
    sw = drive.od_read(0x6041)
    assert sw & 0x4F == 0x08  # fault bit, state FAULT


def test_heartbeat_consumer_timeout(lockstep):
    ls = lockstep(cycle_s=0.002)
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x1016, 1, (0x7F << 16) | 100)  # watch the executor, 100 ms
    for _ in range(100):  # 0.2 s > 100 ms without a heartbeat ...
        ls.cycle(0x0F)
        ls.d.poll()
    assert drive.state is S.OPERATION_ENABLED  # ... but not armed before the first one
    for _ in range(5):
        ls.d.feed(frame(0x77F, b"\x05"))
        for _ in range(25):  # 50 ms of cycles between heartbeats
            ls.cycle(0x0F)
            ls.d.poll()
    assert drive.state is S.OPERATION_ENABLED
    last = ls.clock.t - 0.05  # the last heartbeat came 25 cycles ago
    while ls.clock.t < last + 0.1 - 1e-9:  # SYNCs keep coming; only the heartbeat is lost
        assert drive.state is S.OPERATION_ENABLED
        ls.cycle(0x0F)
        ls.d.poll()
    ls.cycle(0x0F)
    ls.d.poll()
    ls.cycle(0x0F)
    assert drive.state is S.FAULT
    ((code, reg),) = [emcy_code(e) for e in ls.emcy(1)]
    assert code == 0x8130 and reg == 0x11
    sw, _ = c4.unpack_tpdo(ls.frames[-1].data)
    assert c4.decode_statusword(sw) is S.FAULT and sw & 0x08


def test_heartbeat_loss_when_not_powered_is_an_error_not_a_fault(lockstep):
    ls = lockstep(cycle_s=0.002)
    ls.nmt_start()
    drive = ls.d[1]
    drive.od_write(0x1016, 1, (0x7F << 16) | 100)
    ls.d.feed(frame(0x77F, b"\x05"))
    ls.clock.t += 0.101
    ls.d.poll()
    ls.collect()
    assert drive.state is S.SWITCH_ON_DISABLED
    assert [emcy_code(e) for e in ls.emcy(1)] == [(0x8130, 0x11)]
    assert drive.od_read(0x6041) & 0x80  # warning bit
    ls.d.feed(frame(0x77F, b"\x05"))  # the executor is back: error reset
    ls.collect()
    assert [emcy_code(e) for e in ls.emcy(1)] == [(0x8130, 0x11), (0x0000, 0x00)]
    assert drive.od_read(0x1001) == 0


def test_heartbeat_loss_with_abort_option_quick_stop(lockstep):
    ls = lockstep(cycle_s=0.002)
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x6007, 0, 3)  # abort connection option: quick stop
    drive.od_write(0x1016, 1, (0x7F << 16) | 50)
    ls.d.feed(frame(0x77F, b"\x05"))
    for _ in range(30):
        ls.cycle(0x0F)
        ls.d.poll()
        if drive.emcy:
            break
    assert [e.code for e in drive.emcy] == [0x8130]
    assert drive.state is S.QUICK_STOP_ACTIVE  # quick stop, not a fault


def test_following_error_window_and_time_out(lockstep):
    params = ServoParams(k_ff=0.0)
    ls = lockstep(cycle_s=0.002, servo=params, quick_stop_decel=1000.0)
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x6065, 0, 1000)  # counts
    drive.od_write(0x6066, 0, 10)  # ms
    p0 = drive.model.position
    step = 100_000
    ls.cycle(0x0F, p0 + step)
    ls.cycle(0x0F, p0 + step)  # target applied here
    # closed form: error m cycles later is step * (1 - y(mT)); the fault comes at the
    # first m with the error outside the window for more than 10 ms (m * 2 ms > 10 ms)
    errors = [step * (1 - step2(params.wn, params.zeta, m * 0.002)) for m in range(1, 8)]
    assert all(e > 1000 for e in errors)
    for m in range(1, 6):
        ls.cycle(0x0F, p0 + step)
        assert drive.state is S.OPERATION_ENABLED, m
        sw, _ = c4.unpack_tpdo(ls.frames[-1].data)
        assert sw & (1 << 13)  # CSP following-error bit
    ls.cycle(0x0F, p0 + step)  # m = 6: 12 ms > 10 ms
    assert drive.state in (S.FAULT_REACTION_ACTIVE, S.FAULT)
    ((code, reg),) = [emcy_code(e) for e in ls.emcy(1)]
    assert code == 0x8611 and reg & 0x21 == 0x21  # generic + device profile
    for _ in range(200):
        ls.cycle(0x0F, p0 + step)
        if drive.state is S.FAULT:
            break
    assert drive.state is S.FAULT
    assert abs(drive.velocity) == 0.0


@pytest.mark.parametrize("option", [6, 2])
def test_quick_stop_ramps_to_standstill(lockstep, option):
    decel = 4.0  # m/s^2
    ls = lockstep(cycle_s=0.002, quick_stop_decel=decel)
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x605A, 0, option)
    assert drive.od_read(0x6085) == round(decel * 1e6)
    p0, v = drive.model.position, 0.2e6  # counts, counts/s (0.2 m/s)
    k = 0
    for k in range(1, 200):
        ls.cycle(0x0F, p0 + v * k * 0.002)
    assert abs(drive.velocity - 0.2) < 0.01
    ls.cycle(0x02, p0 + v * (k + 1) * 0.002)  # quick stop
    ls.cycle(0x02)  # applied at this SYNC: ramp starts
    assert drive.state is S.QUICK_STOP_ACTIVE
    t0 = ls.clock.t
    ramp = drive.axis.ramp
    assert ramp is not None
    _, pr, vr, _, _ = ramp
    p_stop = pr + vr * vr / (2 * decel * 1e6)  # closed form: v0^2 / (2 d)
    t_stop = vr / (decel * 1e6)
    sw_seen = []
    while ls.clock.t < t0 + t_stop + 0.01:
        ls.cycle(0x02)
        sw_seen.append(c4.unpack_tpdo(ls.frames[-1].data))
        tau = ls.clock.t - t0
        if tau < t_stop:
            assert drive.model.velocity == pytest.approx(vr - decel * 1e6 * tau, abs=1e-6)
    assert drive.velocity == 0.0
    assert abs(drive.position_counts - p_stop) <= 0.5 + 1e-9
    sw, _pos = sw_seen[-1]
    if option == 6:  # stay in QUICK_STOP_ACTIVE, halted (bit 10)
        assert drive.state is S.QUICK_STOP_ACTIVE
        assert sw & 0x6F == 0x07 and sw & (1 << 10)
        ls.cycle(0x00)  # disable voltage (transition 12)
        ls.cycle(0x00)
    assert drive.state is S.SWITCH_ON_DISABLED
    assert c4.decode_statusword(c4.unpack_tpdo(ls.frames[-1].data)[0]) is S.SWITCH_ON_DISABLED


# --------------------------------------------------------------------------- fault injection


@pytest.mark.parametrize("extra, code, register", [("", 0x1000, 0x01), (":code=0x4310", 0x4310, 0x09)])
def test_inject_emcy(lockstep, extra, code, register):
    ls = lockstep(cycle_s=0.002, faults=[parse_inject("emcy:node=1:at=0.01" + extra)])
    ls.enable()
    drive = ls.d[1]
    base = drive.axis.fault_syncs
    for i in range(1, 10):
        ls.cycle(0x0F)
        if (base + i) * 0.002 < 0.01 - 1e-12:
            assert not ls.emcy(1)
    assert [emcy_code(e) for e in ls.emcy(1)] == [(code, register)]
    assert drive.od_read(0x603F) == code and drive.od_read(0x1001) == register
    assert drive.state is S.FAULT
    assert [f.kind for _, f in drive.injected] == ["emcy"]


def test_inject_stall_trips_following_error(lockstep):
    ls = lockstep(cycle_s=0.002, faults=[parse_inject("stall:node=1:at=0.02")])
    ls.enable()
    drive = ls.d[1]
    drive.od_write(0x6065, 0, 1000)
    p0 = drive.model.position
    frozen = None
    for k in range(1, 60):
        ls.cycle(0x0F, p0 + 0.1e6 * k * 0.002)  # 0.1 m/s
        if drive.injected and frozen is None:
            frozen = drive.model.position
        if frozen is not None and drive.state is S.OPERATION_ENABLED:
            assert drive.model.position == frozen  # the axis does not move any more
    assert frozen is not None
    assert drive.state is S.FAULT
    assert [emcy_code(e)[0] for e in ls.emcy(1)] == [0x8611]


def test_inject_tpdo_drop(lockstep):
    ls = lockstep(nodes=(1, 2), cycle_s=0.002, faults=[parse_inject("tpdo-drop:node=2:at=0.01:k=5")])
    ls.enable()
    ls.frames.clear()
    per_cycle = []
    for _ in range(20):
        new = ls.cycle(0x0F)
        per_cycle.append(sorted(m.arbitration_id for m in new if m.arbitration_id in (0x181, 0x182)))
    missing = [i for i, ids in enumerate(per_cycle) if ids == [0x181]]
    assert len(missing) == 5
    assert missing == list(range(missing[0], missing[0] + 5))  # the 5 TPDOs after "at"
    assert all(ids == [0x181, 0x182] for i, ids in enumerate(per_cycle) if i not in missing)
    assert ls.d[2].state is S.OPERATION_ENABLED


def test_inject_sync_loss(lockstep):
    ls = lockstep(nodes=(1, 2), cycle_s=0.002, faults=[parse_inject("sync-loss:node=2:at=0.01")])
    ls.enable()
    d2 = ls.d[2]
    for _ in range(5):
        ls.cycle(0x0F)
        ls.d.poll()
    assert d2.injected
    syncs = d2.syncs
    for _ in range(5):
        ls.cycle(0x0F)
        ls.d.poll()
    assert d2.syncs == syncs  # it sees no SYNC any more
    assert d2.state is S.FAULT
    assert [emcy_code(e)[0] for e in ls.emcy(2)] == [0x8700]
    assert ls.d[1].state is S.OPERATION_ENABLED  # the other drive is fine


def test_inject_heartbeat_loss_threaded(channel):
    ex = can.Bus(interface="virtual", channel=channel)
    faults = [parse_inject("heartbeat-loss:node=3:at=0.02"), parse_inject("sigint:at=0.5")]
    try:
        with start_drives(
            {"interface": "virtual", "channel": channel}, [3, 4], 0.002, 1e6, heartbeat_ms=10, faults=faults
        ) as drives:
            ex.send(frame(0x000, bytes([0x01, 0x00])))
            wait_for(lambda: all(d.nmt_state == "OPERATIONAL" for d in drives), what="NMT start")
            for d in drives:
                d.od_write(0x6060, 0, 8)
                d.od_write(0x1006, 0, 0)  # SYNC watchdog off (loop paced by a loaded machine)
            got: list[can.Message] = []
            for k in range(150):
                ex.send(frame(0x80))
                cw = (0x06, 0x07, 0x0F)[min(k, 2)]
                for n in (3, 4):
                    ex.send(frame(0x200 + n, c4.pack_rpdo(cw, drives[n].position_counts)))
                time.sleep(0.002)
                got += drain(ex)
                if drives[3].injected:
                    break
            assert drives[3].injected, "heartbeat-loss never injected"
            time.sleep(0.03)
            drain(ex)
            got = drain(ex, 0.15)
            hb = {n: sum(1 for m in got if m.arbitration_id == 0x700 + n) for n in (3, 4)}
            assert hb[3] == 0 and hb[4] >= 5
            assert drives[3].state is S.OPERATION_ENABLED  # everything else keeps working
    finally:
        ex.shutdown()


def test_fault_for_unknown_node_is_refused(channel):
    with pytest.raises(UsageError, match="--inject"):
        start_drives(
            {"interface": "virtual", "channel": channel}, [1, 2], 0.002, 1e6, faults=[parse_inject("stall:node=7:at=1")]
        )


# --------------------------------------------------------------------------- python -m woodctl.sim


def test_cli_ready_line_and_sigterm():
    import os
    import signal
    import subprocess
    import sys

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "woodctl.sim",
            "--interface",
            "virtual",
            "--channel",
            "cli",
            "--nodes",
            "1-2",
            "--cycle-ms",
            "1",
            "--initial",
            "0.5,-1",
            "--heartbeat-ms",
            "0",
            "--inject",
            "stall:node=2:at=1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        line = proc.stdout.readline()
        assert line == "ready nodes=1,2 interface=virtual channel=cli cycle_ms=1\n"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert out == ""
    assert "1:SWITCH_ON_DISABLED 2:SWITCH_ON_DISABLED" in err


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--nodes", "4-1"], "--nodes"),
        (["--nodes", "1,1"], "--nodes"),
        (["--initial", "1,2,3"], "--initial"),
        (["--counts-per-unit", "0"], "--counts-per-unit"),
        (["--inject", "stall:node=9:at=1"], "--inject"),
        (["--inject", "stall"], "--inject"),
        (["--cycle-ms", "0"], "--cycle-ms"),
        (["--bogus"], "--bogus"),
    ],
)
def test_cli_bad_flags_exit_2(argv, flag, capsys):
    from woodctl.sim.__main__ import main

    assert main(["--interface", "virtual", "--channel", "cli-bad"] + argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err and "Traceback" not in err


def test_cli_nodes_syntax():
    from woodctl.sim.__main__ import parse_nodes

    assert parse_nodes("1-4") == [1, 2, 3, 4]
    assert parse_nodes("1,3,5") == [1, 3, 5]
    assert parse_nodes("1-2,7") == [1, 2, 7]
