"""HIL helpers and fixtures: the executor against simulated CiA 402 drives over a real python-can bus API.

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

The simulated drives run on the executor's host, so both sides get the
demo's ride-through limits (:func:`woodctl.bus.config.ride_through_timeouts`):
host freezes up to ``FREEZE_S`` (100 ms; 1 s in the emulated VM) stop
nothing.  They are carried by the stream options and the drives' flags;
nothing is patched.

No test repeats a run.  A timing assertion becomes an expected failure only
when the control loop (:class:`ControlLoop`: a freeze probe per CPU, run
during that same test) saw the host stall at the time of the violation and
by enough to cause it; the figures are in the reason.
"""

from __future__ import annotations

import os
import pathlib
import sys
import time
from typing import Any, Sequence

import pytest

from woodctl.bus.hostwatch import DEADLINE_PHASE_NS, PROBE_RECORD_NS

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


#: host freezes the rig rides through (both sides), s: the demo's 100 ms; 1 s under emulation
FREEZE_S = 1.0 if VM else 0.100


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


#: the control probe stalled (>= 0.5 ms) at this fraction of its 1 ms wake-ups or more: the host is busy
HOST_BUSY_FRACTION = 0.01
#: a control-probe stall: a wake-up at least this late (ms), as the executor's probes record them
STALL_MS = PROBE_RECORD_NS / 1e6
#: the control probes also record wake-ups this late (ms): 2.5x the p99 requirement (100 us) and well beyond
#: the probe's own wake-up from a sleep (p50 about 0.05 ms, p99 about 0.11 ms on a calm host; docs/results.md
#: section 4), so such a wake-up is the host withholding the CPU
WITHHELD_MS = 0.25


def host_disturbance(ctl: ControlLoop, cpu: int | None, window_ns: tuple[int, int], cycle_s: float) -> str | None:
    """What the control loop saw the host do to ``cpu`` (any CPU: None) within ``window_ns``, when it is
    enough to spoil timing: it *froze* it for a whole cycle, or was *busy* (the probe stalled at >= 1 % of
    its wake-ups, a host that takes the CPU in slices the 1 ms probe does not all see); else None."""
    worst, frac = ctl.worst_ms(cpu, window_ns), ctl.late_fraction(cpu, window_ns)
    where = "any CPU" if cpu is None else f"CPU {cpu}"
    if worst >= cycle_s * 1e3:
        return f"host froze {where} for {worst:.1f} ms (cycle {cycle_s * 1e3:g} ms)"
    if frac >= HOST_BUSY_FRACTION:
        return f"host busy on {where}: {100 * frac:.2f} % of the control probe's wake-ups >= 0.5 ms late"
    return None


def host_withheld(ctl: ControlLoop, cpu: int | None, window_ns: tuple[int, int]) -> str | None:
    """Why no loop on ``cpu`` could keep a p99 lateness of 100 us within ``window_ns``: the control probe
    there, at SCHED_FIFO 99, woke >= 0.25 ms late at >= 1 % of its wake-ups (its own p99 was >= 0.25 ms:
    the host withheld the CPU at more than 1 % of instants); else None."""
    frac = ctl.late_fraction(cpu, window_ns, WITHHELD_MS)
    if frac < HOST_BUSY_FRACTION:
        return None
    return (f"host withheld CPU {cpu}: the control probe's own p99 lateness >= {WITHHELD_MS:g} ms "
            f"({100 * frac:.2f} % of its wake-ups)")


def cycle_windows(loop: Any) -> tuple[Any, Any]:
    """Each cycle's deadline and wake-up (CLOCK_MONOTONIC, ns; arrays of the run's cycles) from a run's
    ``LoopResult``: deadline k sits on the grid ``t0 + m * cycle``, where m runs one ahead of k per cycle
    and jumps by the deadlines skipped at each missed one (``loop.stalls``); the wake-up adds the cycle's
    lateness.  Checked against the wake-ups the stalls recorded (AssertionError when they disagree)."""
    import numpy as np
    cyc = round(loop.cycle_s * 1e9)
    late = np.asarray(loop.lateness_ns, dtype=np.int64)
    jump = np.zeros(late.size + 1, dtype=np.int64)
    at = []
    off = 0
    for st in loop.stalls:
        wake = loop.t0_ns + round(st.time_s * 1e9)
        missed = wake - round(st.ms * 1e6)
        k = round((missed - loop.t0_ns) / cyc) - off
        if not 0 <= k < late.size:
            raise AssertionError(f"missed deadline at {st.time_s:.6f} s lies outside the run's {late.size} cycles")
        skipped = round((wake - missed - late[k]) / cyc)
        jump[k] += skipped
        off += skipped
        at.append((k, wake))
    deadline = loop.t0_ns + (np.arange(late.size) + np.cumsum(jump[:-1])) * cyc
    wake = deadline + late
    bad = [(k, w) for k, w in at if abs(int(wake[k]) - w) > 2_000]
    if bad:
        raise AssertionError(f"cycle windows disagree with the recorded missed deadlines at cycles {bad[:3]}")
    return deadline, wake


def slow_cycles(loop: Any, limit_us: float) -> list[tuple[int, int]]:
    """(deadline, wake-up) in ns of every cycle of a run's ``LoopResult`` that woke more than ``limit_us`` late
    (:func:`cycle_windows`)."""
    import numpy as np
    deadline, wake = cycle_windows(loop)
    idx = np.flatnonzero(wake - deadline > limit_us * 1e3)
    return list(zip(deadline[idx].tolist(), wake[idx].tolist()))


def p99_undisturbed(ctl: ControlLoop, loop: Any, cpu: int | None, limit_us: float) -> str | None:
    """Why a p99 lateness over ``limit_us`` is the host's: the cycles that woke more than ``limit_us`` late
    and whose interval [deadline, wake-up] overlaps no record of the control probe on ``cpu`` (a wake-up of
    it >= 0.25 ms late) are at most 1 % of the cycles, so the cycles the host left alone meet the p99.
    None when more are left, or without a probe there."""
    probes = [p for p in ctl.probes if p.cpu == cpu]
    if not probes:
        return None
    late = slow_cycles(loop, limit_us)
    alone = sum(1 for d, w in late if max(p.late_ms(d, w) for p in probes) <= 0.0)
    n = len(loop.lateness_ns)
    if alone > 0.01 * n:
        return None
    return (f"{len(late) - alone} of the {len(late)} cycles > {limit_us:g} us late overlap a control-probe "
            f"wake-up >= {WITHHELD_MS:g} ms late on CPU {cpu}; the other {alone} are "
            f"{100 * alone / max(1, n):.2f} % of the {n} cycles (the p99 allows 1 %)")


def excuse_or_fail(unmet: Sequence[tuple[str, str | None]], line: str) -> None:
    """Requirements not met, each with the host's disturbance that excuses it (None: nothing does): an
    expected failure when every one is excused, an assertion error naming those that are not otherwise."""
    if not unmet:
        return
    bare = [name for name, why in unmet if why is None]
    assert not bare, f"not met, and no host stall to explain it: {', '.join(bare)} | {line}"
    pytest.xfail("; ".join(f"{name}: {why}" for name, why in unmet) + " | " + line)


def path_stop_overrun_excuse(r: dict, ctl: ControlLoop | None, excuse_in_vm: bool = False) -> str | None:
    """Why a path stop that overran its bound (and fell back to the quick stop, still a controlled stop) is
    timing, not function: the control loop saw the host frozen or busy on any CPU between the first fault and
    the overrun (standstill is read from TPDOs the host delayed), or, with ``excuse_in_vm``, the emulated VM
    (TPDOs cycles late).  None: not such an overrun, or not excused."""
    overrun = next((f for f in r["faults"] if f["kind"] == "path-stop-overrun"), None)
    if r["stop_kind"] != "quick" or overrun is None:
        return None
    first_s = r["faults"][0]["time_s"]
    figures = f"{overrun['detail']} after {overrun['time_s'] - first_s:.3f} s; {r['tpdo_late']} late TPDOs"
    if VM:
        return f"emulated VM: {figures}" if excuse_in_vm else None
    if ctl is None:
        return None
    t0 = r["info"]["t0_monotonic_ns"]
    why = host_disturbance(ctl, None, (t0 + round(first_s * 1e9), t0 + round(overrun["time_s"] * 1e9)), r["cycle_s"])
    return f"{why}: {figures}" if why else None


#: phase (ns) of the control loop's probes on the 1 ms grid: 0.25 ms after the loop's deadlines
CONTROL_PHASE_NS = DEADLINE_PHASE_NS + 250_000


class ControlLoop:
    """A freeze probe per CPU (:mod:`woodctl.bus.hostwatch`) for the duration of a test: the host's stalls.

    Its probes wake every 1 ms at ``CONTROL_PHASE_NS`` on CLOCK_MONOTONIC: 0.25 ms after each deadline of a
    loop at 1 or 2 ms (the deadlines sit at ``DEADLINE_PHASE_NS``), after the loop's wake-up and away from
    the executor's own probes (half a cycle after the deadlines).  A probe records every wake-up at least
    0.25 ms late (``WITHHELD_MS``); a *stall* is one at least 0.5 ms late (``STALL_MS``, as the executor's
    probes record).  At SCHED_FIFO 99 nothing of the executor (SCHED_FIFO 80) can delay it, only the host
    or the kernel (:meth:`explains`).

    In the emulated VM it starts no probes: no decision there uses them, and there one probe took 18.5 % of an
    emulated CPU at SCHED_FIFO 99, above the simulated drives (SCHED_FIFO 30) on their CPU (qemu TCG guest,
    2026-12-21, 10 s, nothing else running; docs/results.md section 4).
    """

    def __enter__(self) -> "ControlLoop":
        import fcntl

        from woodctl.bus.hostwatch import PROBE_PERIOD_NS, FreezeProbe
        self.t0 = time.perf_counter_ns()
        if VM:      # judged by nothing there, and costly (see the class docstring)
            self.probes = []
            return self
        self.probes = [p for p in (FreezeProbe.start(c, PROBE_PERIOD_NS, CONTROL_PHASE_NS,
                                                     record_ns=round(WITHHELD_MS * 1e6), keep=1 << 20)
                                   for c in sorted(os.sched_getaffinity(0))) if p is not None]
        for p in self.probes:       # read once at the end: room for every record of a busy test (16 B each)
            try:
                fcntl.fcntl(p.fd, fcntl.F_SETPIPE_SZ, 1 << 20)
            except OSError:
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        self.t1 = time.perf_counter_ns()
        for p in self.probes:
            p.poll()
            p.close()

    def explains(self, loop_stalls: Sequence[Any], t0_ns: int, cpu: int | None) -> bool:
        """True when every missed deadline of the loop overlaps a stall (>= 0.5 ms) of a SCHED_FIFO 99 probe
        on the loop's CPU: this control loop's, or the executor's own (``Stall.probe_ms``, another process
        at another phase).  At that time the host took that CPU even from the highest priority.

        Overlap, not the length: when the host takes the CPU in slices (steal time in /proc/stat) a probe,
        first in line, loses less than the loop behind it, whose 0.13 ms cycle stretches with the CPU
        (docs/results.md section 4, "Expected failures of the timing tests").

        ``loop_stalls``: the run's ``LoopResult.stalls`` (``time_s`` the wake-up since ``t0_ns``, ``ms`` how
        late); ``t0_ns``: the report's ``info.t0_monotonic_ns``.  False without stalls or probe.
        """
        probes = [p for p in self.probes if p.cpu == cpu]
        if not loop_stalls or not probes:
            return False
        for st in loop_stalls:
            wake = t0_ns + round(st.time_s * 1e9)
            dl = wake - round(st.ms * 1e6)
            if st.probe_ms <= 0.0 and max(p.late_ms(dl, wake, PROBE_RECORD_NS) for p in probes) <= 0.0:
                return False
        return True

    def _on(self, cpu):
        return [p for p in self.probes if cpu is None or p.cpu == cpu]

    def worst_ms(self, cpu: int | None = None, window_ns: tuple[int, int] | None = None) -> float:
        """Largest late wake-up (ms) of the probe on ``cpu`` (any CPU: None), over the whole test or over
        ``window_ns`` (CLOCK_MONOTONIC, ns); 0 without probes (no SCHED_FIFO)."""
        a, b = window_ns if window_ns is not None else (self.t0, self.t1)
        return max((late / 1e6 for p in self._on(cpu) for t, late in p.stalls if a <= t <= b), default=0.0)

    def late_fraction(self, cpu: int | None = None, window_ns: tuple[int, int] | None = None,
                      min_ms: float = STALL_MS) -> float:
        """Fraction of the probe's 1 ms wake-ups at least ``min_ms`` late (>= 0.25; the largest over the CPUs
        for None), over the whole test or over ``window_ns`` (CLOCK_MONOTONIC, ns)."""
        a, b = window_ns if window_ns is not None else (self.t0, self.t1)
        n, least = max(1.0, (b - a) / 1e6), round(min_ms * 1e6)
        return max((sum(1 for t, late in p.stalls if a <= t <= b and late >= least) / n for p in self._on(cpu)),
                   default=0.0)

    def describe(self, cpu: int | None = None) -> str:
        where = "all CPUs" if cpu is None else f"CPU {cpu}"
        return (f"control loop (SCHED_FIFO 99, {where}): largest stall {self.worst_ms(cpu):.1f} ms, "
                f"{100 * self.late_fraction(cpu):.2f} % of wake-ups >= 0.5 ms late, "
                f"{100 * self.late_fraction(cpu, min_ms=WITHHELD_MS):.2f} % >= {WITHHELD_MS:g} ms")


def start_drives_process(bus: str, task, cyc: float, injections: Sequence = (), initial: Sequence[float] | None = None,
                         channel: str = "vcan0"):
    """Simulated drives in their own process (``python -m woodctl.sim``) on ``localcan`` or SocketCAN vcan0, with
    the ride-through SYNC timeout, SCHED_FIFO 30 and pinned away from the loop's CPU (as the demo does)."""
    from woodctl.bus.realtime import RealtimeSetup, pin_process
    from woodctl.commands.demo import DRIVES_RT_PRIORITY
    from woodctl.sim.rig import DrivesProcess
    c = task.can
    init = list(task.waypoints[0]) if initial is None else list(initial)
    d = DrivesProcess("localcan" if bus == "localcan" else "socketcan", channel, c.nodes or range(1, task.n_joints + 1),
                      cyc, list(c.counts_per_unit), [float(x) for x in init], injections, heartbeat_ms=c.heartbeat_ms,
                      sync_timeout_factor=sim_factor(cyc, c.heartbeat_ms), rt_priority=DRIVES_RT_PRIORITY,
                      ready_timeout_s=SIM_READY_TIMEOUT_S)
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
        """Stream ``plan``; returns (RunOutcome or exception, None)."""
        from woodctl.bus.executor import execute, prepare
        from woodctl.commands.demo import split_injections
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
        return out, None

    def close(self) -> None:
        pass


localcan_param = "localcan"


@pytest.fixture(params=[localcan_param, socketcan_param])
def rig(request, tmp_path):
    r = Rig(request.param, tmp_path)
    yield r
    r.close()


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


def assert_controlled_stop(report: dict, states: dict | None, exit_reason: str) -> None:
    """Fault runs: exit reason, a fault row, final states, a stop latency."""
    assert report["exit_reason"] == exit_reason
    assert report["faults"], report
    for f in report["faults"]:
        assert set(f) == {"time_s", "node", "kind", "detail"}
    for j in report["joints"]:
        assert j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED"), j
    if states is not None:
        assert set(states.values()) <= {"QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED"}, states
    assert report["stop_latency_s"] is not None and report["stop_latency_s"] >= 0


def steal_ms() -> float:
    """CPU time the hypervisor took from this VM so far (``steal`` in /proc/stat), ms; 0 where unknown."""
    from woodctl.bus.hostwatch import read_steal_ms
    return sum(read_steal_ms())
