"""HIL: plans streamed to simulated CiA 402 drives and tracked (localcan always, vcan0 when present).

Timing requirements (zero missed cycles, lateness p99 <= 100 us, CPU per
cycle reported) are asserted on localcan outside the VM only, in the
full-plan tests; the other tests check functional outcomes.  No run is
repeated.  A control loop runs during each full-plan test
(:class:`_hil.ControlLoop`); a timing requirement not met becomes an
expected failure only when that control loop saw the host stall the
loop's CPU while the plan streamed by more than the requirement allows
(missed cycles: a stall of a whole cycle, at least 1 % of its wake-ups 0.5
ms late, or a stall overlapping every missed deadline; the p99: at least
1 % of its wake-ups 0.5 ms late), with the figures in the reason.  The functional outcome
(completed, tracked, logged) is always asserted.
"""

from __future__ import annotations

import pytest

from _hil import PAPER_TASK, SHORT_TASK, VM, ControlLoop, assert_log_complete, cycle_s

FINAL_ERROR_MAX = 1e-5          # m or rad, after settling
#: estimated peaks against the limits (not asserted in the emulated VM, see _check_tracking)
V_FACTOR, A_FACTOR = 1.02, 1.05
LATENESS_P99_US = 100.0
#: the control probe stalled (>= 0.5 ms) at this fraction of its 1 ms wake-ups or more: the host is busy
HOST_BUSY_FRACTION = 0.01


def _check_tracking(report: dict) -> None:
    assert report["exit_reason"] == "completed", report["faults"]
    assert report["faults"] == [] and report["stop_latency_s"] is None
    for j in report["joints"]:
        assert j["final_error"] <= FINAL_ERROR_MAX, j
        if not VM:
            # the estimates depend on TPDO timing: in the emulated VM (20 ms cycles, Python 20-50x slower,
            # TPDOs often a cycle or more late) they are timing, not function, and are not asserted
            assert j["max_est_velocity"] <= V_FACTOR * j["v_max"], j
            assert j["max_est_acceleration"] <= A_FACTOR * j["a_max"], j
            assert j["max_est_velocity"] > 0.1 * j["v_max"] or j["name"] == "X", j   # it did move
        assert j["final_state"] == "SWITCH_ON_DISABLED", j       # disabled in order at the end
    assert report["cpu_us_per_cycle"]["p50"] is not None and report["cpu_us_per_cycle"]["p50"] > 0


def _timing_line(report: dict) -> str:
    lat, cpu = report["lateness_us"], report["cpu_us_per_cycle"]
    return (f"{report['cycle_s'] * 1e3:g} ms: {report['cycles']} cycles, missed {report['missed_cycles']}, "
            f"lateness p50/p99/max {lat['p50']:.1f}/{lat['p99']:.1f}/{lat['max']:.1f} us, "
            f"CPU/cycle p50/p99 {cpu['p50']:.1f}/{cpu['p99']:.1f} us, late TPDOs {report['tpdo_late']}, "
            f"host freezes {len(report['host_freezes'])}")


def _assert_timing(out, ctl: ControlLoop) -> None:
    """Zero missed cycles and p99 lateness <= 100 us, unless the control loop of this run shows the host
    stalled more than that allows (then an expected failure naming both).

    While the plan streamed, on the loop's CPU: the host *froze* it (the control loop's probe woke a whole
    cycle late: a missed cycle was unavoidable), or was *busy* (that probe stalled at >= 1 % of its wake-ups:
    it takes the CPU in slices the 1 ms probes do not all see), or *stalled at every missed deadline* (a
    probe stall overlapping each, :meth:`_hil.ControlLoop.explains`).  The p99: a busy host."""
    r = out.report
    cpu = (r["info"].get("realtime", {}).get("affinity") or [None])[0]      # the loop's CPU
    t0 = r["info"]["t0_monotonic_ns"]
    stream = (t0, t0 + round((r["cycles"] + r["missed_cycles"]) * r["cycle_s"] * 1e9))
    frac, worst = ctl.late_fraction(cpu, stream), ctl.worst_ms(cpu, stream)
    line = (f"{_timing_line(r)} | {ctl.describe(cpu)}; while streaming: largest stall {worst:.1f} ms, "
            f"{100 * frac:.2f} % late")
    print("\n  timing " + line)
    busy = frac >= HOST_BUSY_FRACTION
    if r["missed_cycles"]:
        if worst >= r["cycle_s"] * 1e3:
            pytest.xfail("host froze the loop's CPU for a cycle: " + line)
        if busy:
            pytest.xfail("host busy: " + line)
        if ctl.explains(out.loop.stalls, t0, cpu):
            pytest.xfail("host stalls at every missed deadline: " + line)
    assert r["missed_cycles"] == 0, line
    if r["lateness_us"]["p99"] > LATENESS_P99_US and busy:
        pytest.xfail("host busy: " + line)
    assert r["lateness_us"]["p99"] <= LATENESS_P99_US, line


def _stream_full(rig, full_plan, paper_task, cyc):
    with ControlLoop() as ctl:
        out, states = rig.run(full_plan, paper_task, PAPER_TASK, cyc)
    assert not isinstance(out, Exception), out
    assert out.exit_code == 0, (out.report["faults"], ctl.describe())
    return out, states, ctl


def test_full_plan_streamed_and_tracked(rig, full_plan, paper_task, capsys):
    """The default plan (GoldS-PSO, sync) at 2 ms: tracked, settled, logged; timing on localcan."""
    cyc = cycle_s(2.0)
    out, states, ctl = _stream_full(rig, full_plan, paper_task, cyc)
    r = out.report
    _check_tracking(r)
    frames = assert_log_complete(r)
    syncs = sum(1 for f in frames if f.arbitration_id == 0x80)
    assert syncs == r["cycles"]
    if states is not None:
        assert set(states.values()) == {"SWITCH_ON_DISABLED"}
    if rig.bus == "localcan" and not VM:
        with capsys.disabled():
            _assert_timing(out, ctl)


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
    out, _ = rig.run(short_plan, short_task, SHORT_TASK, cycle_s(2.0), report_path=str(rep))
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
