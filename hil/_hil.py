"""HIL helpers and fixtures: the executor against simulated CiA 402 drives over a real python-can bus API.

Two buses (the ``rig`` fixture is parametrized by them):

* ``virtual`` -- python-can's in-process virtual bus, drives in this process
  (:func:`woodctl.sim.drive.start_drives`).  Always runs.
* ``socketcan`` -- SocketCAN ``vcan0``, drives in their own process
  (``python -m woodctl.sim``), executor in this one.  Marked
  ``@pytest.mark.socketcan``; skipped unless ``/sys/class/net/vcan0`` exists
  (``make hil-vcan`` boots a VM that has it).

Under ``WOODCTL_VM=1`` (the qemu guest, Python 20-50x slower) the cycle is
``WOODCTL_CYCLE_MS`` (default 20 ms) and timing is not asserted; the
functional checks (exit codes, final states, log completeness) stay.

The simulated drives run on the executor's host, so both sides get the
demo's ride-through limits (:func:`woodctl.bus.config.ride_through_timeouts`):
host freezes up to ``FREEZE_S`` (100 ms; 1 s in the emulated VM) stop
nothing.  They are carried by the stream options; nothing is patched.  The
sim's CLI has no SYNC-timeout flag yet, so the separate process is started
through a two-line wrapper that sets ``cia402.SYNC_TIMEOUT_FACTOR`` before
``woodctl.sim.drive`` is imported (its default argument).

No test repeats a run.  A timing assertion becomes an expected failure only
when the control loop (:class:`ControlLoop`: a freeze probe per CPU, run
during that same test) saw a host stall larger than the limit; the figure
is in the reason.
"""

from __future__ import annotations

import os
import pathlib
import select
import signal
import subprocess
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


#: simulated drives in the executor's process: their threads run SCHED_FIFO this far below the loop (as the demo's)
from woodctl.commands.demo import IN_PROCESS_DRIVE_THREADS, IN_PROCESS_DRIVES_FIFO_BELOW  # noqa: E402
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


class ControlLoop:
    """A freeze probe per CPU (:mod:`woodctl.bus.hostwatch`) for the duration of a test: the host's stalls."""

    def __enter__(self) -> "ControlLoop":
        from woodctl.bus.hostwatch import FreezeProbe
        self.t0 = time.perf_counter_ns()
        self.probes = [p for p in (FreezeProbe.start(c) for c in sorted(os.sched_getaffinity(0))) if p is not None]
        return self

    def __exit__(self, *exc: object) -> None:
        self.t1 = time.perf_counter_ns()
        for p in self.probes:
            p.poll()
            p.close()

    def _on(self, cpu):
        return [p for p in self.probes if cpu is None or p.cpu == cpu]

    def worst_ms(self, cpu: int | None = None) -> float:
        """Largest late wake-up (ms) of the probe on ``cpu`` (any CPU: None); 0 without probes (no SCHED_FIFO)."""
        return max((late / 1e6 for p in self._on(cpu) for _t, late in p.stalls), default=0.0)

    def late_fraction(self, cpu: int | None = None) -> float:
        """Fraction of the probe's 1 ms wake-ups at least 0.5 ms late (the largest over the CPUs for None)."""
        n = max(1.0, (self.t1 - self.t0) / 1e6)
        return max((len(p.stalls) / n for p in self._on(cpu)), default=0.0)

    def describe(self, cpu: int | None = None) -> str:
        where = "all CPUs" if cpu is None else f"CPU {cpu}"
        return (f"control loop (SCHED_FIFO 99, {where}): largest stall {self.worst_ms(cpu):.1f} ms, "
                f"{100 * self.late_fraction(cpu):.2f} % of wake-ups >= 0.5 ms late")


class SimProcess:
    """``python -m woodctl.sim`` on vcan0 in its own process (via the SYNC-timeout wrapper)."""

    def __init__(self, task_path: pathlib.Path, cyc: float, inject: Sequence[str] = (), nodes: str = "1-4",
                 channel: str = "vcan0", initial: Sequence[float] | None = None):
        wrapper = ("import runpy, sys; import woodctl.bus.cia402 as c; c.SYNC_TIMEOUT_FACTOR = float(sys.argv[1]); "
                   "sys.argv = ['woodctl.sim'] + sys.argv[2:]; runpy.run_module('woodctl.sim', run_name='__main__')")
        args = [PY, "-c", wrapper, repr(sim_factor(cyc)), "--interface", "socketcan", "--channel", channel,
                "--nodes", nodes, "--task", str(task_path), "--cycle-ms", f"{cyc * 1e3:g}"]
        for spec in inject:
            args += ["--inject", spec]
        if initial is not None:
            args += ["--initial", ",".join(repr(float(x)) for x in initial)]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        deadline = time.monotonic() + SIM_READY_TIMEOUT_S
        line = ""
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.proc.stdout], [], [], 1.0)
            if r:
                line = self.proc.stdout.readline()
                break
            if self.proc.poll() is not None:
                break
        if not line.startswith("ready"):
            err = self.stop()
            raise RuntimeError(f"simulated drives did not start: {line!r} {err}")
        self.ready_line = line.strip()

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return (self.proc.stderr.read() or "").strip() if self.proc.stderr else ""


class Rig:
    """Executor + simulated drives on one bus kind; ``run()`` streams a plan and returns the outcome."""

    def __init__(self, bus: str, tmp_path: pathlib.Path):
        self.bus = bus
        self.tmp = tmp_path
        self._sims: list[SimProcess] = []

    def options(self, task, cyc: float, log: bool = True, **kw: Any):
        from woodctl.bus.executor import options_from_task
        if self.bus == "virtual":
            iface, chan, bitrate = "virtual", f"hil-{time.time_ns()}", 0
        else:
            iface, chan, bitrate = "socketcan", "vcan0", 0
        kw.setdefault("heartbeat_timeout_ms", rig_heartbeat_timeout_ms(task, cyc))
        kw.setdefault("ride_through_s", FREEZE_S)
        if self.bus == "virtual":
            kw.setdefault("others_fifo_below", IN_PROCESS_DRIVES_FIFO_BELOW)
            kw.setdefault("others_fifo_named", IN_PROCESS_DRIVE_THREADS)
        return options_from_task(task, interface=iface, channel=chan, bitrate=bitrate, cycle_s=cyc,
                                 log_path=str(self.tmp / "frames.blf") if log else None, **kw)

    def run(self, plan, task, task_path: pathlib.Path, cyc: float, inject: Sequence[str] = (),
            initial: Sequence[float] | None = None, log: bool = True, **kw: Any):
        """Stream ``plan``; returns (RunOutcome or exception, drive states after the run (virtual) or None)."""
        from woodctl.bus.executor import execute, prepare
        from woodctl.commands.demo import split_injections
        faults, stalls = split_injections(list(inject))
        sigint = [f.at for f in faults if f.kind == "sigint"]
        opts = self.options(task, cyc, log=log, sigint_at=min(sigint) if sigint else None, master_stalls=tuple(stalls),
                            **kw)
        prep = prepare(plan, opts, task_bitrate=task.can.bitrate)
        init = list(task.waypoints[0]) if initial is None else list(initial)
        if self.bus == "virtual":
            from woodctl.sim.drive import start_drives
            drives = start_drives({"interface": "virtual", "channel": opts.channel}, opts.nodes, cyc,
                                  [a.counts_per_unit for a in opts.axes], initial_positions=init,
                                  faults=[f for f in faults if f.on_drive], heartbeat_ms=task.can.heartbeat_ms,
                                  sync_timeout_factor=prep.timeouts.drive_sync_timeout_s / cyc)
            try:
                try:
                    out = execute(prep)
                except Exception as exc:  # refusals are part of what the tests check
                    out = exc
                time.sleep(3 * cyc)
                states = {n: s.name for n, s in drives.states().items()}
            finally:
                drives.stop()
            return out, states
        sim = SimProcess(task_path, cyc, [f.spec() for f in faults if f.on_drive], initial=initial)
        self._sims.append(sim)
        try:
            out = execute(prep)
        except Exception as exc:
            out = exc
        return out, None

    def close(self) -> None:
        for s in self._sims:
            s.stop()


@pytest.fixture(params=["virtual", socketcan_param])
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
