"""woodctl: time-optimal, smooth trajectories for woodworking manipulators.

    from woodctl import load_task, plan
    task = load_task("examples/paper.toml")
    p = plan(task, method="goldspso", mode="sync", seed=1)
    p.total_time, p.segment_times, p.feasible, p.peaks

Imports are lazy: ``import woodctl`` loads only the error classes, so the
executor (``woodctl.bus``) starts without numpy-heavy planning code, CasADi or
matplotlib.
"""

from __future__ import annotations

import sys as _sys

if _sys.argv and _sys.argv[0].replace("\\", "/").rsplit("/", 1)[-1] == "woodctl":  # the console script
    from .base import startup as _startup  # SIGINT/SIGTERM/SIGHUP: one line, exit 130, from here on (before any import)

    _startup.install_early_handlers()

from typing import Any

from .errors import BusError, InfeasibleError, Interrupted, TaskError, UsageError, VerificationError, WoodctlError

__version__ = "0.1.0"

__all__ = [
    "load_task",
    "plan",
    "Plan",
    "Task",
    "WoodctlError",
    "TaskError",
    "UsageError",
    "VerificationError",
    "InfeasibleError",
    "BusError",
    "Interrupted",
    "__version__",
]


def __getattr__(name: str) -> Any:
    if name in ("load_task", "Task"):
        from . import task as _t

        return getattr(_t, name)
    if name == "plan":
        from .planner import plan as _plan

        return _plan
    if name == "Plan":
        from .trajectory import Plan as _P

        return _P
    raise AttributeError(f"module 'woodctl' has no attribute {name!r}")
