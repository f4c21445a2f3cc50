"""The metrics report of a run (``stream --report``, ``demo --json``), built from the loop's result.

Fields: ``cycle_s, cycles, missed_cycles, tpdo_late, lateness_us {p50, p99,
max}, cpu_us_per_cycle {p50, p99}, frames_sent, frames_received, log_path,
log_frames, faults [{time_s, node, kind, detail}], stop_latency_s,
stop_kind, stop_duration_s, host_freezes [{time_s, ms, steal_ms, cpus}],
operator {override, events, intervals}, exit_reason, joints [...]`` and
``info`` (context: bus, realtime set-up, stalls, thread names, path clock);
docs/executor.md ("Report") defines each.
The file is written atomically (:mod:`woodctl.base.outputs`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..base.outputs import write_text
from .log import FrameLog
from .loop.faultlog import Fault

__all__ = ["build_report", "write_report", "summary_line"]


def _pct(values: Any, scale: float) -> dict[str, float | None]:
    """p50, p99 and max of an int64 buffer (``array('q')``) or a sequence of numbers, scaled."""
    if values is None or len(values) == 0:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=float)
    a = a * scale
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def build_report(
    prep: Any, res: Any, log: FrameLog | None, faults: Sequence[Fault], exit_reason: str, info: dict[str, Any]
) -> dict[str, Any]:
    """The metrics report of one run (``res`` is the LoopResult, None when the loop never ran)."""
    axes = prep.options.axes
    joints = []
    for i, ax in enumerate(axes):
        st = res.stats[i] if res is not None and res.stats else None
        fs = res.final_states[i] if res is not None and res.final_states else None
        joints.append(
            {
                "name": ax.name,
                "node": ax.node,
                "final_error": float(res.final_error[i]) if res is not None and res.final_error else None,
                "max_following_error": st.max_following_error if st else None,
                "max_est_velocity": st.max_est_velocity if st else None,
                "max_est_acceleration": st.max_est_acceleration if st else None,
                "v_max": float(ax.v_max),
                "a_max": float(ax.a_max),
                "final_state": fs.name if fs is not None else None,
                "stop_path_deviation": (
                    float(res.stop_deviation[i]) if res is not None and res.stop_kind and res.stop_deviation else None
                ),
            }
        )
    written = log is not None and log.written
    stalls = res.stalls if res is not None else []
    return {
        "cycle_s": prep.options.cycle_s,
        "cycles": res.cycles if res else 0,
        "missed_cycles": res.missed_cycles if res else 0,
        "tpdo_late": res.tpdo_late if res else 0,
        "lateness_us": _pct(res.lateness_ns if res else None, 1e-3),
        "cpu_us_per_cycle": {k: v for k, v in _pct(res.cpu_ns if res else None, 1e-3).items() if k != "max"},
        "frames_sent": log.n_sent if log else 0,
        "frames_received": log.n_received if log else 0,
        "log_path": str(log.path) if log is not None and written else None,
        "log_frames": log.n_written if log is not None and written else 0,
        "faults": [f.as_dict() for f in faults],
        "stop_latency_s": res.stop_latency_s if res else None,
        "stop_kind": res.stop_kind if res is not None else ("quick" if faults else None),
        "stop_duration_s": res.stop_duration_s if res is not None else None,
        "host_freezes": [
            {"time_s": round(s.time_s, 6), "ms": round(s.ms, 3), "steal_ms": round(s.steal_ms, 1), "cpus": s.cpus}
            for s in stalls
            if s.cause == "host"
        ],
        "operator": operator_summary(res, prep.options.override),
        "exit_reason": exit_reason,
        "emcy": list(res.emcy) if res is not None else [],
        "joints": joints,
        "info": info,
    }


def operator_summary(res: Any, override: float) -> dict[str, Any]:
    """The operator's commands and the intervals they made (stream time, s): ``hold`` from a hold to its
    resume (None: to the end), ``stop`` from the stop's start to every axis standing still."""
    events = list(res.events) if res is not None else []
    intervals: list[list[Any]] = []
    held: float | None = None
    for t, cmd, _v in events:
        if cmd == "hold" and held is None:
            held = t
        elif cmd == "resume" and held is not None:
            intervals.append([round(held, 6), round(t, 6), "hold"])
            held = None
        elif cmd == "stop":
            if held is not None:
                intervals.append([round(held, 6), round(t, 6), "hold"])
                held = None
            dur = res.stop_duration_s
            intervals.append([round(t, 6), None if dur is None else round(t + dur, 6), "stop"])
    if held is not None:
        intervals.append([round(held, 6), None, "hold"])
    return {
        "override": override,
        "events": [{"time_s": round(t, 6), "command": c, "r": None if v != v else float(v)} for t, c, v in events],
        "intervals": intervals,
    }


def write_report(report: dict[str, Any], path: str | os.PathLike[str], flag: str = "--report") -> None:
    """Write the report as JSON, atomically (UsageError naming ``flag`` when it cannot be written)."""
    write_text(path, json.dumps(report, indent=1, default=_json_default) + "\n", flag)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    return str(o)


def summary_line(report: dict[str, Any]) -> str:
    """One line for stderr after a fault: the first fault, what the host did, the final states."""
    faults = report["faults"]
    first = faults[0] if faults else None
    what = (
        f"{first['kind']} (node {first['node']}) at {first['time_s']:.3f} s: {first['detail']}"
        if first
        else report["exit_reason"]
    )
    states = ", ".join(str(j["final_state"]) for j in report["joints"])
    return f"{report['exit_reason']}: {what}; controlled stop done, final states {states}"
