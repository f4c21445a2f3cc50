"""Bad input of ``woodctl move`` / ``jog`` / ``stream --move-speed`` and of ``[can] park`` / ``brake_delay_ms``:
one line on stderr naming the flag, field or script line and the value, exit 2, before any bus is opened.
Also the concatenation of a move and a job (``commands/_ptp.concat``) against both plans evaluated alone."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from woodctl.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHORT = ROOT / "hil" / "data" / "short.toml"


def _main(args):
    try:
        return main(args)
    except SystemExit as exc:          # argparse's errors: one line, exit 2
        return exc.code


def _task(tmp_path, extra):
    p = tmp_path / "t.toml"
    p.write_text(SHORT.read_text() + extra)
    return str(p)


@pytest.mark.parametrize("extra,needle", [
    ("park = [0.5, 0.5]\n", "can.park: must be a list of 4 numbers"),
    ("park = [0.5, 2.0, 0.0, 0.0]\n", "can.park[1]: 2.0 is outside joint Z's range"),
    ("park = [0.5, 0.5, 0.0, true]\n", "can.park: must be a list of 4 numbers"),
    ("brake_delay_ms = -1\n", "can.brake_delay_ms: must be in [0, 10000]"),
    ("brake_delay_ms = 1.5\n", "can.brake_delay_ms: must be an integer"),
])
def test_task_keys_bad_input(tmp_path, capsys, extra, needle):
    code = _main(["move", _task(tmp_path, extra), "--park", "--interface", "virtual", "--channel", "x"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1, err


@pytest.mark.parametrize("args,needle", [
    (["--to", "0.5,0.5"], "--to: the task has 4 joints, got 2"),
    (["--to", "0.5,2.0,0,0"], "--to: joint Z = 2 is outside its range"),
    (["--to", "a,b"], "--to: expected comma-separated finite numbers, got 'a,b'"),
    (["--to", "0.5,,0,0"], "--to: empty item in '0.5,,0,0'"),
    (["--to", "0.5,1e999,0,0"], "--to: expected comma-separated finite numbers"),
    (["--park"], "--park: "),
    (["--pose", "1,0,0"], "--pose: needs 16 numbers"),
    (["--to", "0.5,0.5,0,0", "--speed", "0"], "--speed: must be in (0, 1], got 0"),
    (["--to", "0.5,0.5,0,0", "--speed", "nan"], "--speed: must be a finite number in (0, 1], got 'nan'"),
    (["--to", "0.5,0.5,0,0", "--speed", "1" * 50], "--speed: must be a number in (0, 1], got"),
])
def test_move_flags_bad_input(capsys, args, needle):
    code = _main(["move", str(SHORT), *args, "--interface", "virtual", "--channel", "x"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1, err


def test_move_dry_run_opens_no_bus(capsys):
    code = _main(["move", str(SHORT), "--to", "0.5,0.5,0,0", "--interface", "virtual", "--channel", "x", "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0 and "dry run: move to 0.5, 0.5, 0, 0 at 0.25 x the limits" in out


@pytest.mark.parametrize("script,needle", [
    ("select 5\n", "<stdin>:1: select 5: joints are 1..4"),
    ("wait 1\nfly 2\n", "<stdin>:2: 'fly 2': expected select N"),
    ("hold +1 x\n", "<stdin>:1: 'hold +1 x': arguments must be numbers"),
    ("hold +1 4000\n", "<stdin>:1: hold: seconds must be in [0, 3600]"),
])
def test_jog_script_bad_input(monkeypatch, capsys, script, needle):
    import io
    monkeypatch.setattr("sys.stdin", io.StringIO(script))
    code = _main(["jog", str(SHORT), "--interface", "virtual", "--channel", "x"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1, err


def test_stream_move_speed_bad_input(capsys, tmp_path):
    code = _main(["stream", "p.json", "--task", str(SHORT), "--interface", "virtual", "--channel", "x",
                 "--move-to-start", "--move-speed", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "--move-speed: must be in (0, 1], got 2" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("value", ["nan", "0", "5", "1e999", ""])
def test_jog_deadman_bad_input(capsys, value):
    code = _main(["jog", str(SHORT), "--interface", "virtual", "--channel", "x", "--deadman-ms", value])
    err = capsys.readouterr().err
    assert code == 2 and "--deadman-ms: must be" in err and err.count("\n") == 1, err


def test_concat_is_the_move_then_the_job():
    from woodctl.commands._ptp import concat
    from woodctl.bus.motion.ptp import plan_ptp
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task
    task = load_task(SHORT)
    job = plan_from_times(task, (0.69, 0.9, 0.78))
    q0 = job.pp(0.0)
    move = plan_ptp(q0 + np.array([-0.05, 0.05, -0.2, 0.1]), q0, job.joints, 0.25)
    move.info["move"] = {"duration_s": move.total_time}
    both = concat(move, job)
    Tm = move.total_time
    assert both.total_time == pytest.approx(Tm + job.total_time, abs=1e-12)
    t = np.linspace(0, Tm, 50)
    np.testing.assert_allclose(both.pp(t), move.pp(t), atol=1e-12)
    t = np.linspace(0, job.total_time, 80)
    for nu in (0, 1, 2):
        np.testing.assert_allclose(both.pp(Tm + t, nu), job.pp(t, nu), atol=1e-9)
    rep = both.verify()
    assert rep.feasible and rep.continuity_defect < 1e-8


def test_pose_goal_is_the_ik_of_the_forward_kinematics(capsys):
    """``--pose`` = FK(q) (an independent forward computation) gives back q through the IK; the dry run prints it."""
    import argparse

    from woodctl.commands.move import goal_of
    from woodctl.robot import forward_kinematics
    from woodctl.task import load_task
    task = load_task(SHORT)
    q = np.array([0.45, 0.9, 0.3, -0.2])
    T = forward_kinematics(list(task.chain), q, task.base_offset, task.tool_offset)
    ns = argparse.Namespace(park=False, pose=[float(x) for x in T.reshape(-1)], to=None)
    np.testing.assert_allclose(goal_of(ns, task), q, atol=1e-9)
    code = _main(["move", str(SHORT), "--pose=" + ",".join(repr(float(x)) for x in T.reshape(-1)), "--interface",
                  "virtual", "--channel", "x", "--dry-run"])
    assert code == 0 and "move to 0.45, 0.9, 0.3, -0.2 at" in capsys.readouterr().out
