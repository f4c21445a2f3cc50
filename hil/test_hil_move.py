"""HIL on localcan: ``woodctl move --to / --park`` and ``stream --move-to-start`` from arbitrary positions.

The simulated drives (their own process) power on at seeded random positions.  References: the goal (the
last position every drive reported equals it to the settling tolerance), the move's limits speed x (v_max,
a_max, j_max or 10 a_max) against its exact peaks (polynomial roots, in the report), the plan's end for
``--move-to-start``, and the CiA 402 end sequence in the frame log (woodctl.bus.drive.brake.end_sequence_problems:
0x07 before 0x00, the brake delay).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import time

import numpy as np
import pytest

from _hil import PY, SHORT_TASK, VM, assert_log_complete, cycle_s, socketcan_param, vm_silence_excuse
from _hil_motion import RIDE_FLAG, RIDE_S, drives, env

from woodctl.cia402 import profile as cia402
from woodctl.bus.drive.brake import end_sequence_problems

SETTLE_COUNTS = 2


def _initial(task, goal, seed, spread=(0.06, 0.06, 0.25, 0.25)):
    """Seeded random power-on positions around ``goal``, inside the ranges."""
    rng = np.random.default_rng(seed)
    q = np.asarray(goal, float) + rng.uniform(-1, 1, task.n_joints) * np.asarray(spread)
    return [float(np.clip(x, j.range[0] + 1e-3, j.range[1] - 1e-3)) for x, j in zip(q, task.joints)]


def _last_positions(frames, task):
    """The last position each drive reported (TPDO1), in task units."""
    out = []
    for n, cpu in zip(task.can.nodes, task.can.counts_per_unit):
        tp = [f for f in frames if f.arbitration_id == cia402.tpdo1_cob_id(n)]
        out.append(cia402.unpack_tpdo(bytes(tp[-1].data))[1] / cpu)
    return out


def _check_move(report, task, goal, start, speed, whole_run_is_the_move=True):
    m = report["info"]["move"]
    np.testing.assert_allclose(m["from"], start, atol=1.5 / min(task.can.counts_per_unit))
    np.testing.assert_allclose(m["to"], goal, atol=1e-12)
    lim = np.array([[j.v_max, j.a_max, j.j_max if j.j_max is not None else 10 * j.a_max] for j in task.joints]) * speed
    assert np.allclose(m["limits"], lim, rtol=1e-12)
    assert np.all(np.asarray(m["peaks"]) <= lim * (1 + 1e-12)), (m["peaks"], lim)
    assert np.max(np.asarray(m["peaks"]) / lim) > 0.999        # the move does use its limits
    # the estimates depend on the feedback's timing: not judged in the emulated VM (as _hil_stream's peaks)
    for j, v in zip(report["joints"], lim[:, 0] if whole_run_is_the_move and not VM else ()):
        assert j["max_est_velocity"] <= 1.1 * v, (j, v)          # what the drives did, not only the plan






def _drives_on(task, channel, initial):
    return drives(task, cycle_s(2.0), initial, channel)


@pytest.mark.parametrize("bus", ["localcan", socketcan_param])
def test_move_to_from_random_positions_in_process(short_task, tmp_path, bus):
    """The Python API: execute with the move's replan; final position = the goal, peaks <= speed x limits
    (on vcan0 too: the suite's one socketcan case of the move, about 3 s)."""
    from woodctl.bus.config import ride_through_heartbeat_ms
    from woodctl.bus.executor import execute, options_from_task, prepare
    from woodctl.commands._ptp import move_replan
    from woodctl.bus.motion.ptp import plan_ptp
    from woodctl.trajectory import limits_of
    task, cyc, speed = short_task, cycle_s(2.0), 0.5
    goal = [0.75, 1.15, 3.0, 0.1]
    init = _initial(task, goal, seed=18)
    iface, chan = ("localcan", f"mv-{os.getpid()}-{time.time_ns()}") if bus == "localcan" else ("socketcan", "vcan0")
    opts = options_from_task(task, interface=iface, channel=chan, bitrate=0,
                             cycle_s=cyc, log_path=str(tmp_path / "frames.blf"), ride_through_s=RIDE_S,
                             heartbeat_timeout_ms=ride_through_heartbeat_ms(task.can.heartbeat_ms, cyc, RIDE_S))
    prep = prepare(plan_ptp(goal, goal, limits_of(task.joints), speed), opts)
    with drives(task, cyc, init, opts.channel, bus):
        out = execute(dataclasses.replace(prep, replan=move_replan(task, opts, goal, speed)))
    r = out.report
    if out.exit_code != 0 and (why := vm_silence_excuse(r)):  # the emulated VM only, with the log's evidence
        pytest.xfail(f"exit {out.exit_code}, first detection {r['faults'][0]['kind']}: {why}")
    assert out.exit_code == 0 and r["exit_reason"] == "completed", r["faults"]
    _check_move(r, task, goal, init, speed)
    frames = assert_log_complete(r)
    last = _last_positions(frames, task)
    np.testing.assert_allclose(last, goal, atol=SETTLE_COUNTS / min(task.can.counts_per_unit))
    assert end_sequence_problems(frames, task.can.nodes, 0.1) == []
    assert [j["final_state"] for j in r["joints"]] == ["SWITCH_ON_DISABLED"] * 4


def test_cli_move_park(short_task, tmp_path):
    """``woodctl move --park`` with the task's [can] park, from random positions: exit 0, at park."""
    park = [0.7, 1.1, 2.9, 0.2]
    task_path = tmp_path / "park.toml"
    task_path.write_text(SHORT_TASK.read_text() + f"park = {park}\nbrake_delay_ms = 60\n")
    from woodctl.task import load_task
    task = load_task(task_path)
    assert task.can.park == tuple(park) and task.can.brake_delay_ms == 60
    init = _initial(task, park, seed=7)
    chan = f"mvp-{os.getpid()}-{time.time_ns()}"
    with _drives_on(task, chan, init):
        rep, log = tmp_path / "report.json", tmp_path / "frames.blf"
        p = subprocess.run([PY, "-m", "woodctl.cli", "move", str(task_path), "--park", "--interface", "localcan",
                            "--channel", chan, "--bitrate", "0", *RIDE_FLAG,
                            "--log", str(log), "--report", str(rep)],
                           capture_output=True, text=True, timeout=120, env=env())
    assert p.returncode == 0, p.stderr
    assert "move: from" in p.stdout and "exact peak / (speed x limit)" in p.stdout, p.stdout
    r = json.loads(rep.read_text())
    _check_move(r, task, park, init, 0.25)
    frames = assert_log_complete(r)
    np.testing.assert_allclose(_last_positions(frames, task), park, atol=SETTLE_COUNTS / min(task.can.counts_per_unit))
    assert end_sequence_problems(frames, task.can.nodes, 0.06) == []


def test_cli_stream_move_to_start_then_the_job(short_task, short_plan, tmp_path):
    """``woodctl stream --move-to-start`` from random positions: one run, never disabled between move and job,
    final position = the plan's end; without the flag the same start is refused naming the flag."""
    task = short_task
    plan_path = tmp_path / "plan.json"
    short_plan.to_json(plan_path)
    start = [float(x) for x in short_plan.pp(0.0)]
    end = [float(x) for x in short_plan.pp(short_plan.total_time)]
    init = _initial(task, start, seed=2026)
    chan = f"mvs-{os.getpid()}-{time.time_ns()}"
    base = [PY, "-m", "woodctl.cli", "stream", str(plan_path), "--task", str(SHORT_TASK), "--interface", "localcan",
            "--channel", chan, "--bitrate", "0", *RIDE_FLAG]
    with _drives_on(task, chan, init):
        refused = subprocess.run(base, capture_output=True, text=True, timeout=120, env=env())
        rep, log = tmp_path / "report.json", tmp_path / "frames.blf"
        p = subprocess.run(base + ["--move-to-start", "--log", str(log), "--report", str(rep)],
                           capture_output=True, text=True, timeout=120, env=env())
    assert refused.returncode == 2 and "--move-to-start" in refused.stderr, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    assert p.returncode == 0, p.stderr
    r = json.loads(rep.read_text())
    _check_move(r, task, start, init, 0.25, whole_run_is_the_move=False)
    assert r["info"]["plan_total_time_s"] == pytest.approx(r["info"]["move"]["duration_s"] + short_plan.total_time)
    frames = assert_log_complete(r)
    np.testing.assert_allclose(_last_positions(frames, task), end, atol=SETTLE_COUNTS / min(task.can.counts_per_unit))
    for n in task.can.nodes:       # enabled once: no disable between the move and the job
        cws = [cia402.unpack_rpdo(bytes(f.data))[0] for f in frames if f.arbitration_id == cia402.rpdo1_cob_id(n)]
        first_en = cws.index(0x0F)
        last_en = len(cws) - 1 - cws[::-1].index(0x0F)
        assert set(cws[first_en:last_en + 1]) == {0x0F}, n
    assert end_sequence_problems(frames, task.can.nodes, 0.1) == []
