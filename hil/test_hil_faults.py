"""HIL: every fault injection ends in a controlled stop; a short executor stall is ridden through.

Each run streams the short test plan; the fault is injected at 1 s (drive
faults: 1 s after the drive entered OPERATION_ENABLED, counted in SYNCs;
sigint and master-stall: 1 s after streaming starts).  Checked: exit code
(4, or 130 for a signal), the fault in the report with node, time and kind,
every drive's final state QUICK_STOP_ACTIVE or SWITCH_ON_DISABLED (in the
report), the stop latency, the kind of stop (a drive-side fault: the quick
stop in the very next cycle; a master-side one with healthy drives: the stop
along the path, no QUICK_STOP ever sent, or, when a drive fails during it,
the quick stop), and a complete frame log.
The rig rides through host freezes up to ``FREEZE_S`` (0.25 s): a host freeze
shorter than that trips no watchdog on either side, so it cannot change which
fault comes first or which stop follows; a drive fault must outlast it to be
one (``tpdo-drop`` drops TPDOs for twice ``FREEZE_S``).  Timing is not asserted
here (``test_hil_stream.py`` does).  No run is repeated.  In the emulated VM a first detection that is a heartbeat
loss, where the log shows the drives' process silent for the consumer
timeout (less one producer period) while the executor went on, is an
expected failure with those figures (:func:`_rig.vm_silence_excuse`); so is a
path stop that overran its bound there (TPDOs come cycles late); the
controlled stop is asserted first.
"""

from __future__ import annotations

import pytest

import math

from _hil import FREEZE_S, SHORT_TASK, VM, assert_controlled_stop, assert_log_complete, cycle_s, vm_silence_excuse

_BELOW, _ABOVE = int(FREEZE_S * 500), int(FREEZE_S * 2000)      # master stalls: half and twice the ride-through
_Q, _PQ = {"quick"}, {"path", "quick"}
_DROP = math.ceil(2 * FREEZE_S / cycle_s(2.0))       # TPDOs dropped: twice the ride-through
# spec, exit code, kinds that may be the first detection, node, the stops it may end in.  tpdo-drop: the drive
# is silent 2 x FREEZE_S, the path stop falls back to the quick stop after two stale limits (2 x (FREEZE_S +
# margin)): a TPDO late by a few cycles decides; sync-loss: the drive's SYNC watchdog faults it during the path
# stop; master-stall: the stall of 2 x FREEZE_S outlasts the drives' SYNC watchdog (FREEZE_S + 30 ms), they
# fault while the path stop starts.
CASES = [
    ("heartbeat-loss:node=3:at=1.0", 4, {"heartbeat-loss"}, 3, _Q),
    ("emcy:node=2:at=1.0", 4, {"emcy", "drive-fault"}, 2, _Q),
    ("emcy:node=4:at=1.0:code=0x2310", 4, {"emcy", "drive-fault"}, 4, _Q),
    ("stall:node=1:at=1.0", 4, {"following-error", "emcy", "drive-fault", "not-following"}, 1, _Q),
    (f"tpdo-drop:node=4:at=1.0:k={_DROP}", 4, {"tpdo-stale"}, 4, _PQ),
    ("sync-loss:node=2:at=1.0", 4, {"tpdo-stale", "emcy", "drive-fault"}, 2, _PQ),
    ("sigint:at=1.0", 130, {"sigint"}, None, {"path"}),
    (f"master-stall:at=1.0:ms={_ABOVE}", 4, {"missed-cycles"}, None, _PQ),
]
#: first faults after which the executor stops along the path when every drive is healthy
PATH_KINDS = {"sigint", "sigterm", "operator-stop", "missed-cycles", "tpdo-stale", "send-error"}


@pytest.mark.parametrize("spec,code,kinds,node,stop_kinds", CASES,
                         ids=[c[0].split(":")[0] + ("-code" if "code=" in c[0] else "") for c in CASES])
def test_fault_injection_controlled_stop(rig, short_plan, short_task, spec, code, kinds, node, stop_kinds):
    cyc = cycle_s(2.0)
    out = rig.run(short_plan, short_task, SHORT_TASK, cyc, inject=[spec])
    assert not isinstance(out, Exception), out
    r = out.report
    assert out.exit_code == code, (r["exit_reason"], r["faults"])
    assert_controlled_stop(r, "interrupted" if code == 130 else "fault")
    first = r["faults"][0]
    if first["kind"] not in kinds and (why := vm_silence_excuse(r)):
        pytest.xfail(f"first detection {first['kind']} (expected {'/'.join(sorted(kinds))}): {why}")
    assert first["kind"] in kinds, r["faults"]
    assert first["node"] == node, r["faults"]
    # detected after the injection (the plan starts streaming within a few cycles of OPERATION_ENABLED)
    assert first["time_s"] >= 0.9, r["faults"]
    frames = assert_log_complete(r)
    overrun = [f for f in r["faults"] if f["kind"] == "path-stop-overrun"]
    if r["stop_kind"] not in stop_kinds and VM and overrun:  # as test_hil_operator: in the emulated VM TPDOs come
        pytest.xfail(f"emulated VM: {overrun[0]['detail']}; {r['tpdo_late']} late TPDOs")  # cycles late (timing)
    assert r["stop_kind"] in stop_kinds, (r["stop_kind"], r["faults"])
    if first["kind"] not in PATH_KINDS:
        _check_quick_stop_next_cycle(frames, r, short_task)
    elif r["stop_kind"] == "path":
        _check_path_stop(frames, r)
    else:       # a drive was unhealthy at the first fault, or failed during the path stop: QUICK_STOP to all
        assert any(f["kind"] not in PATH_KINDS for f in r["faults"][1:]), r["faults"]
        _check_quick_stop_sent(frames, r)
    hb_timeout = r["info"]["heartbeat_timeout_ms"] * 1e-3
    if spec.startswith("heartbeat-loss"):
        if not VM:      # a timing bound: in the emulated VM TPDOs can be late by much more than a cycle
            assert r["stop_latency_s"] <= hb_timeout + 2 * cyc, r["stop_latency_s"]
        # the loss is seen within the consumer timeout (+ one producer period, + scheduling) of the injection
        stream0 = r["info"]["stream_start_s"]
        slack = 1.0 if VM else 0.05
        assert first["time_s"] - stream0 - 1.0 <= hb_timeout + r["info"]["heartbeat_ms"] * 1e-3 + slack
    if spec.startswith("master-stall"):
        assert r["missed_cycles"] >= _ABOVE * 1e-3 / cyc - 2 and "ridden through" in first["detail"], first


def test_master_stall_below_the_ride_through_completes(rig, short_plan, short_task):
    """An executor stall of half the ride-through: the run completes, the stall is counted in the report."""
    cyc = cycle_s(2.0)
    out = rig.run(short_plan, short_task, SHORT_TASK, cyc, inject=[f"master-stall:at=1.0:ms={_BELOW}"])
    assert not isinstance(out, Exception), out
    r = out.report
    assert out.exit_code == 0, r["faults"]
    assert r["exit_reason"] == "completed" and r["faults"] == []
    assert r["missed_cycles"] >= int(_BELOW * 1e-3 / cyc) - 1, r["missed_cycles"]
    assert any(s["ms"] >= _BELOW - 2e3 * cyc and s["cause"] == "own" for s in r["info"]["stalls"]), r["info"]["stalls"]
    assert all(j["final_state"] == "SWITCH_ON_DISABLED" and j["final_error"] <= 1e-5 for j in r["joints"]), \
        r["joints"]
    assert_log_complete(r)


def _rpdo_controlwords(frames, report) -> dict:
    from woodctl.cia402 import profile as cia402
    ids = {cia402.rpdo1_cob_id(j["node"]): j["node"] for j in report["joints"]}
    out: dict = {n: [] for n in ids.values()}
    for f in frames:
        if not f.is_rx and f.arbitration_id in ids:
            out[ids[f.arbitration_id]].append(cia402.unpack_rpdo(bytes(f.data))[0])
    return out


def _check_path_stop(frames, report) -> None:
    """A stop along the path: no QUICK_STOP ever sent, every drive disabled (transition 5 and the brake delay
    first), within the clock's bound."""
    from woodctl.cia402 import profile as cia402
    from woodctl.bus.drive.brake import end_sequence_problems
    qs = cia402.CONTROLWORD[cia402.Command.QUICK_STOP]
    for node, cws in _rpdo_controlwords(frames, report).items():
        assert qs not in cws, node
    info = report["info"]
    assert end_sequence_problems(frames, info["nodes"], info["timeouts"]["brake_delay_s"]) == []
    assert all(j["final_state"] == "SWITCH_ON_DISABLED" for j in report["joints"]), report["joints"]
    assert report["stop_duration_s"] <= report["info"]["path_clock"]["stop_bound_s"], report["stop_duration_s"]


def _check_quick_stop_sent(frames, report) -> None:
    from woodctl.cia402 import profile as cia402
    qs = cia402.CONTROLWORD[cia402.Command.QUICK_STOP]
    for node, cws in _rpdo_controlwords(frames, report).items():
        assert qs in cws, node


def _check_quick_stop_next_cycle(frames, report, task) -> None:
    """In the log: the RPDOs sent right after the SYNC that follows the detecting cycle carry QUICK_STOP."""
    from woodctl.cia402 import profile as cia402
    k = report["info"]["first_fault_cycle"]
    nodes = [j["node"] for j in report["joints"]]
    rpdo_ids = {cia402.rpdo1_cob_id(n): n for n in nodes}
    sent = [f for f in frames if not f.is_rx]
    sync_pos = [i for i, f in enumerate(sent) if f.arbitration_id == cia402.SYNC_COB_ID]
    start = sync_pos[k + 1]
    end = sync_pos[k + 2] if k + 2 < len(sync_pos) else len(sent)
    cws = {rpdo_ids[f.arbitration_id]: cia402.unpack_rpdo(bytes(f.data))[0]
           for f in sent[start:end] if f.arbitration_id in rpdo_ids}
    assert set(cws) == set(nodes), (k, cws)
    assert all(cw == cia402.CONTROLWORD[cia402.Command.QUICK_STOP] for cw in cws.values()), (k, cws)
