"""Simulated CiA 402 drives as their own process.

    python -m woodctl.sim --interface localcan --channel demo --nodes 1-4 [--cycle-ms 2] [--inject SPEC ...]
        [--initial 0.8,1.2,3.141,0.0] [--counts-per-unit C[,C...]] [--task FILE] [--heartbeat-ms 100]
        [--quick-stop-decel D[,D...]] [--following-error W[,W...]] [--wn-hz 40] [--zeta 0.9]
        [--sync-timeout-factor 1.5] [--eds FILE] [--rt-priority N] [--exit-with-parent]
        [--home-switch ...] [--limit-switches ...] [--index-period ...] [--power-on-offset ... | --power-on-seed S]
        [--quirks [node=N:]NAME[=VALUE]:... ...]   (real-drive quirks: woodctl.sim.quirks, docs/sim.md)

Prints exactly one line on stdout when every drive has booted::

    ready nodes=1,2,3,4 interface=localcan channel=demo cycle_ms=2

(plus `` realtime=fifo:N`` or `` realtime=refused`` with ``--rt-priority``),
then runs until SIGTERM or SIGINT (or, with ``--exit-with-parent``, until the
process that started it is gone), stops the drives and exits 0 with one
summary line on stderr.  ``--task FILE`` gives defaults (nodes, cycle,
counts, heartbeat, following error from ``[can]``, initial positions from the
first waypoint); explicit flags win.  Bad flags: one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Sequence

from ..cia402 import profile
from ..errors import UsageError, WoodctlError, one_line
from . import switches

PROG = "python -m woodctl.sim"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(one_line(message))


def parse_nodes(text: str) -> list[int]:
    """``"1-4"``, ``"1,2,5"`` or ``"1-2,7"`` -> node ids."""
    nodes: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x, 0) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                nodes.extend(range(lo, hi + 1))
            else:
                nodes.append(int(part, 0))
    except ValueError:
        raise UsageError(f"--nodes: bad value {text!r}: expected e.g. 1-4 or 1,2,3") from None
    if not nodes or len(set(nodes)) != len(nodes) or not all(1 <= n <= 127 for n in nodes):
        raise UsageError(f"--nodes: bad value {text!r}: need distinct node ids in 1..127")
    return nodes


def _floats(flag: str, text: str | None, n: int) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"{flag}: bad value {text!r}: expected numbers separated by commas") from None
    if len(values) == 1:
        values = values * n
    if len(values) != n:
        raise UsageError(f"{flag}: bad value {text!r}: expected 1 or {n} values (one per node)")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="simulated CiA 402 CSP servo drives on a CAN bus")
    p.add_argument("--interface", default="socketcan", help="python-can interface (default socketcan)")
    p.add_argument("--channel", default="vcan0", help="python-can channel (default vcan0)")
    p.add_argument("--bitrate", type=int, default=None, help="bitrate, bit/s (if the interface needs one)")
    p.add_argument("--nodes", default=None, help="node ids, e.g. 1-4 (default 1-4 or the task's)")
    p.add_argument("--cycle-ms", type=float, default=None, help="cycle, ms (stored 0x1006/0x60C2; default 2)")
    p.add_argument(
        "--inject", action="append", default=[], metavar="SPEC", help="fault, e.g. stall:node=1:at=2.0 (repeatable)"
    )
    p.add_argument("--initial", default=None, help="initial positions, m or rad, comma separated")
    p.add_argument("--counts-per-unit", default=None, help="encoder counts per m or rad (one or per node)")
    p.add_argument("--task", default=None, help="task file: defaults for nodes, cycle, counts, initial positions")
    p.add_argument("--heartbeat-ms", type=int, default=None, help="stored producer heartbeat 0x1017, ms")
    p.add_argument("--quick-stop-decel", default=None, help="quick-stop deceleration, units/s^2 (default 5)")
    p.add_argument("--following-error", default=None, help="stored following-error window 0x6065, units")
    p.add_argument("--wn-hz", type=float, default=40.0, help="servo natural frequency, Hz (default 40)")
    p.add_argument("--zeta", type=float, default=0.9, help="servo damping ratio (default 0.9)")
    p.add_argument(
        "--sync-timeout-factor",
        type=float,
        default=None,
        help="drive-side SYNC timeout in cycles of 0x1006 (default 1.5)",
    )
    p.add_argument("--eds", default=None, help="EDS of the drives (default: the simulated drive's own)")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="run every thread at SCHED_FIFO with this priority 1..99 (default 0: normal scheduling)",
    )
    p.add_argument("--exit-with-parent", action="store_true", help="stop when the starting process is gone")
    switches.add_arguments(p)
    p.add_argument(
        "--quirks",
        action="append",
        default=[],
        metavar="SPEC",
        help="real-drive quirks, e.g. node=2:late-mode=0.3:slow-enable=2.5 (repeatable; docs/sim.md)",
    )
    return p


def _config(ns: argparse.Namespace) -> dict:
    from .faults import parse_injects

    nodes = cycle_ms = cpu = initial = hb = few = None
    if ns.task is not None:
        from ..task import load_task

        task = load_task(ns.task)
        nodes = list(task.can.nodes)
        cycle_ms = task.can.cycle_ms
        cpu = list(task.can.counts_per_unit)
        initial = [float(x) for x in task.waypoints[0]]
        hb = task.can.heartbeat_ms
        few = list(task.can.following_error)
    if ns.nodes is not None:
        nodes = parse_nodes(ns.nodes)
    nodes = nodes or [1, 2, 3, 4]
    n = len(nodes)
    cycle_ms = ns.cycle_ms if ns.cycle_ms is not None else (cycle_ms or 2.0)
    if not cycle_ms > 0:
        raise UsageError(f"--cycle-ms: bad value {ns.cycle_ms!r}: must be > 0")
    cpu = _floats("--counts-per-unit", ns.counts_per_unit, n) or (cpu if cpu and len(cpu) == n else [1e6] * n)
    initial = _floats("--initial", ns.initial, n) or (initial if initial and len(initial) == n else [0.0] * n)
    few = _floats("--following-error", ns.following_error, n) or (few if few and len(few) == n else None)
    decel = _floats("--quick-stop-decel", ns.quick_stop_decel, n) or [5.0] * n
    hb = ns.heartbeat_ms if ns.heartbeat_ms is not None else (hb if hb is not None else 100)
    if not 0 <= hb <= 65535:
        raise UsageError(f"--heartbeat-ms: bad value {hb!r}: must be 0..65535")
    if any(c <= 0 for c in cpu):
        raise UsageError(f"--counts-per-unit: bad value {ns.counts_per_unit!r}: must be > 0")
    if any(d <= 0 for d in decel):
        raise UsageError(f"--quick-stop-decel: bad value {ns.quick_stop_decel!r}: must be > 0")
    faults = parse_injects(ns.inject)
    for f in faults:
        if f.on_drive and f.node not in nodes:
            raise UsageError(f"--inject: bad value {f.spec()!r}: node {f.node} is not one of --nodes {nodes}")
    factor = profile.SYNC_TIMEOUT_FACTOR if ns.sync_timeout_factor is None else ns.sync_timeout_factor
    if not (math.isfinite(factor) and factor >= 1.0):
        raise UsageError(f"--sync-timeout-factor: bad value {ns.sync_timeout_factor!r}: must be >= 1 (cycles)")
    if not 0 <= ns.rt_priority <= 99:
        raise UsageError(f"--rt-priority: bad value {ns.rt_priority!r}: must be 0 (off) or 1..99")
    return {
        "nodes": nodes,
        "cycle_s": cycle_ms / 1000.0,
        "cpu": cpu,
        "initial": initial,
        "few": few,
        "decel": decel,
        "hb": hb,
        "faults": faults,
        "sync_timeout_factor": factor,
        "switches": switches.configs(ns, cpu),
        "quirks": _quirks(ns.quirks, nodes),
    }


def _quirks(specs: list[str], nodes: list[int]) -> dict:
    from .quirks import parse_quirks

    return parse_quirks(specs, nodes)


def _realtime(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for this process (threads started later inherit it); the ready-line note."""
    if not priority:
        return ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return " realtime=refused"
    return f" realtime=fifo:{priority}"


def _start(ns: argparse.Namespace, cfg: dict):
    """The drives on the bus, or a one-line UsageError when the bus cannot be opened."""
    from .node import load_drive_od
    from .rig import start_drives
    from .servo import ServoParams

    if ns.eds is not None:
        load_drive_od(ns.eds, cfg["nodes"][0], flag="--eds")  # bad EDS: named by its flag
    servo = ServoParams(wn=2 * math.pi * ns.wn_hz, zeta=ns.zeta)
    bus_cfg = {"interface": ns.interface, "channel": ns.channel}
    if ns.bitrate is not None:
        bus_cfg["bitrate"] = ns.bitrate
    try:
        return start_drives(
            bus_cfg,
            cfg["nodes"],
            cfg["cycle_s"],
            cfg["cpu"],
            cfg["initial"],
            cfg["faults"],
            servo=servo,
            quick_stop_decel=cfg["decel"],
            heartbeat_ms=cfg["hb"],
            following_error_window=cfg["few"],
            sync_timeout_factor=cfg["sync_timeout_factor"],
            eds=ns.eds,
            switches=cfg["switches"],
            quirks=cfg["quirks"],
        )
    except WoodctlError:
        raise
    except Exception as exc:  # OSError, ImportError, can.CanError and friends
        raise UsageError(
            f"--interface/--channel: cannot open {ns.interface}:{ns.channel}: {one_line(str(exc))}"
        ) from None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the drives until SIGTERM/SIGINT (or the parent's exit); returns the exit code."""
    from .rtthreads import fifo_every_thread

    try:
        ns = build_parser().parse_args(argv)
        cfg = _config(ns)
        stop = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
        parent = os.getppid()
        rt = _realtime(ns.rt_priority)
        drives = _start(ns, cfg)
        rt = fifo_every_thread(ns.rt_priority, rt)
        with drives:
            sys.stdout.write(
                f"ready nodes={','.join(map(str, cfg['nodes']))} interface={ns.interface} "
                f"channel={ns.channel} cycle_ms={cfg['cycle_s'] * 1000:g}{rt}\n"
            )
            sys.stdout.flush()
            while not stop.wait(0.2):
                if ns.exit_with_parent and os.getppid() != parent:
                    break
            summary = " ".join(f"{n}:{d.state.name}" for n, d in drives.drives.items())
        sys.stderr.write(f"{PROG}: stopped; {summary}\n")
        return 0
    except WoodctlError as exc:
        sys.stderr.write(f"{PROG}: error: {one_line(str(exc))}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
