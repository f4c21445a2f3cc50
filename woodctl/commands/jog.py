"""``woodctl jog TASK --interface I --channel C [--speed S] [--deadman-ms MS] [--script FILE]``.

Brings the drives up, reads where the axes stand and runs the cyclic loop with the jog as the setpoint
source (:class:`woodctl.bus.operator.jog.Jog`: jog speed and acceleration ``S`` x each joint's v_max and a_max, the
range ends, a deadman).  On a terminal: ``1``..``9`` choose the joint, ``+`` / ``-`` (held: the key
repeats) jog continuously, ``]`` / ``[`` step by the increment, ``i`` cycles the increment (0.1 / 1 / 10
mm or mrad), space stops, ``q`` ends.  Without a terminal (or with ``--script``) the commands are read
as lines: ``select N`` (1-based), ``step D`` (m or rad), ``hold +1|-1 SECONDS`` (key events every 20
ms), ``wait SECONDS``, ``stop``, ``quit`` (added at the end when missing); a bad line is exit 2 before the
bus is opened.  Every end is the brake-safe end; exit codes as ``woodctl stream``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import replace
from typing import Any

from ..base.numbers import number_type
from . import move as _move
from . import stream as _stream
from ._common import bitrate_flag, cycle_ms_flag, nodes_flag, ride_ms_flag

#: key events of a scripted ``hold``, s apart (a terminal's key repeat is 30-50 ms)
HOLD_PERIOD_S = 0.02


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``woodctl jog``."""
    p.add_argument("task", metavar="TASK", help="task file (limits, ranges, [can] settings)")
    p.add_argument("--interface", required=True, help="python-can interface: socketcan, localcan, ...")
    p.add_argument("--channel", required=True, help="python-can channel, e.g. vcan0")
    p.add_argument(
        "--speed", type=_move.speed_flag, default=0.25, metavar="S", help="jog speed and acceleration: S x v_max, a_max"
    )
    p.add_argument(
        "--deadman-ms",
        type=number_type("--deadman-ms", 10.0, 2000.0, unit="ms"),
        default=150.0,
        metavar="MS",
        help="deadman time, ms in [10, 2000] (default 150)",
    )
    p.add_argument("--script", default=None, metavar="FILE", help="commands from FILE ('-': stdin) instead of keys")
    p.add_argument("--bitrate", type=bitrate_flag, default=None, help="bus bit rate for the load check (0: none)")
    p.add_argument("--nodes", type=nodes_flag, default=None, help="node id per joint (default: the task's)")
    p.add_argument("--cycle-ms", type=cycle_ms_flag, default=None, help="cycle period, ms (default: the task's)")
    p.add_argument("--log", default=None, metavar="FILE", help="frame log, .blf or .asc")
    p.add_argument("--report", default=None, metavar="FILE", help="metrics report, JSON")
    p.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO / CPU affinity")
    p.add_argument("--ride-through-ms", type=ride_ms_flag, default=None, metavar="MS", help="as woodctl stream")
    p.set_defaults(override=1.0)


def parse_script(text: str, n_joints: int, source: str) -> list[tuple[str, float, float]]:
    """Script lines -> ``(command, value, seconds)``; UsageError (exit 2) naming the line otherwise."""
    from ..errors import UsageError

    out: list[tuple[str, float, float]] = []
    for no, raw in enumerate(text.splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        cmd, args = words[0], words[1:]
        try:
            nums = [float(a) for a in args]
        except ValueError:
            raise UsageError(f"{source}:{no}: {raw.strip()!r}: arguments must be numbers") from None
        want = {"select": 1, "step": 1, "hold": 2, "wait": 1, "stop": 0, "quit": 0}.get(cmd)
        if want is None or len(nums) != want:
            raise UsageError(
                f"{source}:{no}: {raw.strip()!r}: expected select N | step D | hold +1|-1 S | wait S | stop | quit"
            )
        if cmd == "select" and not (nums[0] == int(nums[0]) and 1 <= nums[0] <= n_joints):
            raise UsageError(f"{source}:{no}: select {args[0]}: joints are 1..{n_joints}")
        if cmd in ("hold", "wait") and not 0 <= nums[-1] <= 3600:
            raise UsageError(f"{source}:{no}: {cmd}: seconds must be in [0, 3600], got {args[-1]}")
        out.append((cmd, nums[0] if nums else 0.0, nums[-1] if cmd in ("hold", "wait") else 0.0))
    if not out or out[-1][0] != "quit":
        out.append(("quit", 0.0, 0.0))
    return out


def run_script(jog: Any, commands: list[tuple[str, float, float]]) -> None:
    """Feed ``commands`` to ``jog`` in real time (from the first streaming cycle on)."""
    for cmd, value, seconds in commands:
        if cmd == "select":
            jog.select(int(value) - 1)
        elif cmd == "step":
            jog.step(value)
        elif cmd == "hold":
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                jog.press(value)
                time.sleep(HOLD_PERIOD_S)
        elif cmd == "wait":
            time.sleep(seconds)
        elif cmd == "stop":
            jog.stop()
        else:
            jog.quit()


def jog_replan(task: Any, opts: Any, speed: float, deadman_s: float, holder: dict) -> Any:
    """The executor's ``replan``: actual counts -> a Prepared whose STREAM source is a :class:`Jog`."""
    from ..bus.executor import prepare
    from ..bus.motion.ptp import plan_ptp
    from ..bus.operator.jog import Jog, JogAxis
    from ..trajectory import limits_of

    def replan(counts: list[int]) -> Any:
        q = [c / a.counts_per_unit for c, a in zip(counts, opts.axes, strict=True)]
        prep = prepare(plan_ptp(q, q, limits_of(task.joints), speed, source="jog"), opts)
        axes = [
            JogAxis(j.name, a.counts_per_unit, j.range[0], j.range[1], speed * j.v_max, speed * j.a_max)
            for j, a in zip(task.joints, opts.axes, strict=True)
        ]
        jog = Jog(counts, axes, opts.cycle_s, deadman_s)
        holder["jog"] = jog
        return replace(prep, source=jog)

    return replan


def _feeder(holder: dict, commands: list[tuple[str, float, float]] | None, stop: threading.Event) -> None:
    """Wait until the jog streams, then run the script (or the terminal keys when ``commands`` is None)."""
    while not stop.is_set():
        jog = holder.get("jog")
        if jog is not None and jog.k > 0:
            break
        time.sleep(0.01)
    else:
        return
    if commands is not None:
        run_script(jog, commands)
    else:
        from ..bus.operator.jogkeys import read_keys

        read_keys(jog, sys.stdin, sys.stderr, stop)


def run(ns: argparse.Namespace) -> int:
    """Entry point of ``woodctl jog``."""
    from ..base.inputs import read_capped
    from ..bus.executor import execute
    from ..errors import UsageError
    from ..task import load_task

    _stream.check_outputs(ns)
    if not 10.0 <= ns.deadman_ms <= 2000.0:
        raise UsageError(f"--deadman-ms: must be in [10, 2000] ms, got {ns.deadman_ms:g}")
    task = load_task(ns.task)
    commands = None
    if ns.script is not None or not sys.stdin.isatty():
        name = ns.script if ns.script not in (None, "-") else "<stdin>"
        try:
            if name == "<stdin>":
                text = sys.stdin.read()
            else:  # a regular file, capped (a FIFO or device is refused before it is opened: no hang)
                text = read_capped(ns.script, 1 << 20, "jog script (--script)").decode("utf-8", errors="replace")
        except OSError as exc:
            raise UsageError(f"--script: cannot read {ns.script}: {exc.strerror}") from None
        commands = parse_script(text, task.n_joints, name)
    opts = replace(_move.options(ns, task), path_clock=False)
    _stream.check_eds(opts)
    holder: dict = {}
    stop = threading.Event()
    feeder = threading.Thread(target=_feeder, args=(holder, commands, stop), name="woodctl-jog-input", daemon=True)
    feeder.start()
    from ..bus.executor import prepare
    from ..bus.motion.ptp import plan_ptp
    from ..trajectory import limits_of

    q = [0.5 * (j.range[0] + j.range[1]) for j in task.joints]  # bus-free checks on a standstill
    prep = prepare(plan_ptp(q, q, limits_of(task.joints), ns.speed), opts, task_bitrate=task.can.bitrate)
    try:
        result = execute(replace(prep, replan=jog_replan(task, opts, ns.speed, ns.deadman_ms * 1e-3, holder)))
    finally:
        stop.set()
    jog = holder.get("jog")
    if jog is not None:
        where = ", ".join(f"{a.name} {p:.6g}" for a, p in zip(jog.axes, jog.p, strict=True))
        print(f"jog: {len(jog.log)} commands; stands at {where}", file=sys.stdout)
    return _stream.finish(result, "woodctl jog", sys.stdout)
