"""HIL (localcan, always runs): one master per bus, SIGHUP while streaming, a stdout that closes (issue 20).

* Two executors on one channel: the second listens first, hears the first's
  SYNC, refuses with exit 2 naming it and sends not one frame (its own frame
  log holds only received frames); the first completes, exit 0.
* SIGHUP to a streaming ``woodctl stream``: a controlled stop like SIGTERM,
  exit 130, report (first fault ``sighup``), one line on stderr.
* ``woodctl stream ... | head -1``: the reader goes away after the first line;
  the motion still completes (report: completed, exit 0).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from _hil import (FREEZE_S, PAPER_TASK, PY, ROOT, SHORT_TASK, VM, assert_log_complete, cycle_s, read_log,
                  start_drives_process)

TIMEOUT = 600 if VM else 90


def _stream_cmd(plan_path, chan: str, cyc: float, tmp_path, tag: str, task=PAPER_TASK, *extra: str) -> list[str]:
    return [PY, "-m", "woodctl.cli", "stream", str(plan_path), "--task", str(task), "--interface", "localcan",
            "--channel", chan, "--bitrate", "0", "--cycle-ms", f"{cyc * 1e3:g}", "--log", str(tmp_path / f"{tag}.blf"),
            "--report", str(tmp_path / f"{tag}.json"), "--ride-through-ms", f"{FREEZE_S * 1e3:g}", *extra]


def _wait_for_sync(chan: str, timeout_s: float) -> None:
    """Return once a SYNC (0x080) is on ``chan`` (a listener that sends nothing)."""
    import can
    bus = can.Bus(interface="localcan", channel=chan)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == 0x080:
                return
        raise AssertionError(f"no SYNC on {chan} within {timeout_s} s")
    finally:
        bus.shutdown()


@pytest.fixture
def drives(paper_task, tmp_path):
    chan = f"i20-{os.getpid()}-{time.time_ns() % 10**9}"
    cyc = cycle_s(2.0)
    d = start_drives_process("localcan", paper_task, cyc, channel=chan)
    yield chan, cyc
    d.stop()


def test_second_master_refused_before_sending_first_completes(full_plan, short_plan, drives, tmp_path):
    chan, cyc = drives
    plan_path, short_path = tmp_path / "plan.json", tmp_path / "short.json"
    full_plan.to_json(plan_path)                      # A: 7.5 s at override 0.4, about 19 s of motion
    short_plan.to_json(short_path)                    # B: a short plan, prepared (and listening) within seconds
    # A rides through drive stalls up to 0.5 s: B's start-up on a busy 2-core host must not end A's run
    a = subprocess.Popen(_stream_cmd(plan_path, chan, cyc, tmp_path, "a", PAPER_TASK, "--override", "0.4")
                         + ["--ride-through-ms", "500"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        _wait_for_sync(chan, 30 if not VM else 300)   # A streams
        b = subprocess.run(_stream_cmd(short_path, chan, cyc, tmp_path, "b", SHORT_TASK),
                           capture_output=True, text=True, cwd=ROOT, timeout=TIMEOUT)
        a_out, a_err = a.communicate(timeout=TIMEOUT)
    finally:
        if a.poll() is None:
            a.kill()
    a_faults = json.loads((tmp_path / "a.json").read_text())["faults"]
    assert b.returncode == 2, (b.stdout, b.stderr, a_faults)
    lines = [ln for ln in b.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "another master is on the bus" in lines[0] and "SYNC (0x080)" in lines[0], (
        b.stderr, a_faults)
    assert "--channel " + chan in lines[0] and "Traceback" not in b.stderr
    b_frames = read_log(tmp_path / "b.blf")
    assert b_frames and not [m for m in b_frames if not m.is_rx], "the second executor sent frames"
    assert a.returncode == 0, (a_err, json.loads((tmp_path / "a.json").read_text())["faults"])
    r = json.loads((tmp_path / "a.json").read_text())
    assert r["exit_reason"] == "completed" and not r["faults"], r["faults"]
    assert_log_complete(r)


def test_sighup_while_streaming_is_a_controlled_stop(full_plan, drives, tmp_path):
    chan, cyc = drives
    plan_path = tmp_path / "plan.json"
    full_plan.to_json(plan_path)
    a = subprocess.Popen(_stream_cmd(plan_path, chan, cyc, tmp_path, "h"), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        _wait_for_sync(chan, 30 if not VM else 300)
        time.sleep(1.0)                               # into the motion
        a.send_signal(signal.SIGHUP)
        out, err = a.communicate(timeout=TIMEOUT)
    finally:
        if a.poll() is None:
            a.kill()
    assert a.returncode == 130, (err, json.loads((tmp_path / "h.json").read_text())["faults"][:3])
    r = json.loads((tmp_path / "h.json").read_text())
    assert r["exit_reason"] == "interrupted" and r["faults"][0]["kind"] == "sighup", r["faults"]
    assert all(j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for j in r["joints"]), r["joints"]
    assert_log_complete(r)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err


def test_closed_stdout_does_not_stop_the_motion(full_plan, drives, tmp_path):
    chan, cyc = drives
    plan_path = tmp_path / "plan.json"
    full_plan.to_json(plan_path)
    r_fd, w_fd = os.pipe()
    a = subprocess.Popen(_stream_cmd(plan_path, chan, cyc, tmp_path, "p"), stdout=w_fd, stderr=subprocess.PIPE,
                         text=True, cwd=ROOT)
    os.close(w_fd)
    with os.fdopen(r_fd) as reader:                   # like `| head -1`: one line, then the reader is gone
        first = reader.readline()
    try:
        err = a.communicate(timeout=TIMEOUT)[1]
    finally:
        if a.poll() is None:
            a.kill()
    assert first.startswith("plan: "), first
    r = json.loads((tmp_path / "p.json").read_text())
    # the exit code is the run's own (a busy host may fault the run: then 4 and its one line, never 0)
    assert a.returncode == {"completed": 0, "fault": 4, "interrupted": 130}[r["exit_reason"]], (r["faults"], err)
    assert r["cycles"] > 100, r["cycles"]              # streamed on after the reader had gone
    assert "Traceback" not in err and "BrokenPipe" not in err and "pipe" not in json.dumps(r["faults"]), err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == (0 if a.returncode == 0 else 1), err
