"""``[can]`` keys of the machine's cycle: ``brake_delay_ms`` and ``park`` (woodctl.task calls these).

:func:`parse_can_motion` reads ``can.brake_delay_ms`` and ``can.park``; :func:`check_can_numbers` checks
the cycle floor and the counts bring-up writes.  ``ctx`` is the task parser's context (its ``integer``
and ``fail`` methods: one line naming the file and field, exit 2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["parse_can_motion", "check_can_numbers"]


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def check_can_numbers(ctx: Any, cfg: Any) -> None:
    """The cycle floor and the counts bring-up writes (0x6065 following error: UNSIGNED32), exit 2."""
    from ..base.numbers import MIN_CYCLE_MS

    if cfg.cycle_ms < MIN_CYCLE_MS:
        raise ctx.fail(
            "can.cycle_ms", f"must be at least {MIN_CYCLE_MS:g} ms (what the loop can serve), got {cfg.cycle_ms:.6g}"
        )
    for i, (f, c) in enumerate(zip(cfg.following_error, cfg.counts_per_unit, strict=False)):
        if not f * c < 2**32 - 1:
            raise ctx.fail(
                f"can.following_error[{i}]",
                f"{f:.6g} x counts_per_unit {c:.6g} does not fit the drive's 0x6065 (at most {2**32 - 1} counts)",
            )


def parse_can_motion(ctx: Any, tbl: Any, joints: Sequence[Any]) -> dict[str, Any]:
    """``can.brake_delay_ms`` (0..10000, default 100) and ``can.park`` (one position per joint, in range)."""
    out: dict[str, Any] = {"brake_delay_ms": ctx.integer(tbl, "brake_delay_ms", "can", 100, lo=0, hi=10_000)}
    if "park" in tbl:
        n = len(joints)
        v = tbl["park"]
        ok = isinstance(v, list) and len(v) == n
        if not ok or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v):
            raise ctx.fail("can.park", f"must be a list of {n} numbers (one position per joint), got {_short(v)}")
        for i, (x, j) in enumerate(zip(v, joints, strict=True)):
            if not j.range[0] <= x <= j.range[1]:
                raise ctx.fail(f"can.park[{i}]", f"{x!r} is outside joint {j.name}'s range {list(j.range)}")
        out["park"] = tuple(float(x) for x in v)
    return out
