"""The ``[can.homing]`` table of a task: per-joint homing settings and the homing order.

::

    [can.homing]
    order = [["Z"], ["X", "A", "B"]]   # groups in turn; the joints of a group home together
    [can.homing.X]
    method = 19            # 0x6098: 1, 2, 3-6, 17-22, 35, 37
    speed_switch = 0.02    # 0x6099:1, m/s or rad/s
    speed_zero = 0.002     # 0x6099:2, m/s or rad/s
    acceleration = 0.2     # 0x609A, m/s^2 or rad/s^2
    offset = 0.0           # 0x607C, m or rad: the position at the home event after homing
    timeout_s = 60.0
    [can.homing.Z]
    absolute = true        # absolute encoder: no homing needed

Without ``[can.homing]`` no joint needs homing (the axes are taken as
absolute; the earlier behaviour).  With it every joint needs an entry:
``absolute = true`` or the homing settings.  docs/inputs.md has the keys.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["JointHoming", "HomingConfig", "parse_homing", "METHODS"]

#: homing methods woodctl accepts (CiA 402 0x6098; the simulated drive implements all of them)
METHODS = (1, 2, 3, 4, 5, 6, 17, 18, 19, 20, 21, 22, 35, 37)
_KEYS = {"method", "speed_switch", "speed_zero", "acceleration", "offset", "timeout_s", "absolute"}
_NEEDS_MOTION = {m for m in METHODS if m not in (35, 37)}


@dataclass(frozen=True)
class JointHoming:
    """Homing of one joint (task units: m or rad, s)."""

    absolute: bool = False
    method: int = 35
    speed_switch: float = 0.0
    speed_zero: float = 0.0
    acceleration: float = 0.0
    offset: float = 0.0
    timeout_s: float = 60.0

    @property
    def needs_homing(self) -> bool:
        """True unless the joint has an absolute encoder."""
        return not self.absolute


@dataclass(frozen=True)
class HomingConfig:
    """``[can.homing]``: one :class:`JointHoming` per joint (task order) and the groups (joint indices)."""

    joints: tuple[JointHoming, ...]
    order: tuple[tuple[int, ...], ...]


def _fail(ctx: Any, name: str, msg: str) -> Exception:
    err: Exception = ctx.fail(name, msg)
    return err


def _joint(ctx: Any, tbl: Any, where: str) -> JointHoming:
    if not isinstance(tbl, dict):
        raise _fail(ctx, where, f"must be a table, got {tbl!r}")
    for k in tbl:
        if k not in _KEYS:
            raise _fail(ctx, f"{where}.{k}", f"unknown key (allowed: {', '.join(sorted(_KEYS))})")
    absolute = tbl.get("absolute", False)
    if not isinstance(absolute, bool):
        raise _fail(ctx, f"{where}.absolute", f"must be true or false, got {absolute!r}")
    if absolute:
        extra = sorted(set(tbl) - {"absolute"})
        if extra:
            raise _fail(ctx, f"{where}.{extra[0]}", "an absolute joint is not homed: give no homing settings")
        return JointHoming(absolute=True)
    method = tbl.get("method")
    if isinstance(method, bool) or not isinstance(method, int) or method not in METHODS:
        raise _fail(ctx, f"{where}.method", f"must be one of {', '.join(map(str, METHODS))}, got {method!r}")
    moving = method in _NEEDS_MOTION
    vals = {}
    for key in ("speed_switch", "speed_zero", "acceleration"):
        vals[key] = ctx.number(tbl, key, where, positive=True) if moving else ctx.number(tbl, key, where, default=0.0)
    offset = ctx.number(tbl, "offset", where, default=0.0)
    timeout = ctx.number(tbl, "timeout_s", where, default=60.0, positive=True)
    return JointHoming(False, method, vals["speed_switch"], vals["speed_zero"], vals["acceleration"], offset, timeout)


def _order(ctx: Any, raw: Any, names: Sequence[str], needs: Sequence[bool]) -> tuple[tuple[int, ...], ...]:
    homed = [i for i, n in enumerate(needs) if n]
    if raw is None:
        return (tuple(homed),) if homed else ()
    where = "can.homing.order"
    if not isinstance(raw, list) or not all(isinstance(g, list) and g for g in raw):
        raise _fail(ctx, where, f"must be a list of non-empty lists of joint names, got {raw!r}")
    seen: list[int] = []
    groups = []
    for g in raw:
        group = []
        for name in g:
            if name not in names:
                raise _fail(ctx, where, f"unknown joint {name!r} (joints: {', '.join(names)})")
            i = list(names).index(name)
            if i in seen:
                raise _fail(ctx, where, f"joint {name!r} appears twice")
            if not needs[i]:
                raise _fail(ctx, where, f"joint {name!r} is absolute = true: it is not homed")
            seen.append(i)
            group.append(i)
        groups.append(tuple(group))
    missing = [names[i] for i in homed if i not in seen]
    if missing:
        raise _fail(ctx, where, f"joint(s) {', '.join(missing)} need homing but are in no group")
    return tuple(groups)


def parse_homing(ctx: Any, tbl: Mapping[str, Any] | None, names: Sequence[str]) -> HomingConfig | None:
    """``can.homing`` (None when absent) for joints ``names``; one-line TaskError naming the field."""
    if tbl is None:
        return None
    if not isinstance(tbl, dict):
        raise _fail(ctx, "can.homing", f"must be a table, got {tbl!r}")
    for k in tbl:
        if k != "order" and k not in names:
            raise _fail(ctx, f"can.homing.{k}", f"not a joint name (joints: {', '.join(names)}) nor 'order'")
    joints = []
    for name in names:
        if name not in tbl:
            raise _fail(ctx, f"can.homing.{name}", "missing: give the joint's homing settings or absolute = true")
        joints.append(_joint(ctx, tbl[name], f"can.homing.{name}"))
    order = _order(ctx, tbl.get("order"), names, [j.needs_homing for j in joints])
    return HomingConfig(tuple(joints), order)
