"""HIL: plans streamed to simulated CiA 402 drives and tracked (localcan always, vcan0 when present).

Timing requirements (zero missed cycles, no cycle later than half a cycle, lateness p99 <= 100 us, the
estimated peaks within 1.02 v_max / 1.05 a_max) are asserted in the two full-plan tests only, on localcan
outside the VM, under the one per-deadline rule of ``_hil.py`` (:func:`_hil.assert_timing`): a requirement
not met is an expected failure only when each offending deadline overlaps a stall of the control loop's
probe on the loop's CPU.  The other tests check functional outcomes.  No run is repeated.
"""

from __future__ import annotations

import pytest

from _hil import (PAPER_TASK, SHORT_TASK, VM, ControlLoop, assert_log_complete, assert_timing, cycle_s, judge,
                  vm_silence_excuse)

FINAL_ERROR_MAX = 1e-5          # m or rad, after settling
#: estimated peaks against the limits (not asserted in the emulated VM, see _peaks_unmet)
V_FACTOR, A_FACTOR = 1.02, 1.05
LATENESS_P99_US = 100.0


def _check_tracking(report: dict) -> None:
    """The functional outcome: completed, settled, moved, disabled in order (the estimated peaks: _peaks_unmet)."""
    assert report["exit_reason"] == "completed", report["faults"]
    assert report["faults"] == [] and report["stop_latency_s"] is None
    for j in report["joints"]:
        assert j["final_error"] <= FINAL_ERROR_MAX, j
        if not VM:
            assert j["max_est_velocity"] > 0.1 * j["v_max"] or j["name"] == "X", j   # it did move
        assert j["final_state"] == "SWITCH_ON_DISABLED", j       # disabled in order at the end
    assert report["cpu_us_per_cycle"]["p50"] is not None and report["cpu_us_per_cycle"]["p50"] > 0


def _peaks_unmet(report: dict) -> str | None:
    """Estimated peaks over 1.02 v_max / 1.05 a_max, named; None when within.  They depend on the feedback's
    timing (a late TPDO; over a SYNC gap the monitor predicts in wall time while the drive steps once per
    SYNC), so they are a timing requirement: asserted with the timing, excused only by excused events."""
    over = [f"{j['name']} v {j['max_est_velocity'] / j['v_max']:.3f} a {j['max_est_acceleration'] / j['a_max']:.3f}"
            for j in report["joints"]
            if j["max_est_velocity"] > V_FACTOR * j["v_max"] or j["max_est_acceleration"] > A_FACTOR * j["a_max"]]
    return f"estimated peaks over the limits ({', '.join(over)} x limit)" if over else None


def _timing_line(report: dict) -> str:
    lat, cpu = report["lateness_us"], report["cpu_us_per_cycle"]
    return (f"{report['cycle_s'] * 1e3:g} ms: {report['cycles']} cycles, missed {report['missed_cycles']}, "
            f"lateness p50/p99/max {lat['p50']:.1f}/{lat['p99']:.1f}/{lat['max']:.1f} us, "
            f"CPU/cycle p50/p99 {cpu['p50']:.1f}/{cpu['p99']:.1f} us, late TPDOs {report['tpdo_late']}, "
            f"host freezes {len(report['host_freezes'])}")


def _assert_timing(out, ctl: ControlLoop) -> None:
    """The timing requirements under the per-deadline rule; the estimated peaks over their limits are excused
    only when the rule excused events (SYNC gaps the host made) and found none without evidence."""
    r = out.report
    cpu = (r["info"].get("realtime", {}).get("affinity") or [None])[0]      # the loop's CPU
    line = _timing_line(r)
    print("\n  timing " + line + " | " + judge(out.loop, ctl, cpu, r["lateness_us"]["p99"], LATENESS_P99_US)[2])
    peaks = _peaks_unmet(r)
    if peaks:
        unexcused, excused, figures = judge(out.loop, ctl, cpu, r["lateness_us"]["p99"], LATENESS_P99_US)
        assert excused and not unexcused, f"{peaks}, and no excused event explains it | {figures} | {line}"
    assert_timing(out.loop, ctl, cpu, r["lateness_us"]["p99"], LATENESS_P99_US, line)


def _stream_full(rig, full_plan, paper_task, cyc):
    with ControlLoop() as ctl:
        out = rig.run(full_plan, paper_task, PAPER_TASK, cyc)
    assert not isinstance(out, Exception), out
    if out.exit_code != 0 and (why := vm_silence_excuse(out.report)):  # the emulated VM only, from the log
        pytest.xfail(f"exit {out.exit_code}, first detection {out.report['faults'][0]['kind']}: {why}")
    assert out.exit_code == 0, (out.report["faults"], ctl.describe())
    return out, ctl


def test_full_plan_streamed_and_tracked(rig, full_plan, paper_task, capsys):
    """The default plan (GoldS-PSO, sync) at 2 ms: tracked, settled, logged; timing on localcan."""
    cyc = cycle_s(2.0)
    out, ctl = _stream_full(rig, full_plan, paper_task, cyc)
    r = out.report
    _check_tracking(r)
    frames = assert_log_complete(r)
    from woodctl.bus.drive.brake import end_sequence_problems
    assert end_sequence_problems(frames, r["info"]["nodes"], r["info"]["timeouts"]["brake_delay_s"]) == []
    syncs = sum(1 for f in frames if f.arbitration_id == 0x80)
    assert syncs == r["cycles"]
    if rig.bus == "localcan" and not VM:
        with capsys.disabled():
            _assert_timing(out, ctl)


@pytest.mark.rt1ms  # `make timing`: the 1 ms requirement under the per-deadline rule (docs/results.md, issue 22)
def test_full_plan_at_1ms(full_plan, paper_task, tmp_path, capsys):
    """The default plan at 1 ms on localcan (no bit rate: no load check)."""
    from _hil import Rig
    if VM:
        pytest.skip("1 ms cycles are not meaningful in the emulated VM")
    rig = Rig("localcan", tmp_path)
    out, _, ctl = _stream_full(rig, full_plan, paper_task, 1e-3)
    r = out.report
    _check_tracking(r)
    assert_log_complete(r)
    with capsys.disabled():
        _assert_timing(out, ctl)


def test_short_plan_tracked_with_report_file(rig, short_plan, short_task, tmp_path):
    """A short plan; the report written to a file has the report's fields, exactly."""
    import json
    rep = tmp_path / "report.json"
    out = rig.run(short_plan, short_task, SHORT_TASK, cycle_s(2.0), report_path=str(rep))
    assert not isinstance(out, Exception), out
    assert out.exit_code == 0, out.report["faults"]
    r = json.loads(rep.read_text())
    required = {"cycle_s", "cycles", "missed_cycles", "tpdo_late", "lateness_us", "cpu_us_per_cycle", "frames_sent",
                "frames_received", "log_path", "log_frames", "faults", "stop_latency_s", "stop_kind", "host_freezes",
                "exit_reason", "joints", "stop_duration_s", "operator"}
    assert required <= set(r)
    assert set(r["lateness_us"]) == {"p50", "p99", "max"}
    assert set(r["cpu_us_per_cycle"]) == {"p50", "p99"}
    for h in r["host_freezes"]:
        assert set(h) == {"time_s", "ms", "steal_ms", "cpus"}
    for j in r["joints"]:
        assert set(j) == {"name", "node", "final_error", "max_following_error", "max_est_velocity",
                          "max_est_acceleration", "v_max", "a_max", "final_state", "stop_path_deviation"}
    _check_tracking(r)
    assert_log_complete(r)
