"""HIL: operator controls on the default plan (GoldS-PSO, sync, 7.48 s) streamed to simulated drives.

Feed hold and resume, feed override and the stop along the path, scripted by the demo's injections
(``hold:at=T``, ``resume:at=T``, ``override:at=T:r=R``, ``sigint:at=T``; seconds after streaming starts),
on localcan (always) and vcan0 (when present).  References: the plan's end (final position), the limits
(estimated peaks during the ramps), a standalone replay of the path clock with the same commands (when tau
reaches the plan's end), the streaming phase's own following error (the deviation during the stop), and the
heartbeat timeout (the quick stop).  Figures go to the test's folder (``tracking-*.png``).  No run is
repeated.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from _hil import PAPER_TASK, VM, assert_controlled_stop, assert_log_complete, cycle_s, vm_silence_excuse

V_FACTOR, A_FACTOR = 1.02, 1.05
FINAL_ERROR_MAX = 1e-5


def _run(rig, plan, task, inject):
    from woodctl.commands.demo import operator_events
    from woodctl.sim.faults import parse_injects
    cyc = cycle_s(2.0)
    events = operator_events(parse_injects(list(inject)))
    out = rig.run(plan, task, PAPER_TASK, cyc, inject=list(inject), operator_events=events)
    assert not isinstance(out, Exception), out
    return out, cyc


def _figure(out, plan, task, tmp_path, name):
    from woodctl.plot import plot_tracking
    r = out.report
    hist = dict(out.history)
    hist["stream_start_s"] = r["info"]["stream_start_s"]
    return plot_tracking(plan, hist, list(task.can.counts_per_unit), tmp_path / f"tracking-{name}.png",
                         faults=r["faults"], intervals=[tuple(iv) for iv in r["operator"]["intervals"]],
                         stop_latency_s=r["stop_latency_s"])


def _ramp_peaks(out, task):
    """Largest |v_est| / v_max and |a_est| / a_max per joint while the rate is not 1 (ramps and the hold)."""
    h = out.history
    s = (h["t"] >= 0) & (h["rate"] != 1.0)
    v = np.abs(h["v_est"][s]).max(axis=0) / [j.v_max for j in task.joints]
    a = np.abs(h["a_est"][s]).max(axis=0) / [j.a_max for j in task.joints]
    return v, a


def test_hold_and_resume_completes_at_the_plan_end(rig, full_plan, paper_task, tmp_path):
    out, cyc = _run(rig, full_plan, paper_task, ["hold:at=2.0", "resume:at=3.5"])
    r = out.report
    _vm_silence(out, 0)
    assert r["exit_reason"] == "completed" and r["stop_kind"] is None
    assert [e["command"] for e in r["operator"]["events"]] == ["hold", "resume"]
    assert r["operator"]["intervals"] == [[pytest.approx(2.0, abs=cyc), pytest.approx(3.5, abs=cyc), "hold"]]
    for j in r["joints"]:
        assert j["final_error"] <= FINAL_ERROR_MAX, j                    # at the plan's end
        assert j["final_state"] == "SWITCH_ON_DISABLED", j
    h = out.history
    held = (h["rate"] == 0.0) & (h["t"] > 2.0) & (h["t"] < 3.5)
    assert held.sum() * cyc > 0.2, held.sum()                            # it reached standstill before 3.5
    tau_held = h["tau"][held]
    assert np.ptp(tau_held) == 0.0 and 0 < tau_held[0] < full_plan.total_time   # tau stays; resume from it
    t_held = h["t"][held]
    late = held & (h["t"] >= t_held[-1] - 0.1)                          # the last 100 ms of the hold
    v_tail = np.abs(h["v_est"][late]).max(axis=0)
    vmax = np.array([j.v_max for j in paper_task.joints])
    print(f"\n  hold: {held.sum() * cyc:.3f} s at rate 0, tau {tau_held[0]:.4f} s; |v_est| in its last 100 ms / "
          f"v_max: {np.round(v_tail / vmax, 6).tolist()}")
    if VM:
        # at the guest's 20 ms cycle the estimator settles over many more cycles than the 2 ms ones above: the
        # drives' own positions show standstill instead (average speed over the last 100 ms, same bound)
        cpu = np.asarray(paper_task.can.counts_per_unit, float)
        pos = h["actual_counts"][late] / cpu
        span = h["t"][late][-1] - h["t"][late][0]
        v_avg = np.ptp(pos, axis=0) / max(span, cyc)
        print(f"  drives' average speed over it / v_max: {np.round(v_avg / vmax, 6).tolist()}")
        assert (v_avg <= 1e-3 * vmax).all(), v_avg
    else:
        assert (v_tail <= 1e-3 * vmax).all(), v_tail                   # every axis settled to standstill
    if not VM:          # estimates depend on TPDO timing (see test_hil_stream)
        v, a = _ramp_peaks(out, paper_task)
        print(f"  ramps: peak |v_est| / v_max {np.round(v, 4).tolist()}, |a_est| / a_max {np.round(a, 4).tolist()}")
        assert (v <= V_FACTOR).all() and (a <= A_FACTOR).all(), (v, a)
        for j in r["joints"]:
            assert j["max_est_velocity"] <= V_FACTOR * j["v_max"] and \
                j["max_est_acceleration"] <= A_FACTOR * j["a_max"], j
    assert_log_complete(r)
    assert _figure(out, full_plan, paper_task, tmp_path, "hold").stat().st_size > 10_000


def _vm_silence(out, code: int) -> None:
    """The exit code; in the emulated VM a heartbeat loss with the drives silent in the log (the guest ran
    neither them nor the receive thread: :func:`_rig.vm_silence_excuse`) is an expected failure, after the
    controlled stop is asserted."""
    r = out.report
    if out.exit_code != code and (why := vm_silence_excuse(r)):
        assert_controlled_stop(r, None, "fault")
        assert_log_complete(r)
        pytest.xfail(f"exit {out.exit_code}, first detection {r['faults'][0]['kind']}: {why}")
    assert out.exit_code == code, r["faults"]


def test_override_half_completes_in_the_time_the_path_clock_predicts(rig, full_plan, paper_task, tmp_path):
    from woodctl.bus.motion.pathclock import PathClock
    out, cyc = _run(rig, full_plan, paper_task, ["override:at=1.0:r=0.5"])
    r = out.report
    _vm_silence(out, 0)
    # the prediction from tau: the clock replayed with the same command, one step per SYNC
    c = copy.copy(PathClock(full_plan, cyc))
    n = 0
    while not c.done:
        if n == round(1.0 / cyc):
            c.set_override(0.5)
        c.step()
        n += 1
    h = out.history
    t_end = h["t"][np.argmax(h["tau"] >= full_plan.total_time)]          # stream time when tau reached T
    rough = full_plan.total_time + (full_plan.total_time - 1.0)          # + the rest of the plan at half speed
    print(f"\n  override 0.5 at 1.0 s: tau reached T at {t_end:.3f} s, predicted {n * cyc:.3f} s "
          f"(plan {full_plan.total_time:.3f} s; all of the rest at 0.5 would be {rough:.3f} s)")
    assert abs(t_end - n * cyc) <= 2 * cyc, (t_end, n * cyc)
    assert full_plan.total_time < t_end < rough
    for j in r["joints"]:
        assert j["final_error"] <= FINAL_ERROR_MAX and j["final_state"] == "SWITCH_ON_DISABLED", j
    if not VM:
        v, a = _ramp_peaks(out, paper_task)
        assert (v <= V_FACTOR).all() and (a <= A_FACTOR).all(), (v, a)
    assert_log_complete(r)
    _figure(out, full_plan, paper_task, tmp_path, "override")


def test_sigint_is_a_stop_along_the_path(rig, full_plan, paper_task, tmp_path):
    from woodctl.cia402 import profile as cia402
    out, cyc = _run(rig, full_plan, paper_task, ["sigint:at=2.5"])
    r = out.report
    _vm_silence(out, 130)
    assert r["exit_reason"] == "interrupted" and r["faults"][0]["kind"] == "sigint"
    if r["stop_kind"] != "path":       # still a controlled stop: every drive disabled, the log complete
        assert all(j["final_state"] == "SWITCH_ON_DISABLED" for j in r["joints"]), r["joints"]
        assert_log_complete(r)
        overrun = [f for f in r["faults"] if f["kind"] == "path-stop-overrun"]
        if VM and overrun:      # the emulated VM: TPDOs cycles late, standstill read late (not timing-free there)
            pytest.xfail(f"emulated VM: {overrun[0]['detail']}; {r['tpdo_late']} late TPDOs")
    assert r["stop_kind"] == "path", (r["stop_kind"], r["faults"])
    assert r["stop_duration_s"] <= r["info"]["path_clock"]["stop_bound_s"]
    cpu = list(paper_task.can.counts_per_unit)
    lines = []
    for j, c in zip(r["joints"], cpu):
        assert j["final_state"] == "SWITCH_ON_DISABLED", j
        lines.append(f"{j['name']} {j['stop_path_deviation']:.3g} / {j['max_following_error']:.3g}")
        # the deviation during the stop within twice the streaming phase's own following error (plus the
        # two counts of rounding a position to counts twice)
        assert j["stop_path_deviation"] <= 2 * j["max_following_error"] + 2 / c, j
    dev = max(j["stop_path_deviation"] for j in r["joints"])
    fe = max(j["max_following_error"] for j in r["joints"])
    print(f"\n  path stop {r['stop_duration_s']:.3f} s (bound {r['info']['path_clock']['stop_bound_s']:.3f} s); "
          f"deviation / streaming following error: {', '.join(lines)}; largest {dev:.3g} <= 2 x {fe:.3g}")
    assert dev <= 2 * fe
    frames = assert_log_complete(r)
    qs = cia402.CONTROLWORD[cia402.Command.QUICK_STOP]
    rpdo = {cia402.rpdo1_cob_id(j["node"]) for j in r["joints"]}
    assert not [f for f in frames
                if not f.is_rx and f.arbitration_id in rpdo and cia402.unpack_rpdo(bytes(f.data))[0] == qs]
    from woodctl.bus.drive.brake import end_sequence_problems      # the brake-safe end after the path stop
    assert end_sequence_problems(frames, r["info"]["nodes"], r["info"]["timeouts"]["brake_delay_s"]) == []
    tau = out.history["tau"]
    assert np.all(np.diff(tau) >= 0) and tau[-1] < full_plan.total_time
    _figure(out, full_plan, paper_task, tmp_path, "sigint")


def test_heartbeat_loss_is_still_the_quick_stop(rig, full_plan, paper_task):
    out, cyc = _run(rig, full_plan, paper_task, ["heartbeat-loss:node=3:at=2.5"])
    r = out.report
    assert out.exit_code == 4, r["faults"]
    assert r["faults"][0]["kind"] == "heartbeat-loss" and r["faults"][0]["node"] == 3
    assert r["stop_kind"] == "quick" and not r["info"].get("path_stop_escalated")
    hb_timeout = r["info"]["heartbeat_timeout_ms"] * 1e-3
    print(f"\n  heartbeat loss: stop latency {r['stop_latency_s'] * 1e3:.1f} ms "
          f"(limit {1e3 * (hb_timeout + 2 * cyc):.0f} ms)")
    if not VM:
        assert r["stop_latency_s"] <= hb_timeout + 2 * cyc, r["stop_latency_s"]
    assert all(j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for j in r["joints"])
    assert_log_complete(r)
    assert math.isfinite(r["stop_latency_s"])


def test_sigusr1_toggles_hold_and_resume_in_the_demo(tmp_path):
    """``woodctl demo`` as its own process (stdin not a terminal): SIGUSR1 holds, the next one resumes."""
    import json
    import os
    import signal
    import subprocess
    import time

    from _hil import PY, ROOT, fifo_permitted, wait_until_cycling
    if VM:
        pytest.skip("timed signals into a 20-50x slower guest")
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO not permitted: the test sees the stream start by the loop's priority")
    rep = tmp_path / "r.json"
    out_dir = tmp_path / "demo"
    proc = subprocess.Popen([PY, "-m", "woodctl.cli", "demo", "--out", str(out_dir), "--json", str(rep)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=dict(os.environ, MPLBACKEND="Agg"))
    wait_until_cycling(proc, 60)
    time.sleep(0.5)                     # past the enable steps, into the stream
    proc.send_signal(signal.SIGUSR1)
    time.sleep(2.5)
    proc.send_signal(signal.SIGUSR1)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, (stdout[-2000:], stderr)
    r = json.loads(rep.read_text())
    assert [e["command"] for e in r["operator"]["events"]] == ["hold", "resume"], r["operator"]
    (a, b, kind), = r["operator"]["intervals"]
    assert kind == "hold" and b - a == pytest.approx(2.5, abs=0.3)
    assert all(j["final_error"] <= FINAL_ERROR_MAX for j in r["joints"]), r["joints"]
    assert stderr == "", stderr         # no live status and no key help without a terminal
    assert (out_dir / "tracking.png").stat().st_size > 10_000
