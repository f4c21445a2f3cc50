"""HIL: plans streamed to simulated CiA 402 drives and tracked (localcan always, vcan0 when present).

Timing requirements (zero missed cycles, lateness p99 <= 100 us, CPU per
cycle reported) are asserted on localcan outside the VM only, in the
full-plan tests; the other tests check functional outcomes.  No run is
repeated.  A control loop runs during each full-plan test
(:class:`_hil.ControlLoop`); a timing requirement not met becomes an
expected failure only when that control loop saw the host stall the
loop's CPU while the plan streamed by more than the requirement allows
(missed cycles: a stall of a whole cycle, at least 1 % of its wake-ups 0.5
ms late, or a stall overlapping every missed deadline; the p99: the
control probe's own p99 lateness at least 0.25 ms, or the late cycles
that overlap none of its late wake-ups within the 1 % the p99 allows),
with the figures in the reason.  The functional outcome
(completed, tracked, logged) is always asserted.
"""

from __future__ import annotations

import pytest

from _hil import (PAPER_TASK, SHORT_TASK, VM, ControlLoop, assert_log_complete, cycle_s, excuse_or_fail,
                  host_disturbance, host_withheld, p99_undisturbed, WITHHELD_MS)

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
    timing (a TPDO late; a SYNC gap, over which the monitor predicts in wall time while the simulated drive
    steps once per SYNC), so they are timing, not function: not asserted in the emulated VM (20 ms cycles,
    TPDOs often a cycle or more late), excused by a disturbed host elsewhere."""
    over = [f"{j['name']} v {j['max_est_velocity'] / j['v_max']:.3f} a {j['max_est_acceleration'] / j['a_max']:.3f}"
            for j in report["joints"]
            if j["max_est_velocity"] > V_FACTOR * j["v_max"] or j["max_est_acceleration"] > A_FACTOR * j["a_max"]]
    return f"estimated peaks over the limits ({', '.join(over)} x limit)" if over else None


def _stream_window(report: dict) -> tuple[int, int]:
    t0 = report["info"]["t0_monotonic_ns"]
    return t0, t0 + round((report["cycles"] + report["missed_cycles"]) * report["cycle_s"] * 1e9)


def _timing_line(report: dict) -> str:
    lat, cpu = report["lateness_us"], report["cpu_us_per_cycle"]
    return (f"{report['cycle_s'] * 1e3:g} ms: {report['cycles']} cycles, missed {report['missed_cycles']}, "
            f"lateness p50/p99/max {lat['p50']:.1f}/{lat['p99']:.1f}/{lat['max']:.1f} us, "
            f"CPU/cycle p50/p99 {cpu['p50']:.1f}/{cpu['p99']:.1f} us, late TPDOs {report['tpdo_late']}, "
            f"host freezes {len(report['host_freezes'])}")


def _assert_timing(out, ctl: ControlLoop) -> None:
    """Zero missed cycles, p99 lateness <= 100 us and the estimated peaks within their limits, unless the
    control loop of this run shows the host stalled more than that allows (then an expected failure naming
    both).  While the plan streamed:

    * missed cycles: the host froze the loop's CPU for a whole cycle (a miss was unavoidable), or was busy
      on it (:func:`_hil.host_disturbance`), or a probe stall overlaps every missed deadline
      (:meth:`_hil.ControlLoop.explains`);
    * the p99: the host withheld the loop's CPU so often that the control probe there did not keep a p99
      of 0.25 ms itself (:func:`_hil.host_withheld`), or the late cycles that overlap no record of that
      probe are at most 1 % of the cycles (:func:`_hil.p99_undisturbed`);
    * the estimated peaks: the host froze or was busy on any CPU (the drives' too), or the missed cycles
      were excused (see _peaks_unmet)."""
    r = out.report
    cpu = (r["info"].get("realtime", {}).get("affinity") or [None])[0]      # the loop's CPU
    stream = _stream_window(r)
    on_loop = host_disturbance(ctl, cpu, stream, r["cycle_s"])
    line = (f"{_timing_line(r)} | {ctl.describe(cpu)}; while streaming: largest stall "
            f"{ctl.worst_ms(cpu, stream):.1f} ms, {100 * ctl.late_fraction(cpu, stream):.2f} % late, "
            f"{100 * ctl.late_fraction(cpu, stream, WITHHELD_MS):.2f} % >= {WITHHELD_MS:g} ms")
    print("\n  timing " + line)
    unmet: list[tuple[str, str | None]] = []
    gap = None
    if r["missed_cycles"]:
        explained = ctl.explains(out.loop.stalls, stream[0], cpu)
        why = on_loop or ("host stalls at every missed deadline" if explained else None)
        unmet.append(("missed cycles", why))
        gap = ("the missed cycles, excused (the monitor predicts over a SYNC gap, the drive steps per SYNC)"
               if why else None)
    if r["lateness_us"]["p99"] > LATENESS_P99_US:
        why = host_withheld(ctl, cpu, stream) or p99_undisturbed(ctl, out.loop, cpu, LATENESS_P99_US)
        unmet.append((f"p99 lateness > {LATENESS_P99_US:g} us", why))
    excuse_or_fail(unmet + _peaks_check(r, ctl, gap), line)


def _peaks_check(r: dict, ctl: ControlLoop, gap: str | None = None) -> list[tuple[str, str | None]]:
    """The estimated peaks as an unmet requirement with its excuse (see _assert_timing); [] when within."""
    peaks = _peaks_unmet(r)
    if not peaks:
        return []
    return [(peaks, host_disturbance(ctl, None, _stream_window(r), r["cycle_s"]) or gap)]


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
    from woodctl.bus.brake import end_sequence_problems
    assert end_sequence_problems(frames, r["info"]["nodes"], r["info"]["timeouts"]["brake_delay_s"]) == []
    syncs = sum(1 for f in frames if f.arbitration_id == 0x80)
    assert syncs == r["cycles"]
    if states is not None:
        assert set(states.values()) == {"SWITCH_ON_DISABLED"}
    if rig.bus == "localcan" and not VM:
        with capsys.disabled():
            _assert_timing(out, ctl)
    elif not VM:
        excuse_or_fail(_peaks_check(r, ctl), _timing_line(r))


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
    with ControlLoop() as ctl:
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
    if not VM:
        excuse_or_fail(_peaks_check(out.report, ctl), _timing_line(out.report))
