"""HIL: refusals, signals through the command line, and the frame log.

* A plan whose first point is too far from where an axis stands: exit 2
  naming the axis and the distance, nothing enabled.
* An overloaded bus and a plan over its limits: exit 2 / exit 1 and not a
  single frame on the bus (a second bus on the channel listens).
* SIGTERM to a running ``woodctl demo`` (localcan) or ``woodctl stream``
  (vcan0): exit 130 after a controlled stop, report and log complete.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from _hil import (FREEZE_S, HAS_VCAN, PAPER_TASK, PY, ROOT, SHORT_TASK, VM, assert_log_complete, cycle_s,
                  fifo_permitted, read_log, socketcan_param, start_drives_process, wait_until_cycling)


def test_refuse_plan_far_from_actual_position(rig, short_plan, short_task):
    from woodctl.errors import TaskError
    init = list(short_task.waypoints[0])
    init[1] += 0.005                                  # axis 2 (Z) 5 mm away; tolerance 1 mm
    out = rig.run(short_plan, short_task, SHORT_TASK, cycle_s(2.0), initial=init)
    assert isinstance(out, TaskError), out
    assert out.exit_code == 2
    msg = str(out)
    assert "axis 2 (Z" in msg and "0.005" in msg and "tolerance 0.001" in msg, msg
    assert "--move-to-start" in msg, msg                                # names the way to get there
    assert "\n" not in msg
    assert not _enables(rig.tmp / "frames.blf"), "a refused plan enabled a drive"      # nothing was enabled


def _enables(log) -> list:
    """Every controlword with ENABLE OPERATION (bit 3) in the frame log: an RPDO (0x200 + node, the
    controlword first) or an SDO download to 0x6040; none when no log was written."""
    from woodctl.cia402 import profile as cia402
    if not log.exists():
        return []
    out = []
    for f in read_log(log):
        cob, d = f.arbitration_id, bytes(f.data)
        if 0x201 <= cob <= 0x27F and len(d) >= 2:
            cw = int.from_bytes(d[:2], "little")
        elif 0x601 <= cob <= 0x67F and len(d) >= 6 and d[0] & 0xE0 == 0x20 and d[1:3] == b"\x40\x60":
            cw = int.from_bytes(d[4:6], "little")
        else:
            continue
        if cw & cia402.CW_ENABLE_OPERATION:
            out.append((f.timestamp, hex(cob), hex(cw)))
    return out


def _listen(bus_kind: str):
    import can
    if bus_kind == "virtual":
        chan = f"hil-listen-{time.time_ns()}"
        return can.Bus(interface="virtual", channel=chan), "virtual", chan
    return can.Bus(interface="socketcan", channel="vcan0"), "socketcan", "vcan0"


def _no_frames(listener, wait: float = 0.3) -> list:
    got = []
    t_end = time.monotonic() + wait
    while time.monotonic() < t_end:
        m = listener.recv(timeout=0.05)
        if m is not None:
            got.append(m)
    return got


@pytest.fixture(params=["virtual", socketcan_param])
def bus_kind(request):
    return request.param


def test_plan_over_limits_refused_and_nothing_sent(bus_kind, short_plan, tmp_path, capsys):
    from woodctl.cli import main
    d = short_plan.to_dict()
    d["coefficients"][1][1] = [c * 1.3 for c in d["coefficients"][1][1]]    # joint 2, piece 2, edited by hand
    d["feasible"] = True                                                     # the file claims it is fine
    bad = tmp_path / "edited.json"
    bad.write_text(json.dumps(d))
    listener, iface, chan = _listen(bus_kind)
    try:
        code = main(["stream", str(bad), "--task", str(SHORT_TASK), "--interface", iface, "--channel", chan,
                     "--bitrate", "0"])
        err = capsys.readouterr().err
        assert code == 1, err
        assert err.count("\n") == 1 and "Traceback" not in err and "verification" in err, err
        assert "joint 2 (Z)" in err, err
        assert _no_frames(listener) == []
    finally:
        listener.shutdown()


def test_overloaded_bus_refused_and_nothing_sent(bus_kind, short_plan, tmp_path, capsys):
    from woodctl.cli import main
    path = tmp_path / "plan.json"
    short_plan.to_json(path)
    listener, iface, chan = _listen(bus_kind)
    try:
        code = main(["stream", str(path), "--task", str(SHORT_TASK), "--interface", iface, "--channel", chan,
                     "--cycle-ms", "1", "--bitrate", "1000000"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "98.1 %" in err and "1.41 ms" in err and err.count("\n") == 1, err
        assert _no_frames(listener) == []
    finally:
        listener.shutdown()


def _wait_for_streaming(proc, report_probe, timeout: float) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise AssertionError(f"exited early: {proc.returncode} {proc.stderr.read()}")
        if report_probe():
            return
        time.sleep(0.05)
    raise AssertionError("never started streaming")


def _wait_into_stream(proc, started, fallback_s: float, timeout: float) -> None:
    """Until ``proc`` streams: its loop at SCHED_FIFO (its cycles began), then past the enable steps.  Where
    SCHED_FIFO is refused: ``started()`` (a file written before the bring-up), then ``fallback_s`` for the
    bring-up; a SIGTERM during the bring-up ends the run with nothing enabled and no final states."""
    if fifo_permitted():
        wait_until_cycling(proc, timeout)
        time.sleep(2.0 if VM else 0.5)
        return
    _wait_for_streaming(proc, started, timeout)
    time.sleep(fallback_s)


def test_sigterm_demo_is_a_controlled_stop(tmp_path):
    """``woodctl demo --out DIR --json FILE``, SIGTERM while streaming: 130, report, log and figure."""
    env = dict(os.environ, MPLBACKEND="Agg")
    rep = tmp_path / "report.json"
    out_dir = tmp_path / "demo"
    proc = subprocess.Popen([PY, "-m", "woodctl.cli", "demo", "--out", str(out_dir), "--json", str(rep)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    # plan.json is written just before the drives start; bring-up (drive start, SDO, enable) 1-3 s here
    _wait_into_stream(proc, lambda: (out_dir / "plan.json").exists(), 10.0 if VM else 4.0, 600 if VM else 60)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=600 if VM else 60)
    assert proc.returncode == 130, (stdout, stderr)
    r = json.loads(rep.read_text())
    assert r["exit_reason"] == "interrupted"
    assert r["faults"][0]["kind"] == "sigterm"
    assert all(j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for j in r["joints"]), r["joints"]
    assert r["log_path"] == str(out_dir / "frames.blf")
    assert_log_complete(r)
    assert (out_dir / "tracking.png").stat().st_size > 10_000
    assert "Traceback" not in stderr and stderr.strip().count("\n") == 0, stderr
    # the tracking history goes on through the stop ramp until standstill
    assert "stream_start_s" in r["info"]


@pytest.mark.socketcan
@pytest.mark.skipif(not HAS_VCAN, reason="no SocketCAN interface vcan0 (make hil-vcan provides one)")
def test_sigterm_stream_on_vcan0(full_plan, paper_task, tmp_path):
    """``woodctl stream`` as its own process against drives in another: SIGTERM -> 130 after a stop."""
    cyc = cycle_s(2.0)
    plan_path = tmp_path / "plan.json"
    full_plan.to_json(plan_path)                       # 7.5 s: long enough to be interrupted while streaming
    rep = tmp_path / "report.json"
    log = tmp_path / "frames.blf"
    sim = start_drives_process("socketcan", paper_task, cyc)
    try:
        # the drives here are simulated on this host: ride through its freezes as the rig does
        proc = subprocess.Popen([PY, "-m", "woodctl.cli", "stream", str(plan_path), "--task", str(PAPER_TASK),
                                 "--interface", "socketcan", "--channel", "vcan0", "--bitrate", "0",
                                 "--cycle-ms", f"{cyc * 1e3:g}", "--log", str(log), "--report", str(rep),
                                 "--ride-through-ms", f"{FREEZE_S * 1e3:g}"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        # the log's temporary file is created when the bus opens, before the bring-up
        _wait_into_stream(proc, lambda: any(tmp_path.glob(".frames.*.blf")), 6.0 if VM else 2.0, 600 if VM else 60)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=600 if VM else 60)
    finally:
        sim.stop()
    assert proc.returncode == 130, (stdout, stderr)
    r = json.loads(rep.read_text())
    assert r["exit_reason"] == "interrupted" and r["faults"][0]["kind"] == "sigterm"
    assert all(j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for j in r["joints"]), r["joints"]
    assert_log_complete(r)
