"""HIL: homing (CiA 402 mode 6) and the limits inside the drives, on localcan (one vcan0 run each of a homing
and a limit trip when the interface exists).

Simulated drives in their own process (``python -m woodctl.sim``) with home and limit switches, index marks and
a random power-on offset of the encoder (seeded); ``woodctl home`` and ``woodctl stream`` run in this process
through ``woodctl.cli.main``.  References: the home offsets of the task (in counts, computed here), the frame
log (SDO writes, RPDO controlwords), the exit codes and the one-line messages of docs/design.md.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import struct
import time
from pathlib import Path

import pytest
from _hil import HAS_VCAN, SHORT_TASK, SHORT_TIMES, SIM_READY_TIMEOUT_S, cycle_s, read_log

from woodctl.cli import main

CPU = (1e6, 1e6, 166886.05360752725, 166886.05360752725)
#: switch positions of the simulated axes (m, m, rad, rad): home switch edges, limit switches, index period
HOME = "0.5,0.75,0.5,0.5"
LIMITS = "-0.01:1.01,-0.01:1.51,-3.2:3.2,-3.2:3.2"
INDEX = "0.005,0.005,0.1,0.1"
#: the cycle (2 ms; WOODCTL_CYCLE_MS in the emulated VM)
CYCLE = cycle_s(2.0)
#: functional tests on a shared machine: ride through host freezes up to 1 s (the drives: 600 cycles without SYNC)
RIDE = ["--ride-through-ms", "1000", "--cycle-ms", f"{CYCLE * 1e3:g}"]
vcan = pytest.param("socketcan", marks=[pytest.mark.socketcan, pytest.mark.skipif(not HAS_VCAN, reason="no vcan0")])


def _joint(name: str, method: int, offset: float, speed: float = 0.3, zero: float = 0.05, timeout: float = 30.0) -> str:
    return (
        f"[can.homing.{name}]\nmethod = {method}\nspeed_switch = {speed}\nspeed_zero = {zero}\n"
        f"acceleration = 2.0\noffset = {offset!r}\ntimeout_s = {timeout}\n"
    )


def _task(tmp: Path, joints: str, order: str | None = None, head: str | None = None) -> Path:
    p = tmp / "task.toml"
    text = head if head is not None else SHORT_TASK.read_text()
    text += "\n[can.homing]\n" + (f"order = {order}\n" if order else "") + joints
    p.write_text(text)
    return p


class Drives:
    """``python -m woodctl.sim`` for the short task's four axes with switches (a context manager)."""

    def __init__(self, bus: str, initial: str, *extra: str, seed: int = 1, switches: bool = True):
        from woodctl.sim.rtthreads import DRIVES_RT_PRIORITY
        from woodctl.sim.rig import DrivesProcess

        self.interface = "localcan" if bus == "localcan" else "socketcan"
        self.channel = f"home-{os.getpid()}-{time.time_ns()}" if bus == "localcan" else "vcan0"
        args = ["--power-on-seed", str(seed)]
        if switches:
            args += ["--home-switch", HOME, f"--limit-switches={LIMITS}", "--index-period", INDEX]
        args += extra  # later flags win
        init = [float(x) for x in initial.split(",")]
        self.proc = DrivesProcess(self.interface, self.channel, (1, 2, 3, 4), CYCLE, list(CPU), init,
                                  heartbeat_ms=50, sync_timeout_factor=600.0, ready_timeout_s=SIM_READY_TIMEOUT_S,
                                  rt_priority=DRIVES_RT_PRIORITY, extra_args=args)

    def bus(self) -> list[str]:
        return ["--interface", self.interface, "--channel", self.channel]

    def __enter__(self) -> Drives:
        self.proc.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.proc.__exit__(*exc)


def _home(d: Drives, task: Path, tmp: Path, capsys) -> tuple[int, dict, str, str]:
    code = main(["home", str(task), *d.bus(), "--log", str(tmp / "h.blf"), "--report", str(tmp / "h.json"), *RIDE])
    cap = capsys.readouterr()
    report = json.loads((tmp / "h.json").read_text()) if (tmp / "h.json").exists() else {}
    return code, report, cap.out, cap.err


def _rpdo_cws(frames) -> list[tuple[float, int, int]]:
    """(time, node, controlword) of every RPDO1 the executor sent."""
    return [(f.timestamp, f.arbitration_id - 0x200, struct.unpack_from("<H", f.data)[0]) for f in frames
            if not f.is_rx and 0x201 <= f.arbitration_id <= 0x27F and len(f.data) >= 2]


def _sdo_writes(frames, index: int) -> list[tuple[int, bytes]]:
    """(node, data) of every expedited SDO download to ``index`` the executor sent."""
    out = []
    for f in frames:
        if (
            not f.is_rx
            and 0x601 <= f.arbitration_id <= 0x67F
            and f.data[0] & 0xE0 == 0x20
            and struct.unpack_from("<H", f.data, 1)[0] == index
        ):
            out.append((f.arbitration_id - 0x600, bytes(f.data[4:8])))
    return out


#: (methods of X, Z, A, B, home switches active below their edge, initial positions near what each method seeks)
METHOD_SETS = [
    ((1, 2, 19, 20), False, "0.03,1.45,0.7,0.3"),
    ((17, 18, 21, 22), True, "0.02,1.47,0.3,0.7"),
    ((35, 37, 3, 4), False, "0.4,0.9,0.6,0.45"),
]


@pytest.mark.parametrize(
    "bus, methods, below, initial",
    [pytest.param("localcan", *m, id="-".join(map(str, m[0]))) for m in METHOD_SETS]
    + [pytest.param("socketcan", *METHOD_SETS[0], marks=vcan.marks, id="vcan-1-2-19-20")],
)
def test_home_every_method_from_random_power_on_positions(bus, methods, below, initial, tmp_path, capsys):
    rng = random.Random(sum(methods))
    offsets = [round(rng.uniform(0.1, 0.9), 6), round(rng.uniform(0.1, 1.4), 6), round(rng.uniform(-3, 3), 6),
               round(rng.uniform(-3, 3), 6)]
    joints = "".join(_joint(n, m, o) for n, m, o in zip("XZAB", methods, offsets, strict=True))
    task = _task(tmp_path, joints, order='[["Z"], ["X", "A", "B"]]')
    extra = ["--home-switch-below"] if below else []
    with Drives(bus, initial, *extra, seed=rng.randint(0, 10**6)) as d:
        code, report, out, err = _home(d, task, tmp_path, capsys)
    assert code == 0, err
    rows = report["homing"]["joints"]
    for row, m, o, c in zip(rows, methods, offsets, CPU, strict=True):
        assert row["homed"] and row["method"] == m
        assert row["offset_counts"] == round(o * c)
        assert abs(row["position_counts"] - round(o * c)) <= 1, row  # homed position = the home offset, 1 count
        assert f"homed {row['name']} (node {row['node']}, method {m})" in out
    frames = read_log(tmp_path / "h.blf")
    modes = _sdo_writes(frames, 0x6060)
    for node in (1, 2, 3, 4):  # bring-up (CSP), homing, CSP again
        assert [d[0] for n, d in modes if n == node] == [8, 6, 8], modes
    cws = _rpdo_cws(frames)
    start_z = min(t for t, n, cw in cws if n == 2 and cw == 0x1F)
    start_x = min(t for t, n, cw in cws if n == 1 and cw == 0x1F)
    assert start_z < start_x  # the order: Z first, then X with A and B
    syncs = [f.timestamp for f in frames if not f.is_rx and f.arbitration_id == 0x80 and f.timestamp > start_z]
    assert len(syncs) > 20 and max(b - a for a, b in itertools.pairwise(syncs)) < 0.2  # cyclic all along
    assert cws[-1][2] in (0x00, 0x06, 0x07)  # disabled at the end


FAILURES = {
    # X homes on its home switch (method 19), which is not fitted: the search runs into the limit switch
    "switch-missing": ({"X": (19, 0.5, 0.3, 0.05, 30.0)}, ["--home-switch", "none,0.75,0.5,0.5"],
                       ("homing-error", "emcy")),  # bit 13 and its EMCY come together
    "timeout": ({"X": (19, 0.5, 0.3, 0.0005, 1.5)}, [], ("homing-timeout",)),
    "drive-fault": ({"X": (19, 0.5, 0.3, 0.002, 30.0)}, ["--inject", "emcy:node=1:at=0.5"], ("emcy", "drive-fault")),
    "heartbeat-loss": ({"X": (19, 0.5, 0.3, 0.002, 30.0)}, ["--inject", "heartbeat-loss:node=1:at=0.5"],
                       ("heartbeat-loss",)),
}


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_homing_failure_is_a_controlled_stop_exit_4_naming_the_joint(case, tmp_path, capsys):
    spec, extra, kind = FAILURES[case]
    joints = "".join(_joint(n, *spec[n]) if n in spec else f"[can.homing.{n}]\nabsolute = true\n" for n in "XZAB")
    task = _task(tmp_path, joints)
    with Drives("localcan", "0.9,0.8,0.0,0.0", *extra) as d:
        code, report, out, err = _home(d, task, tmp_path, capsys)
    assert code == 4, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "joint X (node 1, method 19)" in lines[0], err
    assert any(f": {k}: " in lines[0] for k in kind), err
    assert report["homing"]["faults"][0]["node"] == 1 or case == "heartbeat-loss"
    assert report["stop_kind"] == "quick"
    assert set(report["final_states"]) <= {"QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED", "FAULT"}, report
    cws = _rpdo_cws(read_log(tmp_path / "h.blf"))
    t_start = min(t for t, n, cw in cws if cw == 0x1F)
    quick = [(t, n) for t, n, cw in cws if cw == 0x02 and t > t_start]
    assert {n for _t, n in quick} >= {2, 3, 4}, quick  # every axis got the quick stop (node 1 may be in FAULT)


def _plan_file(tmp: Path, past_the_range: bool = False) -> Path:
    """The short plan; or one whose X goes from 0.985 m to 1.01 m, past the short task's range end (1 m)."""
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    task = SHORT_TASK
    if past_the_range:
        text = SHORT_TASK.read_text().replace("range = [0.0, 1.0]", "range = [0.0, 1.1]")
        for old, new in (("[0.8000,", "[0.9850,"), ("[0.7778,", "[0.9970,"), ("[0.7888,", "[1.0100,"),
                         ("[0.7659,", "[0.9900,")):
            assert old in text
            text = text.replace(old, new)
        task = tmp / "wide.toml"
        task.write_text(text)
    p = plan_from_times(load_task(task), SHORT_TIMES)
    assert p.feasible
    path = tmp / "plan.json"
    p.to_json(path)
    return path


def _stream(d: Drives, plan: Path, task: Path, tmp: Path, capsys, *flags: str) -> tuple[int, str, str]:
    code = main(["stream", str(plan), "--task", str(task), *d.bus(), "--bitrate", "0", "--log", str(tmp / "s.blf"),
                 "--report", str(tmp / "s.json"), *RIDE, *flags])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_stream_refuses_unhomed_axes_then_homes_and_streams_with_home(tmp_path, capsys):
    plan = _plan_file(tmp_path)
    # the homed positions are the plan's first point (moving there is woodctl move's job)
    joints = (_joint("X", 19, 0.8) + "[can.homing.Z]\nmethod = 37\noffset = 1.2\n"
              "[can.homing.A]\nmethod = 35\noffset = 3.141\n[can.homing.B]\nabsolute = true\n")
    task = _task(tmp_path, joints)
    with Drives("localcan", "0.7,1.0,3.0,0.0", "--home-switch", "0.8,none,none,none", switches=False) as d:
        code, out, err = _stream(d, plan, task, tmp_path, capsys)
        assert code == 2, err
        assert "joint X (node 1) needs homing" in err and len(err.strip().splitlines()) == 1
        frames = read_log(tmp_path / "s.blf")
        assert not [cw for _t, _n, cw in _rpdo_cws(frames) if cw & 0x08]  # nothing enabled: no operation bit
        code, out, err = _stream(d, plan, task, tmp_path, capsys, "--home")
    assert code == 0, err
    assert "homed X (node 1): 0.8 (800000 counts)" in out and "homed Z (node 2): 1.2 (1200000 counts)" in out
    report = json.loads((tmp_path / "s.json").read_text())
    assert report["exit_reason"] == "completed"
    for j, c in zip(report["joints"], CPU, strict=True):
        assert j["final_error"] <= 2 / c  # the plan's end, to two counts


@pytest.mark.parametrize("bus", ["localcan", vcan])
def test_plan_past_the_range_is_stopped_by_the_drive_bit_11(bus, tmp_path, capsys, monkeypatch):
    plan = _plan_file(tmp_path, past_the_range=True)
    task = SHORT_TASK  # X's range ends at 1 m: the plan goes up to 1.01 m
    assert main(["stream", str(plan), "--task", str(task), "--interface", "virtual", "--channel", "x",
                 "--dry-run"]) == 1  # the PC-side check refuses it
    capsys.readouterr()
    monkeypatch.setenv("WOODCTL_TEST_BYPASS_RANGE_CHECK", "1")
    with Drives(bus, "0.985,1.2,3.141,0.0", switches=False) as d:
        code, out, err = _stream(d, plan, task, tmp_path, capsys)
    assert code == 4, (out, err)
    report = json.loads((tmp_path / "s.json").read_text())
    first = report["faults"][0]
    assert first["kind"] == "internal-limit" and first["node"] == 1, report["faults"]
    assert report["stop_kind"] == "quick"
    frames = read_log(tmp_path / "s.blf")
    hi = [d for n, d in _sdo_writes(frames, 0x607D) if n == 1]
    assert [struct.unpack("<i", d)[0] for d in hi] == [0, 1_000_000]  # 0x607D:1/2 written from the task's range
