"""``woodctl home TASK --interface I --channel C``: home the joints of ``[can.homing]`` (CiA 402 mode 6).

Brings the drives up like ``woodctl stream`` (limits inside the drives included), writes
the homing objects and mode 6 (each read back), runs the cyclic loop with every watchdog
while the groups of ``can.homing.order`` home in turn, switches back to mode 8 and prints
the homed positions.  Exit 0 homed; 2 bad input (one line naming the field or flag); 4 a
homing error, a timeout, a drive fault or a lost heartbeat (every axis stopped under
control; one line naming the joint and the method); 130 interrupted.  ``woodctl stream
--home`` uses :func:`woodctl.bus.drive.homing_run.stream_hook`.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl home``."""
    from ._common import bitrate_flag, cycle_ms_flag, nodes_flag, ride_ms_flag

    p.add_argument("task", metavar="TASK", help="task file with a [can.homing] table")
    p.add_argument("--interface", required=True, help="python-can interface: socketcan, virtual, localcan, ...")
    p.add_argument("--channel", required=True, help="python-can channel, e.g. vcan0")
    p.add_argument("--bitrate", type=bitrate_flag, default=None, help="bus bit rate, bit/s (default: the task's)")
    p.add_argument("--nodes", type=nodes_flag, default=None, help="node id per joint (default: the task's)")
    p.add_argument("--cycle-ms", type=cycle_ms_flag, default=None, help="cycle period, ms (default: the task's)")
    p.add_argument("--log", default=None, metavar="FILE", help="frame log, .blf or .asc")
    p.add_argument("--report", default=None, metavar="FILE", help="homing report, JSON")
    p.add_argument("--no-realtime", action="store_true", help="no SCHED_FIFO / memory locking")
    p.add_argument(
        "--ride-through-ms", type=ride_ms_flag, default=None, help="ride through host freezes this long (as stream)"
    )
    p.add_argument("--dry-run", action="store_true", help="print the bring-up and homing sequence; open no bus")


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl home``."""
    from ..bus.drive.homing_run import dry_run_lines, home, homing_config, prepare_homing
    from ..bus.report import write_report
    from ..task import load_task
    from .stream import check_eds, check_outputs, options_from_flags

    check_outputs(ns)
    task = load_task(ns.task)
    cfg = homing_config(task, ns.task)
    opts = options_from_flags(task, ns)
    check_eds(opts)
    prep = prepare_homing(opts)
    out = sys.stdout
    if ns.dry_run:
        print(f"dry run: home {ns.task} on {ns.interface} {ns.channel} (no bus opened)", file=out)
        for line in [*prep.bringup_lines(), *dry_run_lines(task, opts)]:
            print("  " + line, file=out)
        return 0
    if not any(j.needs_homing for j in cfg.joints):
        print("every joint is absolute = true: nothing to home", file=out)
        return 0
    result, report, error = home(prep, cfg)
    if ns.report:
        write_report(report, ns.report)
    if error is not None:
        raise error
    assert result is not None
    for j in report["homing"]["joints"]:
        if j["homed"] and j["position"] is not None:
            print(
                f"homed {j['name']} (node {j['node']}, method {j['method']}): {j['position']:.9g} "
                f"({j['position_counts']} counts; home offset {j['offset_counts']} counts) in {j['time_s']:.3f} s",
                file=out,
            )
    if result.exit_code:
        sys.stderr.write(f"woodctl home: {result.message}; controlled stop of every axis done\n")
    return result.exit_code
