"""Running homing over a bus session: :func:`run_homing`, ``woodctl home`` (:func:`home`), the refusal.

:func:`run_homing` is what ``woodctl stream --home`` calls between bring-up and the
job (:func:`homing_hook` gives the callable :func:`woodctl.bus.executor.execute`
takes as ``before_stream``); :func:`refusal_hook` is the one for a stream without
``--home``: a joint that needs homing whose drive does not report "homed since
power-on" (:data:`woodctl.bus.drive.homing.REFERENCED_OBJECT`) is refused, exit 2, before
anything is enabled.  The sequence is in :mod:`woodctl.bus.drive.homing`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can
import numpy as np

from ...errors import BusError, Interrupted, TaskError, UsageError
from ...task.homing import HomingConfig
from ..config import AxisConfig
from ..host.hostwatch import HostWatch
from ..host.realtime import RealtimeSetup
from ..host.signals import SignalCatcher
from ..loop.cyclic import CyclicLoop
from ..loop.phases import LoopLogic
from ..motion.setpoints import SetpointTable, TableSetpoints
from ..session import BusSession
from .homing import (
    REFERENCED_OBJECT,
    HomingFailed,
    HomingObjects,
    HomingPhase,
    HomingResult,
    back_to_csp,
    failure_line,
    homing_lines,
    homing_objects,
    write_homing,
)

__all__ = [
    "run_homing",
    "homing_hook",
    "refusal_hook",
    "objects_for",
    "hold_table",
    "home",
    "homing_config",
    "stream_hook",
    "dry_run_lines",
]


def objects_for(axes: Sequence[AxisConfig], cfg: HomingConfig) -> list[HomingObjects | None]:
    """Per axis its homing objects in counts, None for an absolute joint."""
    return [
        None if j.absolute else homing_objects(j, a.counts_per_unit, f"can.homing.{a.name}")
        for a, j in zip(axes, cfg.joints, strict=True)
    ]


def hold_table(axes: Sequence[AxisConfig], cycle_s: float) -> SetpointTable:
    """A one-row table (the loop needs a setpoint source; the homing phase never streams it)."""
    n = len(axes)
    z = np.zeros(n)
    cpu = np.array([a.counts_per_unit for a in axes])
    return SetpointTable(np.zeros((1, n), dtype=np.int32), cpu, cycle_s, 1, z, z)


def run_homing(
    s: BusSession, options: Any, timeouts: Any, cfg: HomingConfig, sig: SignalCatcher, rpdo_fmt: str
) -> HomingResult:
    """Home the joints of ``cfg`` over an open, brought-up session (``options``: StreamOptions).

    Returns a :class:`HomingResult` with exit code 0 (every joint homed, mode 8 again, positions read)
    or 4 (a fault: every axis was stopped under control; ``message`` names the joint and the method).
    """
    o = options
    axes = list(o.axes)
    objects = objects_for(axes, cfg)
    for i, h in enumerate(objects):
        if h is not None:
            write_homing(s.sdo_nodes[i], h)
            sig.check()
    phase = HomingPhase(axes, objects, [tuple(g) for g in cfg.order])
    logic = LoopLogic(
        axes,
        o.cycle_s,
        timeouts,
        TableSetpoints(hold_table(axes, o.cycle_s)),
        s.feedback,
        o.heartbeat_timeout_ms,
        rx_alive=s.receiver.alive,
        log_error=lambda: s.log.describe_error() if s.log.error is not None else None,
        signal_flag=sig.flag,
        record_history=False,
        hostwatch=HostWatch(None, s.probes),
        handler=phase,
    )
    loop = CyclicLoop(s.bus, s.log, s.feedback, logic, o.heartbeat_ms, rpdo_format=rpdo_fmt)
    s.log.gate = loop.gate
    res = loop.run(RealtimeSetup(enabled=o.realtime, helpers=[s.receiver.native_id or 0]))
    homed = [h is not None and phase.attained[i] for i, h in enumerate(objects)]
    counts: list[int | None] = [None] * len(axes)
    if res.faults:
        msg = failure_line(res.faults, axes, objects, phase.current())
        code = Interrupted.exit_code if res.exit_reason == "interrupted" else HomingFailed.exit_code
        return HomingResult(code, homed, counts, [None] * len(axes), res, res.faults, msg, phase.attained_s)
    for i, h in enumerate(objects):
        if h is not None:
            counts[i] = back_to_csp(s.sdo_nodes[i])
    pos = [None if c is None else c / a.counts_per_unit for c, a in zip(counts, axes, strict=True)]
    return HomingResult(0, homed, counts, pos, res, [], "", phase.attained_s)


def homing_hook(cfg: HomingConfig, out: Callable[[str], None] | None = None) -> Callable[..., None]:
    """``before_stream`` for :func:`~woodctl.bus.executor.execute`: home, then the job (HomingFailed: exit 4)."""

    def hook(s: BusSession, prep: Any, sig: SignalCatcher, rpdo_fmt: str) -> None:
        r = run_homing(s, prep.options, prep.timeouts, cfg, sig, rpdo_fmt)
        if r.exit_code:
            raise HomingFailed(r.message + "; controlled stop of every axis done")
        if out is not None:
            for a, p, c in zip(prep.options.axes, r.positions, r.positions_counts, strict=True):
                if p is not None:
                    out(f"homed {a.name} (node {a.node}): {p:.6g} ({c} counts)")

    return hook


def refusal_hook(cfg: HomingConfig) -> Callable[..., None]:
    """``before_stream``: refuse (exit 2) a joint that needs homing and whose drive is not homed."""

    def hook(s: BusSession, prep: Any, sig: SignalCatcher, rpdo_fmt: str) -> None:
        import canopen

        index, sub = REFERENCED_OBJECT
        for i, (a, j) in enumerate(zip(prep.options.axes, cfg.joints, strict=True)):
            if j.absolute:
                continue
            try:
                raw = bytes(s.sdo_nodes[i].sdo.upload(index, sub))
                ok = bool(raw) and raw[0] == 1
                why = "reads 0" if raw and not ok else ""
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:  # not known to be homed
                ok, why = False, f"cannot be read ({exc})"
            if not ok:
                raise TaskError(
                    f"can.homing.{a.name}: joint {a.name} (node {a.node}) needs homing and is not homed in this "
                    f"power cycle (0x{index:04X}:{sub} {why}); home it (woodctl home, or stream --home) or declare "
                    f"absolute = true; nothing was enabled"
                )

    return hook


def home(prep: Any, cfg: HomingConfig) -> tuple[HomingResult | None, dict[str, Any], BaseException | None]:
    """``woodctl home``: bus session, bring-up, :func:`run_homing`, release; (result, report, error).

    ``error``: what ended the run before homing could (bring-up: BusError, exit 4; Interrupted: 130); the
    report then has it as ``error``.
    """
    from ..executor import bring_up, listen_first, open_session, release_drives

    o = prep.options
    t_wall = time.time()
    result: HomingResult | None = None
    error: BaseException | None = None
    with SignalCatcher() as sig, open_session(o) as s:
        try:
            listen_first(s, o, sig)  # another master on the bus: exit 2, nothing sent (woodctl.bus.listen)
            rpdo_fmt = bring_up(s, prep, sig)
            result = run_homing(s, o, prep.timeouts, cfg, sig, rpdo_fmt)
            release_drives(s)
        except (BusError, can.CanError, OSError) as exc:
            error = exc if isinstance(exc, BusError) else BusError(f"{o.interface} {o.channel}: {exc}")
        except Interrupted as exc:
            error = exc
        threads = {str(t.native_id): t.name for t in threading.enumerate()}
    objects = objects_for(o.axes, cfg)
    report: dict[str, Any] = {
        "format": "woodctl.home/1",
        "interface": o.interface,
        "channel": o.channel,
        "nodes": list(o.nodes),
        "wall_time_s": time.time() - t_wall,
        "threads": threads,
    }
    if result is not None:
        report["homing"] = result.as_dict(o.axes, objects)
        loop = result.loop
        report["cycles"] = loop.cycles
        report["missed_cycles"] = loop.missed_cycles
        report["stop_kind"] = loop.stop_kind
        report["final_states"] = [s.name if s else None for s in loop.final_states]
    if error is not None:
        report["error"] = str(error)
    return result, report, error


def prepare_homing(options: Any) -> Any:
    """The bus-free checks of ``woodctl home`` (cycle, heartbeats) and its drive settings: a ``Prepared``."""
    from ..executor import Prepared, check_cycle, loop_timeouts
    from .bringup import drive_settings

    o = options
    settings = drive_settings(o, check_cycle(o))
    return Prepared(None, o, hold_table(o.axes, o.cycle_s), None, None, settings, loop_timeouts(o))


def homing_config(task: Any, flag: str) -> Any:
    """The task's ``[can.homing]``, or :class:`UsageError` naming ``flag`` (exit 2)."""
    cfg = task.can.homing
    if cfg is None:
        raise UsageError(f"{flag}: the task has no [can.homing] table (docs/inputs.md): nothing to home")
    return cfg


def stream_hook(task: Any, home: bool, out: Callable[[str], None] | None = None) -> Callable[..., None] | None:
    """``before_stream`` for ``woodctl stream``: homing with ``--home``, else the refusal of unhomed joints."""
    if home:
        return homing_hook(homing_config(task, "--home"), out)
    cfg = task.can.homing
    if cfg is not None and any(j.needs_homing for j in cfg.joints):
        return refusal_hook(cfg)
    return None


def dry_run_lines(task: Any, options: Any) -> list[str]:
    """The homing part of a dry run."""
    return homing_lines(options.axes, homing_config(task, "--home"))
