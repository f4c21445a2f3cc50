"""HIL rig: fixtures, the executor against simulated CiA 402 drives over a real python-can bus API.

Two buses (the ``rig`` fixture is parametrized by them):

* ``localcan`` -- the drives in their own process (``python -m woodctl.sim``,
  :class:`woodctl.sim.rig.DrivesProcess`) on :mod:`woodctl.canbus.localcan`,
  a private Unix-socket bus, as the demo runs them.  Always runs.
* ``socketcan`` -- the same on SocketCAN ``vcan0``.  Marked
  ``@pytest.mark.socketcan``; skipped unless ``/sys/class/net/vcan0`` exists
  (``make hil-vcan`` boots a VM that has it).

Under ``WOODCTL_VM=1`` (the qemu guest, Python 20-50x slower) the cycle is
``WOODCTL_CYCLE_MS`` (default 20 ms) and timing is not asserted; the
functional checks (exit codes, final states, log completeness) stay.

Both sides ride through host freezes up to ``FREEZE_S`` (0.25 s; 1 s in the
emulated VM; the demo's own limit is 0.1 s), carried by the stream options and
the drives' flags, nothing patched: a freeze shorter than that trips no
watchdog on either side, so it cannot change which fault comes first in the
functional tests (docs/executor.md, "HIL: timing in its place").  The drives'
process must run every thread at SCHED_FIFO ``DRIVES_RT_PRIORITY``, or the
test refuses to start (:func:`start_drives_process`).  The timing rule and the
control loop that gives it evidence are in ``_hil.py``.
"""

from __future__ import annotations

import os
import pathlib
import sys
import time
from typing import Any, Sequence

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
HIL_DATA = ROOT / "hil" / "data"
SHORT_TASK = HIL_DATA / "short.toml"
PAPER_TASK = ROOT / "examples" / "paper.toml"
VM = os.environ.get("WOODCTL_VM") == "1"
VM_CYCLE_MS = float(os.environ.get("WOODCTL_CYCLE_MS") or 20.0)
HAS_VCAN = os.path.exists("/sys/class/net/vcan0")
PY = sys.executable
#: segment times of the short test plan (the paper's fixed times x 0.3: a up to 0.98 a_max, 2.37 s)
SHORT_TIMES = (0.69, 0.9, 0.78)
SIM_READY_TIMEOUT_S = 600.0 if VM else 60.0

socketcan_param = pytest.param(
    "socketcan",
    marks=[pytest.mark.socketcan,
           pytest.mark.skipif(not HAS_VCAN, reason="no SocketCAN interface vcan0 (make hil-vcan provides one)")],
)


def cycle_s(default_ms: float) -> float:
    """The cycle a test runs at: ``default_ms``, or WOODCTL_CYCLE_MS in the VM."""
    return (VM_CYCLE_MS if VM else default_ms) * 1e-3


@pytest.fixture(scope="session")
def short_task():
    from woodctl.task import load_task
    return load_task(SHORT_TASK)


@pytest.fixture(scope="session")
def paper_task():
    from woodctl.task import load_task
    return load_task(PAPER_TASK)


@pytest.fixture(scope="session")
def short_plan(short_task):
    from woodctl.planner import plan_from_times
    p = plan_from_times(short_task, SHORT_TIMES)
    assert p.feasible
    return p


@pytest.fixture(scope="session")
def full_plan(paper_task):
    """The default plan: synchronized GoldS-PSO on the paper's task (what ``woodctl demo`` streams)."""
    from woodctl.planner import plan
    p = plan(paper_task, "goldspso", "sync", seed=paper_task.optimizer.seed)
    assert p.feasible
    return p


#: host freezes the rig rides through (both sides), s: 0.25 s (2.5x the demo's 100 ms, 8x the longest
#: host freeze seen in the HIL review, 31.8 ms); 1 s under emulation
FREEZE_S = 1.0 if VM else 0.250


def rig_timeouts(cyc: float, heartbeat_ms: int):
    from woodctl.bus.config import ride_through_timeouts
    return ride_through_timeouts(cyc, heartbeat_ms, FREEZE_S)


def sim_factor(cyc: float, heartbeat_ms: int = 50) -> float:
    """SYNC timeout of the simulated drives in cycles (the ride-through rule)."""
    return rig_timeouts(cyc, heartbeat_ms).drive_sync_timeout_s / cyc


def rig_heartbeat_timeout_ms(task, cyc: float) -> int:
    from woodctl.bus.config import ride_through_heartbeat_ms
    return max(task.can.heartbeat_timeout_ms, ride_through_heartbeat_ms(task.can.heartbeat_ms, cyc, FREEZE_S))


def fifo_permitted() -> bool:
    """True when this process may use SCHED_FIFO (then the executor's loop runs at it too)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


def realtime_thread(pid: int) -> bool:
    """True when a thread of process ``pid`` runs at SCHED_FIFO (policy 1, field 41 of /proc/PID/task/TID/stat)."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[38]) == 1:  # fields after "(comm)" start at field 3: policy is field 41
            return True
    return False


def not_realtime_threads(pid: int, priority: int) -> list[str]:
    """The threads of process ``pid`` not at SCHED_FIFO ``priority`` (fields 40/41 of /proc/PID/task/TID/stat:
    rt_priority and policy), as ``"TID (comm): policy P priority N"``; [] when every thread is."""
    bad = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                comm, rest = f.read().split("(", 1)[1].rsplit(")", 1)
        except OSError:
            continue        # the thread ended meanwhile
        fields = rest.split()
        if (int(fields[38]), int(fields[37])) != (1, priority):
            bad.append(f"{tid} ({comm}): policy {fields[38]} priority {fields[37]}")
    return bad


def other_realtime_drives(own_pid: int) -> list[str]:
    """Other simulated drives' processes (``python -m woodctl.sim``) at SCHED_FIFO on this machine, as
    ``"PID (channel C)"``: beside them, at the same priority and on the same CPUs, ours can be starved."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit() or int(name) == own_pid:
            continue
        try:
            with open(f"/proc/{name}/cmdline", "rb") as f:
                argv = f.read().decode(errors="replace").split("\0")
            policy = os.sched_getscheduler(int(name))
        except OSError:
            continue
        if argv[1:3] == ["-m", "woodctl.sim"] and policy == os.SCHED_FIFO:
            chan = argv[argv.index("--channel") + 1] if "--channel" in argv[:-1] else "?"
            out.append(f"{name} (channel {chan})")
    return out


def wait_until_cycling(proc, timeout_s: float) -> None:
    """Until the executor in ``proc`` runs its cycles: its loop raises itself to SCHED_FIFO when they begin
    (bring-up, with its SDO exchanges, comes before; in the VM it took from 2 s to more than 6 s)."""
    t_end = time.monotonic() + timeout_s
    while not realtime_thread(proc.pid):
        if proc.poll() is not None:
            raise AssertionError(f"exited early: {proc.returncode} {proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > t_end:
            raise AssertionError(f"no SCHED_FIFO thread after {timeout_s:g} s: the cycles never began")
        time.sleep(0.01)


def start_drives_process(bus: str, task, cyc: float, injections: Sequence = (), initial: Sequence[float] | None = None,
                         channel: str = "vcan0"):
    """Simulated drives in their own process (``python -m woodctl.sim``) on ``localcan`` or SocketCAN vcan0, with
    the ride-through SYNC timeout, SCHED_FIFO 30 and pinned away from the loop's CPU (as the demo does).

    Every thread of that process must run at SCHED_FIFO 30 (a CFS thread there starves under ``nice 19`` or
    beside another HIL run: all four drives fell silent for 104 ms at once), and no other simulated drives'
    process may run at SCHED_FIFO on this machine (two at the same priority on the same CPU: one waits for the
    other; seen: every drive silent for 252 ms at 1 ms beside another HIL run); otherwise the test refuses to
    start, with one line saying why."""
    from woodctl.bus.host.realtime import RealtimeSetup, pin_process
    from woodctl.sim.rtthreads import DRIVES_RT_PRIORITY
    from woodctl.sim.rig import DrivesProcess
    c = task.can
    init = list(task.waypoints[0]) if initial is None else list(initial)
    d = DrivesProcess("localcan" if bus == "localcan" else "socketcan", channel, c.nodes or range(1, task.n_joints + 1),
                      cyc, list(c.counts_per_unit), [float(x) for x in init], injections, heartbeat_ms=c.heartbeat_ms,
                      sync_timeout_factor=sim_factor(cyc, c.heartbeat_ms), rt_priority=DRIVES_RT_PRIORITY,
                      ready_timeout_s=SIM_READY_TIMEOUT_S)
    bad = not_realtime_threads(d.pid, DRIVES_RT_PRIORITY)
    if bad or "realtime=fifo" not in d.ready_line:
        d.stop()
        pytest.fail(f"refusing to run: the simulated drives' process is not at SCHED_FIFO {DRIVES_RT_PRIORITY} "
                    f"in every thread ({d.ready_line.split()[-1]}; {', '.join(bad) or 'no thread listed'}): "
                    "run where SCHED_FIFO is permitted (CAP_SYS_NICE or RLIMIT_RTPRIO >= 30)", pytrace=False)
    others = other_realtime_drives(d.pid)
    t_end = time.monotonic() + 3.0
    while others and time.monotonic() < t_end:   # a previous test's drives may still be on their way out
        time.sleep(0.1)
        others = other_realtime_drives(d.pid)
    if others:
        d.stop()
        pytest.fail(f"refusing to run: another simulated drives' process at SCHED_FIFO runs on this machine "
                    f"({', '.join(others)}); beside it, at the same priority, these drives can be starved "
                    "(another HIL run or demo: run one at a time)", pytrace=False)
    pin_process(d.pid, RealtimeSetup.other_cpus())
    return d


class Rig:
    """Executor + simulated drives in their own process on one bus kind; ``run()`` streams a plan.

    ``localcan``: the drives' process on a private Unix-socket bus (always runs); ``socketcan``: on vcan0.
    """

    def __init__(self, bus: str, tmp_path: pathlib.Path):
        self.bus = bus
        self.tmp = tmp_path

    def options(self, task, cyc: float, log: bool = True, **kw: Any):
        from woodctl.bus.executor import options_from_task
        if self.bus == "localcan":
            iface, chan = "localcan", f"hil-{os.getpid()}-{time.time_ns()}"
        else:
            iface, chan = "socketcan", "vcan0"
        kw.setdefault("heartbeat_timeout_ms", rig_heartbeat_timeout_ms(task, cyc))
        kw.setdefault("ride_through_s", FREEZE_S)
        return options_from_task(task, interface=iface, channel=chan, bitrate=0, cycle_s=cyc,
                                 log_path=str(self.tmp / "frames.blf") if log else None, **kw)

    def run(self, plan, task, task_path: pathlib.Path, cyc: float, inject: Sequence[str] = (),
            initial: Sequence[float] | None = None, log: bool = True, **kw: Any):
        """Stream ``plan``; returns the RunOutcome, or the exception a refusal raised."""
        from woodctl.bus.executor import execute, prepare
        from woodctl.sim.faults import split_injections
        injections, stalls = split_injections(list(inject))
        sigint = [f.at for f in injections if f.kind == "sigint"]
        opts = self.options(task, cyc, log=log, sigint_at=min(sigint) if sigint else None, master_stalls=tuple(stalls),
                            **kw)
        prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
        with start_drives_process(self.bus, task, cyc, injections, initial, channel=opts.channel):
            try:
                out = execute(prep)
            except Exception as exc:  # refusals are part of what the tests check
                out = exc
        return out




@pytest.fixture(params=["localcan", socketcan_param])
def rig(request, tmp_path):
    return Rig(request.param, tmp_path)


def read_log(path) -> list:
    """Every frame of a python-can log file."""
    import can
    return list(can.LogReader(str(path)))


def assert_log_complete(report: dict) -> list:
    """The log holds exactly frames_sent + frames_received frames; returns them."""
    frames = read_log(report["log_path"])
    assert report["log_frames"] == report["frames_sent"] + report["frames_received"], report
    assert len(frames) == report["log_frames"], (len(frames), report["log_frames"])
    return frames


def drives_silence(frames: Sequence[Any], before_s: float | None = None) -> tuple[float, float, int]:
    """The longest time in which no frame came from the drives (every received frame of the log is theirs):
    ``(start, length, syncs)`` -- the log time (s) of the last frame before it, its length (s), and how many
    SYNCs the executor sent meanwhile; only frames up to ``before_s`` (log time) when given."""
    rx = [f.timestamp for f in frames if f.is_rx and (before_s is None or f.timestamp <= before_s)]
    if len(rx) < 2:
        return (rx[0] if rx else 0.0), 0.0, 0
    k = max(range(1, len(rx)), key=lambda i: rx[i] - rx[i - 1])
    a, b = rx[k - 1], rx[k]
    if before_s is not None:
        last = max((f.timestamp for f in frames if f.timestamp <= before_s), default=b)
        if last - rx[-1] > b - a:       # silent up to the end of the window
            a, b = rx[-1], last
    syncs = sum(1 for f in frames if not f.is_rx and f.arbitration_id == 0x80 and a < f.timestamp < b)
    return a, b - a, syncs


def vm_silence_excuse(report: dict) -> str | None:
    """In the emulated VM only: why a heartbeat loss was the first detection -- the frame log shows no frame from
    any drive (one process runs them all; the receive thread stamps what it takes) for at least the consumer
    timeout less one producer period before it, while the executor sent SYNCs: the guest ran neither the
    drives' process nor the receive thread.  None elsewhere, or without that evidence."""
    faults = report.get("faults") or []
    if not VM or not faults or faults[0]["kind"] not in ("heartbeat-loss", "tpdo-stale"):
        return None
    frames = assert_log_complete(report)
    sync0 = next(f.timestamp for f in frames if f.arbitration_id == 0x80 and not f.is_rx)
    start, length, syncs = drives_silence([f for f in frames if f.timestamp >= sync0], sync0 + faults[0]["time_s"])
    timeout = report["info"]["heartbeat_timeout_ms"] * 1e-3
    if length < timeout - report["info"]["heartbeat_ms"] * 1e-3 or syncs == 0:
        return None
    return (f"emulated VM: no frame from any drive for {length:.2f} s from {start - sync0:.2f} s (consumer "
            f"timeout {timeout:.2f} s) while the executor sent {syncs} SYNCs")


def assert_controlled_stop(report: dict, exit_reason: str) -> None:
    """Fault runs: exit reason, a fault row, final states, a stop latency."""
    assert report["exit_reason"] == exit_reason
    assert report["faults"], report
    for f in report["faults"]:
        assert set(f) == {"time_s", "node", "kind", "detail"}
    for j in report["joints"]:
        assert j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED"), j
    assert report["stop_latency_s"] is not None and report["stop_latency_s"] >= 0


def steal_ms() -> float:
    """CPU time the hypervisor took from this VM so far (``steal`` in /proc/stat), ms; 0 where unknown."""
    from woodctl.bus.host.hostwatch import read_steal_ms
    return sum(read_steal_ms())
