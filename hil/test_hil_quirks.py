"""HIL (issue 19): the short plan on simulated drives with real-drive quirks, in their own process.

Quirks are grouped per node so that few runs meet them all (``python -m woodctl.sim --quirks``,
docs/sim.md).  Each run ends as CiA 301/402 and docs/executor.md say it must:

* every tolerated quirk at once (0x6061 late, 2.5 s enable, 0x605A limited to 0..2, bit 10 absent,
  a static PDO map, no 0x1016, an EMCY at boot, a drive in FAULT at boot with ``fault_reset``, a
  listed warning EMCY while streaming): exit 0, one RPDO per node per cycle, targets within one
  count of the plan, the EMCYs in the report;
* bit 10 absent on every drive and an unlisted warning EMCY: a quick stop that ends within 0.5 s,
  exit 4;
* another vendor's identity: exit 2 naming both values;
* a drive in FAULT at boot without ``fault_reset``: refused in one line before anything is enabled.

Every frame log written here is checked for bus order (:func:`woodctl.bus.logorder.order_problems`).
"""

from __future__ import annotations

from dataclasses import replace

import can
import numpy as np
import pytest

from _hil import Rig, SIM_READY_TIMEOUT_S, VM, cycle_s, sim_factor, socketcan_param, vm_silence_excuse

from woodctl.bus.logorder import order_problems
from woodctl.errors import BusError, TaskError

#: every tolerated quirk, grouped per node (one run)
ALL_TOLERATED = [
    "node=1:late-mode=0.3:slow-enable=2.5",
    "node=2:qs-options=0/1/2:no-bit10",
    "node=3:static-pdo:boot-emcy=0xFF01",
    "node=4:no-1016:boot-fault=0x5000",
]


def _drives(bus: str, channel: str, task, cyc: float, quirks, injections=()):
    from woodctl.bus.host.realtime import RealtimeSetup, pin_process
    from woodctl.sim.rtthreads import DRIVES_RT_PRIORITY
    from woodctl.sim.rig import DrivesProcess

    c = task.can
    extra = [a for q in quirks for a in ("--quirks", q)]
    d = DrivesProcess("localcan" if bus == "localcan" else "socketcan", channel, c.nodes, cyc,
                      list(c.counts_per_unit), [float(x) for x in task.waypoints[0]], injections,
                      heartbeat_ms=c.heartbeat_ms, sync_timeout_factor=sim_factor(cyc, c.heartbeat_ms),
                      rt_priority=DRIVES_RT_PRIORITY, ready_timeout_s=SIM_READY_TIMEOUT_S, extra_args=extra)
    pin_process(d.pid, RealtimeSetup.other_cpus())
    return d


def _run(bus, tmp_path, plan, task, quirks, inject=(), **can_keys):
    from woodctl.bus.executor import execute, prepare
    from woodctl.sim.faults import parse_injects

    task = replace(task, can=replace(task.can, **can_keys))
    cyc = cycle_s(2.0)
    rig = Rig(bus, tmp_path)
    opts = rig.options(task, cyc)
    prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
    with _drives(bus, opts.channel, task, cyc, quirks, parse_injects(list(inject))):
        try:
            out = execute(prep)
        except Exception as exc:  # refusals are what some runs check
            out = exc
    return out, prep


#: faults a frozen host explains (the drives' process shares the host with the executor)
_HOST_KINDS = {"tpdo-stale", "heartbeat-loss", "missed-cycles"}


def _host_excuse(r) -> None:
    """An exit 4 whose every fault is one a host freeze explains, with the freeze seen by the executor's
    probes (its attribution in the fault detail, at least half the fault's window): an expected failure
    naming the figures (docs/design.md: an expected failure carries evidence), never a pass."""
    faults = r["faults"]
    if why := vm_silence_excuse(r):  # the emulated VM only: the log shows every drive silent (_rig)
        pytest.xfail(f"first detection {faults[0]['kind']}: {why}")
    seen = any("host freeze" in f["detail"] for f in faults)  # attributed by the executor's freeze probes
    if faults and seen and {f["kind"] for f in faults} <= _HOST_KINDS:
        pytest.xfail(f"host froze: {faults[0]['detail']}; host_freezes {r['host_freezes'][:3]}; "
                     f"tpdo_late {r['tpdo_late']}")


def _frames(report):
    frames = list(can.LogReader(report["log_path"]))
    assert len(frames) == report["log_frames"] == report["frames_sent"] + report["frames_received"]
    problems = order_problems(frames, limit=10)
    assert problems == [], problems
    return frames


def _targets_follow_the_plan(frames, plan, prep):
    """Streaming cycles carry one RPDO per node, and their targets lie within one count of the plan
    (the plan's closed-form polynomials sampled once per cycle, aligned by the best whole-cycle shift)."""
    nodes = list(prep.options.nodes)
    cpu = [a.counts_per_unit for a in prep.options.axes]
    cycles, cur = [], None
    for f in frames:
        if f.arbitration_id == 0x80 and not f.is_rx:
            if cur is not None:
                cycles.append(cur)
            cur = {}
        elif cur is not None and 0x201 <= f.arbitration_id <= 0x27F:
            n = f.arbitration_id - 0x200
            cur.setdefault(n, []).append(int.from_bytes(bytes(f.data[2:6]), "little", signed=True))
    enabled = [c for c in cycles if len(c) == len(nodes)]
    assert all(len(v) == 1 for c in enabled for v in c.values()), "more than one RPDO to a node in a cycle"
    got = np.array([[c[n][0] for n in nodes] for c in enabled], dtype=float)
    cyc = prep.options.cycle_s
    t = np.arange(0.0, float(plan.total_time) + 1e-12, cyc)
    q, _, _ = plan.sample(t)
    want = np.round(q * np.asarray(cpu))
    best = min(
        (np.abs(got[s : s + len(want)] - want).max(), s) for s in range(0, len(got) - len(want) + 1)
    )
    assert best[0] <= 1.0, f"targets differ from the plan by up to {best[0]:.0f} counts (shift {best[1]})"


@pytest.mark.parametrize("bus", ["localcan", socketcan_param])
def test_every_tolerated_quirk_at_once_completes(bus, tmp_path, short_plan, short_task):
    out, prep = _run(bus, tmp_path, short_plan, short_task, ALL_TOLERATED,
                     inject=["emcy:node=4:at=0.5:code=0xFF02:fault=0"], emcy_warnings=((0xFF00, 0xFF00),),
                     fault_reset=True)
    assert not isinstance(out, Exception), out
    r = out.report
    if out.exit_code != 0:
        _host_excuse(r)
    assert out.exit_code == 0, r["faults"]
    drives = r["info"]["drives"]
    if not VM:  # the guest's bring-up outlasts the quirk's delay (seen: 0.083 s waited)
        assert drives["1"]["mode_wait_s"] > 0.1                   # 0x6061 followed 0x6060 late
    assert drives["2"]["quick_stop_option"] == 2                  # 6 and 5 refused, 2 taken
    assert "reset at bring-up" in drives["4"]["fault_reset"]
    assert any(a.startswith("0x1016") for a in drives["4"]["absent"])
    warn = [e for e in r["emcy"] if e["code"] == 0xFF02]
    assert len(warn) == 1 and warn[0]["node"] == 4 and warn[0]["warning"] and not warn[0]["before_enable"]
    early = {(e["node"], e["code"]) for e in r["emcy"] if e["before_enable"]}
    # node 3's boot EMCY after the NMT reset; node 4 stayed in FAULT through it (no new EMCY) and its
    # reset at bring-up sent the error reset 0x0000: reported, never a fault
    assert {(3, 0xFF01), (4, 0x0000)} <= early, r["emcy"]
    assert all(f["time_s"] >= 0 for f in r["faults"])
    frames = _frames(r)
    assert not [f for f in frames if f.arbitration_id == 0x603 and f.data[0] & 0xE0 == 0x20
                and int.from_bytes(bytes(f.data[1:3]), "little") in (0x1600, 0x1A00)]   # static map: not written
    _targets_follow_the_plan(frames, short_plan, prep)


def test_bit10_absent_quick_stop_ends_from_feedback(tmp_path, short_plan, short_task):
    out, _ = _run("localcan", tmp_path, short_plan, short_task, ["no-bit10"],
                  inject=["emcy:node=2:at=0.5:code=0xFF02:fault=0"])
    assert not isinstance(out, Exception), out
    r = out.report
    assert out.exit_code == 4 and r["faults"][0]["kind"] == "emcy" and r["faults"][0]["node"] == 2, r["faults"]
    assert r["stop_kind"] == "quick"
    if not VM:
        assert r["stop_duration_s"] is not None and r["stop_duration_s"] < 0.5, r["stop_duration_s"]
    assert {j["final_state"] for j in r["joints"]} == {"SWITCH_ON_DISABLED"}
    assert [e["warning"] for e in r["emcy"] if e["code"] == 0xFF02] == [False]
    _frames(r)


def test_other_vendor_identity_refused_naming_both(tmp_path, short_plan, short_task):
    out, _ = _run("localcan", tmp_path, short_plan, short_task, ["node=3:vendor=0x00001234"],
                  identity=(0x00000000, None, None))      # the simulated drive's own vendor-ID (drive.eds)
    assert isinstance(out, TaskError) and out.exit_code == 2, out
    msg = str(out)
    assert "node 3: identity 0x1018:1 (vendor) reads 0x00001234, can.identity expects 0x00000000" == msg, msg


def test_drive_in_fault_at_boot_refused_without_fault_reset(tmp_path, short_plan, short_task):
    out, _ = _run("localcan", tmp_path, short_plan, short_task, ["node=2:boot-fault=0x5000"])
    assert isinstance(out, BusError) and out.exit_code == 4, out
    msg = str(out)
    assert "node 2: in FAULT before enabling" in msg and "0x5000" in msg and "\n" not in msg, msg
