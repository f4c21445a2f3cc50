"""``woodctl stream`` without drives: dry run, exit codes, one-line errors, lean imports."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from woodctl.cli import main

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
TASK = str(ROOT / "examples" / "paper.toml")


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, paper_task):
    from woodctl.planner import plan_from_times
    p = plan_from_times(paper_task, [2.3, 3.0, 2.6])
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    p.to_json(path)
    return path


def _stream(args, capsys):
    try:
        code = main(["stream", *map(str, args)])
    except SystemExit as exc:          # argparse errors: one line on stderr, exit 2
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_dry_run_prints_bringup_load_and_setpoints(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run"],
                             capsys)
    assert code == 0, err
    assert "setpoints: 3951 at 2 ms" in out
    assert "load 49.4 %" in out
    assert "write 0x6060:0 mode of operation = 8" in out and "0x1016:1" in out and "NMT reset" in out


def test_dry_run_overloaded_bus_exit_2(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run",
                              "--cycle-ms", "1"], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "98.1 %" in err and "1.41 ms" in err


def test_dry_run_without_bitrate_accepts_1ms(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run",
                              "--cycle-ms", "1", "--bitrate", "0"], capsys)
    assert code == 0, err
    assert "not checked" in out and "98.1 %" in out and "setpoints: 7901 at 1 ms" in out


def test_dry_run_plan_over_limits_exit_1(plan_file, tmp_path, capsys):
    d = json.loads(plan_file.read_text())
    d["coefficients"][2][1] = [c * 1.2 for c in d["coefficients"][2][1]]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    code, out, err = _stream([bad, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run"], capsys)
    assert code == 1
    assert err.count("\n") == 1 and "joint 3 (A)" in err and "Traceback" not in err


@pytest.mark.parametrize("extra,needle", [
    (["--cycle-ms", "abc"], "--cycle-ms"),
    (["--cycle-ms", "-1"], "--cycle-ms"),
    (["--nodes", "1,2"], "--nodes"),
    (["--nodes", "1,1,2,3"], "--nodes"),
    (["--bitrate", "5"], "--bitrate"),
    (["--cycle-ms", "0.0005"], "--cycle-ms"),
    (["--log", "frames.txt"], None),
])
def test_bad_flags_exit_2_one_line(plan_file, capsys, extra, needle, tmp_path):
    args = [plan_file, "--task", TASK, "--interface", "virtual", "--channel", f"bad-{len(extra)}", *extra]
    if extra[0] != "--log":
        args.append("--dry-run")
    else:
        args[-1] = str(tmp_path / "frames.txt")
    code, out, err = _stream(args, capsys)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    if needle:
        assert needle in err


def test_missing_required_flags_exit_2(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK], capsys)
    assert code == 2 and "--interface" in err and err.count("\n") == 1


def test_missing_files_exit_2(tmp_path, capsys):
    code, out, err = _stream([tmp_path / "nope.json", "--task", TASK, "--interface", "virtual", "--channel", "x"],
                             capsys)
    assert code == 2 and "nope.json" in err and "not found" in err


def test_unknown_interface_exit_2(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "nosuchbus", "--channel", "x"], capsys)
    assert code == 2 and "--interface nosuchbus" in err and err.count("\n") == 1


def test_executor_imports_are_lean():
    """Importing the stream command and the executor loads no scipy, filterpy, CasADi or matplotlib."""
    code = ("import sys; import woodctl.commands.stream, woodctl.bus.executor, woodctl.bus.loop.cyclic, "
            "woodctl.bus.loop.monitor, woodctl.bus.drive.bringup, woodctl.bus.motion.setpoints, woodctl.cia402.busload, woodctl.bus.log; "
            "import canopen, can; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('scipy', 'filterpy', 'casadi', 'matplotlib', "
            "'control')]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "", out.stdout


def test_stream_help_is_fast_and_lean():
    code = ("import sys, time; t = time.perf_counter(); from woodctl.cli import build_parser; "
            "build_parser('stream'); print(time.perf_counter() - t); "
            "print(','.join(m for m in sys.modules if m.split('.')[0] in ('numpy', 'scipy', 'can', 'canopen')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    lines = out.stdout.split("\n")
    assert lines[1] == "", lines                      # --help needs nothing but the standard library


# --------------------------------------------------------------------------- the machine's limits, sizes, outputs

def test_plan_for_a_faster_machine_is_refused_in_the_dry_run(tmp_path, capsys):
    """A plan made for limits 3x higher, streamed with the paper's task: exit 1 (the task's limits win)."""
    import re
    from woodctl.planner import plan
    from woodctl.task import load_task
    text = (ROOT / "examples" / "paper.toml").read_text()
    fast_text = re.sub(r"(?m)^(v_max|a_max) = ([0-9.]+)", lambda m: f"{m[1]} = {3 * float(m[2])}", text)
    fast = tmp_path / "fast.toml"
    fast.write_text(fast_text)
    p = plan(load_task(fast), "goldspso", "sync", seed=1)
    assert p.feasible                                    # on the fast machine
    path = tmp_path / "fast_plan.json"
    p.to_json(path)
    code, out, err = _stream([path, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run"], capsys)
    assert code == 1, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err and "exact verification" in err and "acceleration peak 2.4 m/s^2 exceeds limit 0.8" in err, err


def test_a_plan_too_long_for_a_setpoint_table_is_refused_before_allocating(tmp_path, capsys, paper_task):
    """3 x 1e6 s at 2 ms would be 1.5e9 rows (11 GiB of samples): exit 2, at once."""
    import time
    from woodctl.planner import plan_from_times
    p = plan_from_times(paper_task, [1e6, 1e6, 1e6])
    path = tmp_path / "long.json"
    p.to_json(path)
    t0 = time.perf_counter()
    code, out, err = _stream([path, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run"], capsys)
    assert code == 2, (out, err)
    assert time.perf_counter() - t0 < 5.0
    assert "setpoints per axis" in err and "at most 2000000" in err and err.count("\n") == 1, err


@pytest.mark.parametrize("cycle_from", ["flag", "task"])
def test_cycle_longer_than_the_heartbeat_timeout_is_refused_up_front(plan_file, tmp_path, capsys, cycle_from):
    args = [plan_file, "--interface", "virtual", "--channel", "x", "--dry-run", "--bitrate", "0"]
    if cycle_from == "flag":
        args += ["--task", TASK, "--cycle-ms", "255"]
        name = "--cycle-ms"
    else:
        task = tmp_path / "t255.toml"
        task.write_text((ROOT / "examples" / "paper.toml").read_text().replace("cycle_ms = 2.0", "cycle_ms = 255"))
        args += ["--task", task]
        name = "can.cycle_ms"
    code, out, err = _stream(args, capsys)
    assert code == 2, (out, err)
    assert err.startswith(f"woodctl: error: {name}: 255 ms") and "can.heartbeat_timeout_ms = 150" in err, err


def test_cycle_message_names_the_field_and_a_short_value(plan_file, tmp_path, capsys):
    task = tmp_path / "t.toml"
    task.write_text((ROOT / "examples" / "paper.toml").read_text().replace("cycle_ms = 2.0", "cycle_ms = 1e6"))
    code, out, err = _stream([plan_file, "--task", task, "--interface", "virtual", "--channel", "x", "--dry-run",
                              "--bitrate", "0"], capsys)
    # refused where the task is loaded (woodctl.task caps can.cycle_ms), naming the field and a short value
    assert code == 2 and "can.cycle_ms" in err and "1e+06" in err and "--cycle-ms" not in err and len(err) < 200, err


@pytest.mark.parametrize("flag,value", [("--report", "{tmp}"), ("--report", "{tmp}/missing/r.json"),
                                        ("--log", "{tmp}/missing/f.blf"), ("--log", "{tmp}/f.txt"),
                                        ("--report", "/proc/r.json")])
def test_outputs_checked_before_anything_is_read(tmp_path, capsys, flag, value):
    """A bad output path: exit 2 naming the flag, before the plan is even read (here it does not exist)."""
    v = value.format(tmp=tmp_path)
    code, out, err = _stream([tmp_path / "no-plan.json", "--task", TASK, "--interface", "virtual", "--channel", "x",
                              "--dry-run", flag, v], capsys)
    assert code == 2 and err.startswith(f"woodctl: error: {flag}:") and "no-plan" not in err, err
    assert not list(tmp_path.glob("**/*.json")) and not list(tmp_path.glob("**/.f*"))


def test_ride_through_flag_sets_the_limits_and_the_heartbeat_timeout(plan_file, capsys):
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run",
                              "--ride-through-ms", "100"], capsys)
    assert code == 0, err
    assert "ride through SYNC gaps up to 104 ms" in out and "heartbeat timeout 200 ms" in out
    assert "0x1016:1 heartbeat consumer: node 0x7F, 200 ms" in out
    code, out, err = _stream([plan_file, "--task", TASK, "--interface", "virtual", "--channel", "x", "--dry-run"],
                             capsys)
    assert "ride through SYNC gaps up to 3 ms" in out and "stale TPDO after 20 ms" in out
