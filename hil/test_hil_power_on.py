"""HIL on localcan: the machine's whole cycle, power-on -> home -> move to start -> job -> park, in two commands.

The simulated drives (their own process) power on with a seeded random encoder offset and at positions away
from the plan's start: X homes on its home switch (method 19), Z and A set their current position (37, 35),
B is absolute.  ``woodctl stream --home --move-to-start`` homes, reads the homed positions, moves to the plan's
first point at half the limits and runs the job in one bus session; ``woodctl move --park`` then parks.
References: the home offsets (the move starts where homing put the axes), the move's limits against its exact
peaks (the report's ``info.move``), the plan's end and the park position (the drives' last TPDOs), and the
CiA 402 brake-safe end in every frame log (0x07 before 0x00).
"""

from __future__ import annotations

import json

import numpy as np
from _hil import SHORT_TASK, assert_log_complete
from test_hil_homing import CPU, Drives, _plan_file, _stream

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.brake import end_sequence_problems
from woodctl.cli import main

#: home offsets (task units): X at its switch edge 0.5 m (method 19), Z and A where they stand (37, 35)
HOMED = {"X": 0.5, "Z": 1.1, "A": 3.0}
PARK = [0.2, 1.0, 3.1, 0.0]
SPEED = 0.5


def _task(tmp):
    text = SHORT_TASK.read_text().replace("[can]\n", f"[can]\npark = {PARK}\nbrake_delay_ms = 40\n", 1)
    text += (
        "\n[can.homing]\norder = [[\"Z\"], [\"X\", \"A\"]]\n"
        f"[can.homing.X]\nmethod = 19\nspeed_switch = 0.3\nspeed_zero = 0.05\nacceleration = 2.0\n"
        f"offset = {HOMED['X']}\ntimeout_s = 30.0\n"
        f"[can.homing.Z]\nmethod = 37\noffset = {HOMED['Z']}\n"
        f"[can.homing.A]\nmethod = 35\noffset = {HOMED['A']}\n"
        "[can.homing.B]\nabsolute = true\n"
    )
    p = tmp / "machine.toml"
    p.write_text(text)
    return p


def _last_positions(frames):
    out = []
    for n, cpu in zip((1, 2, 3, 4), CPU, strict=True):
        tp = [f for f in frames if f.arbitration_id == cia402.tpdo1_cob_id(n)]
        out.append(cia402.unpack_tpdo(bytes(tp[-1].data))[1] / cpu)
    return out


def test_power_on_home_move_to_start_job_and_park(tmp_path, capsys):
    from woodctl.task import load_task

    plan = _plan_file(tmp_path)
    task_path = _task(tmp_path)
    task = load_task(task_path)
    start = [float(x) for x in json.loads(plan.read_text())["waypoints"][0]]
    end = [float(x) for x in json.loads(plan.read_text())["waypoints"][-1]]
    # X stands below its home switch (0.5 m), the others anywhere: nothing is at the plan's start
    with Drives("localcan", "0.3,1.1,3.0,0.05", "--home-switch", "0.5,none,none,none", switches=False, seed=7) as d:
        code, out, err = _stream(d, plan, task_path, tmp_path, capsys, "--home", "--move-to-start", "--move-speed",
                                 str(SPEED))
        assert code == 0, (out, err)
        r = json.loads((tmp_path / "s.json").read_text())
        frames = assert_log_complete(r)
        assert end_sequence_problems(frames, (1, 2, 3, 4), 0.04) == []
        park_log, park_rep = tmp_path / "park.blf", tmp_path / "park.json"
        code = main(["move", str(task_path), "--park", "--speed", "0.25", *d.bus(), "--bitrate", "0",
                     "--log", str(park_log), "--report", str(park_rep), "--ride-through-ms", "1000"])
        park_out = capsys.readouterr()
    for name, off in HOMED.items():
        cnt = round(off * CPU["XZAB".index(name)])
        assert f"homed {name} (node {'XZAB'.index(name) + 1}): {off:g} ({cnt} counts)" in out, out
    m = r["info"]["move"]
    # the move starts where homing put the axes (B: wherever it powered on) and ends at the plan's start
    np.testing.assert_allclose(m["from"][:3], [HOMED["X"], HOMED["Z"], HOMED["A"]], atol=2e-6)
    np.testing.assert_allclose(m["to"], start, atol=1e-12)
    lim = np.array([[j.v_max, j.a_max, j.j_max if j.j_max is not None else 10 * j.a_max] for j in task.joints])
    assert np.all(np.asarray(m["peaks"]) <= SPEED * lim * (1 + 1e-12)), (m["peaks"], SPEED * lim)
    assert r["exit_reason"] == "completed"
    np.testing.assert_allclose(_last_positions(frames), end, atol=2 / min(CPU))
    # the park: exit 0, the drives' last positions = [can] park, the brake-safe end again
    assert code == 0, park_out.err
    pf = assert_log_complete(json.loads(park_rep.read_text()))
    np.testing.assert_allclose(_last_positions(pf), PARK, atol=2 / min(CPU))
    assert end_sequence_problems(pf, (1, 2, 3, 4), 0.04) == []
