"""Limits inside the drives: software position limits, maximum velocity and acceleration; bit 11.

At bring-up every drive gets, by SDO, written and read back (:func:`limit_steps`,
:func:`read_back`)::

    0x607D:1 / :2  software position limits = the joint's range, counts relative to home
                   (floor of q_min x counts_per_unit, ceil of q_max x counts_per_unit)
    0x607F         max profile velocity = v_max, counts/s (rounded up)
    0x60C5/0x60C6  max acceleration / deceleration = a_max, counts/s^2, where the EDS has them

A drive clamps a CSP target beyond 0x607D and sets statusword bit 11
(internal limit active); the executor treats bit 11 in a motion phase as a
fault (:func:`check`, kind ``internal-limit``): quick stop, exit 4.  The PC-side
range check stays the first line (exact verification); the environment
variable :data:`BYPASS_ENV` = ``1`` drops only its range violations (and, in
``stream``'s comparison with the task, the path-point miss such a plan has), so
that a test can push a plan past the range into the drive's limit.  Production paths
never set it.  docs/executor.md ("Limits inside the drives").
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Sequence
from typing import Any

from ...cia402 import profile as cia402
from ..config import AxisConfig
from ..loop.faultlog import FaultKind

__all__ = [
    "limit_steps",
    "read_back",
    "check",
    "blocking_violations",
    "blocking_path_problems",
    "BYPASS_ENV",
    "INTERNAL_LIMIT",
    "OPTIONAL",
]

#: fault kind of a drive that reports statusword bit 11 in a motion phase
INTERNAL_LIMIT = FaultKind.INTERNAL_LIMIT
#: test-only: "1" drops the range violations of the PC-side verification (never set in production)
BYPASS_ENV = "WOODCTL_TEST_BYPASS_RANGE_CHECK"
#: objects written only when the drive's object dictionary has them
OPTIONAL = {0x60C5: "max acceleration", 0x60C6: "max deceleration"}
_I32 = (-(2**31), 2**31 - 1)
_U32_MAX = 2**32 - 1

Step = tuple[str, int, int, bytes]


def _i32(v: float) -> int:
    return int(min(max(v, _I32[0]), _I32[1]))


def limit_steps(axis: AxisConfig, joint_range: Sequence[float] | None, od: Any = None) -> tuple[Step, ...]:
    """The SDO writes of one drive's limits, ``(text, index, subindex, data)``.

    ``joint_range`` (m or rad) gives 0x607D; None writes no position limits.  0x60C5/0x60C6 are left out
    when ``od`` (the drive's object dictionary) is given and lacks them.
    """
    from ...cia402.compat import od_object

    c = axis.counts_per_unit
    steps: list[Step] = []
    if joint_range is not None:
        lo, hi = _i32(math.floor(joint_range[0] * c)), _i32(math.ceil(joint_range[1] * c))
        steps.append((f"software position limit min = {lo} counts", 0x607D, 1, struct.pack("<i", lo)))
        steps.append((f"software position limit max = {hi} counts", 0x607D, 2, struct.pack("<i", hi)))
    v = min(_U32_MAX, math.ceil(axis.v_max * c))
    steps.append((f"max profile velocity = {v} counts/s", 0x607F, 0, struct.pack("<I", v)))
    a = min(_U32_MAX, math.ceil(axis.a_max * c))
    for index, name in OPTIONAL.items():
        if od is not None and od_object(od, index, 0) is None:
            continue
        steps.append((f"{name} = {a} counts/s^2", index, 0, struct.pack("<I", a)))
    return tuple(steps)


def read_back(node: Any, steps: Sequence[Step]) -> None:
    """Read every limit written back; BusError naming the node and object when one differs."""
    from ...errors import BusError

    for text, index, sub, data in steps:
        back = bytes(node.sdo.upload(index, sub))[: len(data)]
        if back != data:
            raise BusError(
                f"node {node.id}: 0x{index:04X}:{sub} ({text.split(' = ')[0]}) reads back as "
                f"0x{back[::-1].hex()}, wrote 0x{data[::-1].hex()}"
            )


def check(logic: Any, k: int, now_ns: int) -> None:
    """Statusword bit 11 of any axis in a motion phase -> fault ``internal-limit`` (``logic``: the LoopLogic)."""
    track = logic.track
    for i in range(logic.n):
        if track.fresh[i] and track.sw[i] & cia402.SW_INTERNAL_LIMIT:
            a = logic.axes[i]
            logic.fault(
                INTERNAL_LIMIT,
                i,
                f"joint {a.name}: statusword 0x{track.sw[i]:04X} bit 11 (internal limit active): the drive "
                f"clamped the target to its software position limits 0x607D",
                now_ns,
                k,
            )


def blocking_path_problems(report: Any, problems: list[str]) -> list[str]:
    """``stream``'s path problems (woodctl.planchecks.path_problems) without the range violations and the
    path-point miss when :data:`BYPASS_ENV` is ``1`` (tests only: a plan past the range differs from the
    task's path points, which lie inside the range); discontinuities and the other limits stay."""
    if os.environ.get(BYPASS_ENV) != "1":
        return problems
    keep = set(blocking_violations(report))
    return [p for p in problems if p in keep or p.startswith("discontinuous")]


def blocking_violations(report: Any) -> list[str]:
    """The verification's violations, without the range ones when :data:`BYPASS_ENV` is ``1`` (tests only)."""
    if os.environ.get(BYPASS_ENV) != "1":
        return list(report.violations)
    skip = {e.describe() for e in report.excess if e.limit in ("range_min", "range_max")}
    return [v for v in report.violations if v not in skip]
