"""Starting simulated drives: a set in this process (:func:`start_drives`) or in their own (:class:`DrivesProcess`).

In this process, the drives share one bus connection; a notifier thread runs
their receive path and a watchdog thread polls their timeouts, or, with
``threaded=False``, nothing runs by itself (lock-step tests feed frames and
call ``poll`` with an injected clock).  :class:`DrivesProcess` runs
``python -m woodctl.sim`` as a separate process (as real drives are separate
devices), waits for its ready line and stops it with SIGTERM.
:func:`sim_sync_timeout_factor` is the drive-side SYNC timeout simulated
drives get in the demo and the HIL suite.
"""

from __future__ import annotations

import logging
import numbers
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any

import can
import canopen

from ..cia402 import profile
from ..cia402.profile import State
from ..errors import UsageError
from .faults import Injection
from .node import SimDrive, load_drive_od
from .servo import ServoParams
from .switches import SwitchConfig

_log = logging.getLogger(__name__)

__all__ = [
    "SimulatedDrives",
    "start_drives",
    "sim_sync_timeout_factor",
    "SIM_SYNC_TIMEOUT_S",
    "DrivesProcess",
    "start_drives_process",
]

#: bounds of the watchdog thread's poll period (default: half a cycle), s
WATCHDOG_MIN_PERIOD_S = 1e-3
WATCHDOG_MAX_PERIOD_S = 5e-3
#: receive timeout of the notifier thread started for the drives (bounds stop() time), s
NOTIFIER_TIMEOUT_S = 0.05
#: smallest drive-side SYNC timeout of simulated drives that share a host with the executor, s
SIM_SYNC_TIMEOUT_S = 0.020


def sim_sync_timeout_factor(cycle_s: float) -> float:
    """``sync_timeout_factor`` for simulated drives: 1.5 cycles, but at least :data:`SIM_SYNC_TIMEOUT_S`.

    Simulated drives on the executor's host measure its thread hand-overs and
    host stalls, not the bus; sync-loss is still detected, only later.
    """
    return max(profile.SYNC_TIMEOUT_FACTOR, SIM_SYNC_TIMEOUT_S / cycle_s)


def _open_bus(cfg: dict[str, Any]) -> can.BusABC:
    """``can.Bus(**cfg)``; on ``virtual``, the executor's cheap-copy virtual bus (same channel registry)."""
    if cfg.get("interface") == "virtual":
        from ..canbus.vbus import FastVirtualBus

        return FastVirtualBus(**{k: v for k, v in cfg.items() if k != "interface"})
    return can.Bus(**cfg)


def _per_node(name: str, value: Any, n: int, default: float | None = None) -> list[float]:
    if value is None:
        if default is None:
            raise UsageError(f"start_drives {name}: required")
        return [default] * n
    if isinstance(value, numbers.Real):
        return [float(value)] * n
    values = [float(v) for v in value]
    if len(values) != n:
        raise UsageError(f"start_drives {name}: expected {n} values (one per node), got {len(values)}")
    return values


def _network(bus: can.BusABC | canopen.Network | Mapping[str, Any]) -> tuple[canopen.Network, bool]:
    """The network to put the drives on, and whether the bus was opened here."""
    if isinstance(bus, canopen.Network):
        return bus, False
    if isinstance(bus, Mapping):
        return canopen.Network(_open_bus(dict(bus))), True
    return canopen.Network(bus), False


class SimulatedDrives:
    """A set of simulated drives sharing one bus connection.  See :func:`start_drives`."""

    def __init__(
        self,
        bus: can.BusABC | canopen.Network | Mapping[str, Any],
        nodes: Sequence[int],
        cycle_s: float,
        counts_per_unit: float | Sequence[float] = 1e6,
        initial_positions: float | Sequence[float] | None = None,
        faults: Iterable[Injection] = (),
        *,
        servo: ServoParams | None = None,
        quick_stop_decel: float | Sequence[float] = 5.0,
        heartbeat_ms: int = 100,
        following_error_window: float | Sequence[float] | None = None,
        threaded: bool = True,
        clock: Callable[[], float] = time.monotonic,
        watchdog_period_s: float | None = None,
        eds: str | None = None,
        sync_timeout_factor: float = profile.SYNC_TIMEOUT_FACTOR,
        switches: Sequence[SwitchConfig | None] | None = None,
        quirks: Mapping[int, Any] | Sequence[str] | None = None,
    ) -> None:
        from .quirks import apply_quirks, quirks_from

        self._stopped = False
        self._stop_event = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._owns_notifier = False
        self.drives: dict[int, SimDrive] = {}
        nodes = [int(n) for n in nodes]
        if not nodes or len(set(nodes)) != len(nodes):
            raise UsageError(f"start_drives nodes: need distinct node ids, got {nodes!r}")
        n = len(nodes)
        cpu = _per_node("counts_per_unit", counts_per_unit, n)
        q0 = _per_node("initial_positions", initial_positions, n, 0.0)
        dec = _per_node("quick_stop_decel", quick_stop_decel, n)
        few = None if following_error_window is None else _per_node("following_error_window", following_error_window, n)
        injections = list(faults)
        for inj in injections:
            if inj.on_drive and inj.node not in nodes:
                raise UsageError(
                    f"--inject: bad value {inj.spec()!r}: node {inj.node} is not one of the drives {nodes}"
                )
        ods = {node: load_drive_od(eds, node) for node in nodes}  # bad EDS: one line before any bus work
        self.threaded = threaded
        self.cycle_s = float(cycle_s)
        self.network, self._owns_bus = _network(bus)
        try:
            for i, node in enumerate(nodes):
                self.drives[node] = SimDrive(
                    node,
                    self.network,
                    cycle_s=cycle_s,
                    counts_per_unit=cpu[i],
                    initial_position=q0[i],
                    servo=servo,
                    quick_stop_decel=dec[i],
                    heartbeat_ms=heartbeat_ms,
                    following_error_window=None if few is None else few[i],
                    injections=injections,
                    clock=clock,
                    od=ods[node],
                    sync_timeout_factor=sync_timeout_factor,
                    switches=None if switches is None else switches[i],
                )
            for node, q in quirks_from(quirks, nodes).items():
                apply_quirks(self.drives[node], q)
            if threaded and self.network.notifier is None:
                # what Network.connect() does for an existing bus, with a short receive timeout (quick stop())
                assert self.network.bus is not None
                self.network.notifier = can.Notifier(self.network.bus, self.network.listeners, NOTIFIER_TIMEOUT_S)
                self._owns_notifier = True
            for d in self.drives.values():
                d.boot()
        except BaseException:
            self.stop()
            raise
        if threaded:
            period = watchdog_period_s or min(max(self.cycle_s / 2, WATCHDOG_MIN_PERIOD_S), WATCHDOG_MAX_PERIOD_S)
            self._watchdog = threading.Thread(
                target=self._watch, args=(period,), name="woodctl-sim-watchdog", daemon=True
            )
            self._watchdog.start()

    def _watch(self, period: float) -> None:
        drives = list(self.drives.values())
        while not self._stop_event.wait(period):
            for d in drives:
                try:
                    d.poll()
                except Exception:  # a broken drive must not kill the others' watchdogs
                    _log.exception("watchdog of drive %d", d.id)

    # -------------------------------------------------------------- access

    def __getitem__(self, node: int) -> SimDrive:
        return self.drives[node]

    def __iter__(self) -> Iterator[SimDrive]:
        return iter(self.drives.values())

    def __len__(self) -> int:
        return len(self.drives)

    @property
    def nodes(self) -> list[int]:
        """Node ids, in the order given."""
        return list(self.drives)

    def states(self) -> dict[int, State]:
        """CiA 402 state per node."""
        return {n: d.state for n, d in self.drives.items()}

    # -------------------------------------------------------------- lock-step

    def feed(self, msg: can.Message) -> None:
        """Deliver one frame to the drives as the notifier would (lock-step mode)."""
        self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)

    def sync(self) -> None:
        """Deliver one SYNC to every drive (lock-step mode)."""
        self.network.notify(profile.SYNC_COB_ID, bytearray(), 0.0)

    def poll(self, now: float | None = None) -> None:
        """Run every drive's watchdog check once (lock-step mode)."""
        for d in self.drives.values():
            d.poll(now)

    # -------------------------------------------------------------- life cycle

    def stop(self) -> None:
        """Stop heartbeats, watchdog and (if started here) the notifier; close an owned bus.  Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        self._stop_event.set()
        wd = self._watchdog
        if wd is not None and wd is not threading.current_thread():
            wd.join(timeout=1.0)
        drives = list(self.drives.values())
        for d in drives:
            d.node.nmt.stop_heartbeat()
        net = getattr(self, "network", None)
        if net is None:
            return
        if self._owns_notifier and net.notifier is not None:
            net.notifier.stop(timeout=1.0)
            net.notifier = None
        for d in drives:
            try:
                d.close()
            except Exception:
                _log.exception("closing drive %d", d.id)
        if self._owns_bus and net.bus is not None:
            net.bus.shutdown()

    def __enter__(self) -> SimulatedDrives:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_drives(
    bus: can.BusABC | canopen.Network | Mapping[str, Any],
    nodes: Sequence[int],
    cycle_s: float,
    counts_per_unit: float | Sequence[float] = 1e6,
    initial_positions: float | Sequence[float] | None = None,
    faults: Iterable[Injection] = (),
    **options: Any,
) -> SimulatedDrives:
    """Start simulated CiA 402 CSP drives on a bus in this process; returns when all have booted.

    Parameters
    ----------
    bus : can.BusABC, canopen.Network or mapping
        Where the drives live.  A mapping is passed to ``can.Bus(**bus)``
        (e.g. ``{"interface": "virtual", "channel": "demo-1"}``) and the bus is
        closed by ``stop()``.  A ``can.BusABC`` must be the drives' own
        instance (a bus does not receive its own frames, so do not pass the
        executor's); it is not closed by ``stop()``.  A connected
        ``canopen.Network`` is used as is (its notifier thread then runs the drives).
    nodes : sequence of int
        Node ids, one drive (axis) each, e.g. ``[1, 2, 3, 4]``.
    cycle_s : float
        Cycle, s: the drives' stored 0x1006 (µs) and 0x60C2; the executor may
        overwrite both over SDO.  The servo model runs at 0x60C2 (else 0x1006).
    counts_per_unit : float or sequence of float
        Encoder counts per m or rad, per node (or one for all).
    initial_positions : float or sequence of float, optional
        Actual position of each axis at power-on, m or rad (default 0).
    faults : iterable of Injection
        From :func:`woodctl.sim.faults.parse_inject`; executor-side kinds are
        ignored, drive kinds must name one of ``nodes``.  ``at`` counts from
        the moment that drive first enters OPERATION_ENABLED, in SYNCs x cycle.
    **options
        servo : ServoParams (default wn = 2*pi*40 rad/s, zeta = 0.9, k_ff = 1);
        quick_stop_decel : float or sequence, units/s^2 (default 5.0), stored as 0x6085;
        heartbeat_ms : int, stored producer heartbeat 0x1017 (default 100; 0 = off);
        following_error_window : float or sequence, units (default: the EDS' 0x6065);
        threaded : bool (default True; False = lock-step: call ``feed``, ``sync``, ``poll`` yourself);
        clock : callable, drive clock in s (default ``time.monotonic``);
        watchdog_period_s : float (default cycle/2 clipped to 1..5 ms);
        sync_timeout_factor : float, SYNC watchdog limit in cycles of 0x1006 (default 1.5);
        eds : str, another EDS (a foreign drive's; objects it lacks: ``docs/sim.md``);
        switches : sequence of SwitchConfig or None, per node (home/limit switches, index, power-on offset).
        quirks : ``--quirks`` strings or ``{node: Quirks}`` (:mod:`woodctl.sim.quirks`).

    Returns
    -------
    SimulatedDrives
        ``drives[node]`` is the :class:`~woodctl.sim.node.SimDrive`;
        ``.states()``, ``.stop()``; usable as a context manager.

    Raises
    ------
    woodctl.errors.UsageError, woodctl.errors.TaskError
        (exit 2) bad arguments, an injection for another node, an EDS that
        does not parse or lacks an object the simulated drive needs.
    """
    return SimulatedDrives(bus, nodes, cycle_s, counts_per_unit, initial_positions, faults, **options)


def _csv(values: Any) -> str:
    if isinstance(values, numbers.Real):
        return repr(float(values))
    return ",".join(repr(float(v)) for v in values)


class DrivesProcess:
    """Simulated drives in their own process: ``python -m woodctl.sim``, started and ready on return.

    Parameters
    ----------
    interface, channel : str
        The python-can bus (e.g. ``"localcan"``, ``"demo-1"``).
    nodes : sequence of int
    cycle_s : float
        Cycle, s (the drives' stored 0x1006 / 0x60C2).
    counts_per_unit, initial_positions : float or sequence of float, optional
        Per node (or one for all); default 1e6 counts per unit and 0.
    injections : iterable of Injection
        Drive-side ones are passed on (``--inject``), the others are left to the executor.
    heartbeat_ms : int, optional
        Stored producer heartbeat 0x1017 (default 100).
    sync_timeout_factor : float, optional
        Drive-side SYNC timeout in cycles of 0x1006 (default 1.5; see :func:`sim_sync_timeout_factor`).
    eds : str, optional
        EDS of the drives.
    rt_priority : int
        SCHED_FIFO priority of every thread of the process, 1..99 (0: normal scheduling).
    following_error_window, quick_stop_decel : float or sequence, optional
        Stored 0x6065 (units) and 0x6085 (units/s^2).
    ready_timeout_s : float
        How long to wait for the ready line.
    extra_args : sequence of str
        More flags for ``python -m woodctl.sim``.

    Attributes
    ----------
    ready_line : str
        The line the process printed when every drive had booted.
    pid : int
    argv : list of str
        The command line.

    Raises
    ------
    woodctl.errors.UsageError
        (exit 2) the process refused its flags (its one-line message).
    woodctl.errors.BusError
        (exit 4) the process died or was not ready within ``ready_timeout_s``.
    """

    def __init__(
        self,
        interface: str,
        channel: str,
        nodes: Sequence[int],
        cycle_s: float,
        counts_per_unit: float | Sequence[float] | None = None,
        initial_positions: float | Sequence[float] | None = None,
        injections: Iterable[Injection] = (),
        *,
        heartbeat_ms: int | None = None,
        sync_timeout_factor: float | None = None,
        eds: str | None = None,
        rt_priority: int = 0,
        following_error_window: float | Sequence[float] | None = None,
        quick_stop_decel: float | Sequence[float] | None = None,
        ready_timeout_s: float = 60.0,
        extra_args: Sequence[str] = (),
    ) -> None:
        import subprocess
        import sys
        import tempfile

        argv = [
            sys.executable,
            "-m",
            "woodctl.sim",
            "--interface",
            interface,
            "--channel",
            channel,
            "--nodes",
            ",".join(str(int(n)) for n in nodes),
            "--cycle-ms",
            f"{cycle_s * 1e3!r}",
            "--exit-with-parent",
        ]
        for flag, value in (
            ("--counts-per-unit", counts_per_unit),
            ("--initial", initial_positions),
            ("--following-error", following_error_window),
            ("--quick-stop-decel", quick_stop_decel),
        ):
            if value is not None:
                argv += [flag, _csv(value)]
        for flag, setting in (
            ("--heartbeat-ms", heartbeat_ms),
            ("--sync-timeout-factor", sync_timeout_factor),
            ("--eds", eds),
        ):
            if setting is not None:
                argv += [flag, str(setting)]
        if rt_priority:
            argv += ["--rt-priority", str(int(rt_priority))]
        for inj in injections:
            if inj.on_drive:
                argv += ["--inject", inj.spec()]
        self.argv = argv + list(extra_args)
        self._stderr = tempfile.TemporaryFile(mode="w+", prefix="woodctl-sim-")  # noqa: SIM115 - closed by stop()
        self._stderr_text: str | None = None
        self.proc = subprocess.Popen(
            self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._stderr, text=True
        )
        self.pid = self.proc.pid
        self.ready_line = self._wait_ready(ready_timeout_s)

    def _wait_ready(self, timeout_s: float) -> str:
        import select

        from ..errors import BusError

        out = self.proc.stdout
        assert out is not None
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline:
            readable, _, _ = select.select([out], [], [], min(0.5, max(0.0, deadline - time.monotonic())))
            if readable:
                line = out.readline()
                break
            if self.proc.poll() is not None:
                break
        if line.startswith("ready"):
            return line.strip()
        exited = self.proc.poll()
        code = self.stop()
        err = " ".join(self.stderr.split()) or "(nothing on stderr)"
        if code == UsageError.exit_code:
            raise UsageError(err.removeprefix("python -m woodctl.sim: error: "))
        what = f"exited with {code}" if exited is not None else f"not ready within {timeout_s:g} s"
        raise BusError(f"simulated drives ({' '.join(self.argv[2:8])}): {what}: {err}")

    @property
    def returncode(self) -> int | None:
        """The exit code once the process ended (0 after a clean stop), else None."""
        return self.proc.poll()

    @property
    def stderr(self) -> str:
        """What the process wrote on stderr (complete after :meth:`stop`)."""
        if self._stderr_text is not None:
            return self._stderr_text
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read()

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, wait (SIGKILL after ``timeout_s``); returns the exit code.  Idempotent."""
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._stderr_text is None:
            self._stderr_text = self.stderr
            self._stderr.close()
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        return self.proc.returncode

    def __enter__(self) -> DrivesProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_drives_process(*args: Any, **kwargs: Any) -> DrivesProcess:
    """Start simulated drives in their own process; returns when they are up (arguments: :class:`DrivesProcess`)."""
    return DrivesProcess(*args, **kwargs)
