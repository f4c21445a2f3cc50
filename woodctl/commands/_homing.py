"""Homing helpers of the commands: ``woodctl stream --home`` and the refusal, the dry-run lines."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import UsageError

__all__ = ["stream_hook", "dry_run_lines"]


def _config(task: Any, flag: str) -> Any:
    cfg = task.can.homing
    if cfg is None:
        raise UsageError(f"{flag}: the task has no [can.homing] table (docs/inputs.md): nothing to home")
    return cfg


def stream_hook(task: Any, home: bool, out: Callable[[str], None] | None = None) -> Callable[..., None] | None:
    """``before_stream`` for ``woodctl stream``: homing with ``--home``, else the refusal of unhomed joints."""
    from ..bus.homing_run import homing_hook, refusal_hook

    if home:
        return homing_hook(_config(task, "--home"), out)
    cfg = task.can.homing
    if cfg is not None and any(j.needs_homing for j in cfg.joints):
        return refusal_hook(cfg)
    return None


def dry_run_lines(task: Any, options: Any) -> list[str]:
    """The homing part of a dry run."""
    from ..bus.homing import homing_lines

    return homing_lines(options.axes, _config(task, "--home"))
