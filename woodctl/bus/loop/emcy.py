"""EMCY as CiA 301/402 mean it: which EMCY is a fault, and the report's ``emcy`` rows.

An EMCY is a fault when its code is not one of the task's warnings (``[can] emcy_warnings``: codes
or classes, :func:`emcy_is_warning`); a drive that enters FAULT is a fault
through its statusword (the ``drive-fault`` watchdog) whatever its EMCY said.  The error reset
(code 0x0000) is never a fault.  An EMCY received before the cyclic loop started (during bring-up,
e.g. at boot) is reported only: bring-up has already read the drive's statusword and reset or
refused a drive in FAULT (:func:`woodctl.bus.drive.drivecheck.check_not_in_fault`).  Every EMCY, warnings
and resets included, is a row of the report's ``emcy`` list
``{time_s, node, code, register, warning, before_enable}`` (``time_s`` from the first deadline, 0 for
one received before it).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .faultlog import FaultKind

__all__ = ["take", "emcy_is_warning"]

#: most EMCY rows kept for the report (a drive that floods EMCYs must not grow the report without end)
MAX_ROWS = 1000


def emcy_is_warning(code: int, patterns: Iterable[tuple[int, int]]) -> bool:
    """Whether EMCY ``code`` is one of the ``(value, mask)`` warning patterns (0x0000 never matches)."""
    return code != 0 and any(code & mask == value for value, mask in patterns)


def take(logic: Any, k: int, ns: int, axis: int, code: int, register: int, raw: bytes) -> None:
    """One received EMCY in cycle ``k``: a report row, and a fault unless it is a warning, a reset or early.

    ``logic`` is the LoopLogic (``emcy_warnings``, ``emcy_rows``, ``t0_ns``, ``nodes``, ``fault``).
    """
    warning = emcy_is_warning(code, getattr(logic, "emcy_warnings", ()))
    early = ns < logic.t0_ns
    rows = logic.res.emcy
    if len(rows) < MAX_ROWS:
        rows.append(
            {
                "time_s": 0.0 if early else round((ns - logic.t0_ns) / 1e9, 6),
                "node": logic.nodes[axis],
                "code": code,
                "register": register,
                "warning": warning,
                "before_enable": early,
            }
        )
    if code == 0 or warning or early:
        return
    logic.fault(FaultKind.EMCY, axis, f"EMCY 0x{code:04X} register 0x{register:02X} ({raw.hex()})", ns, k)
