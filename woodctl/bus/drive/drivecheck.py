"""What bring-up checks and tolerates on a real drive (issue 19; docs/executor.md, "Bring-up").

* :func:`check_identity`: 0x1000 must name the CiA 402 profile; 0x1018 vendor, product and revision
  must match the task's ``[can] identity``, else the EDS's non-zero values (a mismatch is bad input,
  exit 2, naming both values).
* :func:`check_not_in_fault`: a drive found in FAULT before enabling is reset when the task allows it
  (``fault_reset``), else refused in one line.
* :func:`choose_quick_stop`: the first 0x605A option of the task's preference list the drive accepts.
* :func:`wait_mode`: 0x6061 polled until it shows CSP, up to ``mode_timeout_s``.
* :func:`saved_consumer`: the old 0x1016:1, written back at the end (:func:`restore_consumers`).
* :func:`sdo_abort_line`: an SDO abort as one line with its code and meaning.

Imports: canopen and the standard library only.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import canopen

from ...cia402 import profile as cia402
from ...cia402.compat import od_object
from ...errors import BusError, TaskError

__all__ = [
    "IdentityError",
    "check_identity",
    "factor_group",
    "check_not_in_fault",
    "choose_quick_stop",
    "wait_mode",
    "saved_consumer",
    "restore_consumers",
    "sdo_abort_line",
    "PROFILE_402",
    "REFUSED_VALUE_ABORTS",
]

#: 0x1000 bits 0..15: the device profile number of a CiA 402 drive
PROFILE_402 = 402
#: SDO aborts that mean "this value is not accepted" (CiA 301): the next quick-stop option is tried
REFUSED_VALUE_ABORTS = (0x06090030, 0x06090031, 0x06090032, 0x06090036, 0x08000000, 0x08000020, 0x06010002)
_IDENTITY_NAMES = ("vendor", "product", "revision")


class IdentityError(TaskError):
    """The drive on the bus is not the one the task or the EDS describes (exit 2)."""


def sdo_abort_line(node: int | None, what: str, exc: canopen.SdoAbortedError) -> str:
    """``node N: SDO <what> aborted: code 0x........ (<meaning>)`` (the meaning from CiA 301 via canopen)."""
    meaning = canopen.SdoAbortedError.CODES.get(exc.code, "no meaning in CiA 301")
    return f"node {node}: SDO {what} aborted: code 0x{exc.code:08X} ({meaning})"


def _u32(node: canopen.RemoteNode, index: int, sub: int) -> int:
    return int.from_bytes(node.sdo.upload(index, sub)[:4].ljust(4, b"\0"), "little")


def _eds_identity(od: Any) -> tuple[int | None, int | None, int | None]:
    out: list[int | None] = []
    for sub in (1, 2, 3):
        obj = od_object(od, 0x1018, sub) if od is not None else None
        v = None if obj is None else (obj.value if obj.value is not None else obj.default)
        out.append(int(v) if v else None)  # 0: the EDS does not say
    return (out[0], out[1], out[2])


def check_identity(node: canopen.RemoteNode, expected: Sequence[int | None] | None, od: Any) -> dict[str, Any]:
    """Read 0x1000 and 0x1018:1..3; refuse a drive that is not CiA 402 or not the expected one.

    Parameters
    ----------
    node : canopen.RemoteNode
    expected : (vendor, product, revision) or None
        The task's ``[can] identity`` (None entries unchecked); None: the EDS's non-zero values.
    od : canopen.ObjectDictionary or None
        The drive's EDS (None: nothing to compare against without ``expected``).

    Returns
    -------
    dict
        ``{device_type, vendor, product, revision, checked_against}`` as read (None where the drive has
        no such sub-index).

    Raises
    ------
    IdentityError
        (exit 2) naming the node, the object, the value read and the value expected.
    """
    n = node.id
    device = _u32(node, 0x1000, 0)
    if device & 0xFFFF != PROFILE_402:
        raise IdentityError(
            f"node {n}: device type 0x1000 reads 0x{device:08X} (profile {device & 0xFFFF}), "
            f"expected profile {PROFILE_402} (a CiA 402 drive)"
        )
    got: list[int | None] = []
    for sub in (1, 2, 3):
        try:
            got.append(_u32(node, 0x1018, sub))
        except canopen.SdoAbortedError:
            if sub == 1:
                raise  # vendor-ID is mandatory (CiA 301)
            got.append(None)
    source = "can.identity" if expected is not None else "the EDS"
    ref = tuple(expected) if expected is not None else _eds_identity(od)
    for name, sub, want, have in zip(_IDENTITY_NAMES, (1, 2, 3), ref, got, strict=True):
        if want is not None and have != want:
            shown = "absent" if have is None else f"0x{have:08X}"
            raise IdentityError(
                f"node {n}: identity 0x1018:{sub} ({name}) reads {shown}, {source} expects 0x{want:08X}"
            )
    return {
        "device_type": device,
        "vendor": got[0],
        "product": got[1],
        "revision": got[2],
        "checked_against": source if any(r is not None for r in ref) else None,
    }


_FACTOR_GROUP = {
    0x608F: "position encoder resolution (increments / motor revolutions)",
    0x6091: "gear ratio (motor revolutions / shaft revolutions)",
    0x6092: "feed constant (feed / shaft revolutions)",
    0x6093: "position factor (numerator / divisor)",
}


def factor_group(node: canopen.RemoteNode, od: Any) -> dict[str, Any]:
    """Read the CiA 402 factor group where the object dictionary has it; say what can be checked.

    Returns ``{"objects": {"0x608F": [num, den] | "abort ...", ...}, "check": text}``.  The group
    relates the drive's position units (0x607A/0x6064) to encoder increments and shaft revolutions;
    ``counts_per_unit`` (position units per m or rad) also needs the machine's lead or gearing, which
    no object holds, so it is reported as not checkable (with 0x6093 != 1 named: the units are scaled).
    """
    out: dict[str, Any] = {}
    for index in _FACTOR_GROUP:
        if od is None or od_object(od, index, 1) is None or od_object(od, index, 2) is None:
            continue
        try:
            out[f"0x{index:04X}"] = [_u32(node, index, 1), _u32(node, index, 2)]
        except canopen.SdoAbortedError as exc:
            out[f"0x{index:04X}"] = f"abort 0x{exc.code:08X}"
    if not out:
        return {
            "objects": {},
            "check": "not checkable: the drive's EDS has no factor group (0x608F/0x6091/0x6092/0x6093)",
        }
    note = ""
    pf = out.get("0x6093")
    if isinstance(pf, list) and pf[0] != pf[1]:
        note = f"; position factor {pf[0]}/{pf[1]}: 0x607A counts are scaled position units, not increments"
    return {
        "objects": out,
        "check": "not checkable against can.counts_per_unit: the factor group has no machine lead or gearing" + note,
    }


def check_not_in_fault(node: canopen.RemoteNode, allow_reset: bool, timeout_s: float) -> str | None:
    """Read 0x6041; a drive in FAULT is reset (0x6040 = 0, then 0x80) when allowed, else refused; a drive
    with bit 9 (remote) clear is refused.

    Returns a note for the report when a reset was done (None otherwise).

    Raises
    ------
    BusError
        The drive is in FAULT and ``allow_reset`` is False, or it stays in FAULT after the reset, or its
        bit 9 (remote) is clear.
    """
    n = node.id
    sw = struct.unpack("<H", node.sdo.upload(0x6041, 0)[:2])[0]
    if not sw & cia402.SW_FAULT:
        _check_remote(n, sw)
        return None
    try:
        code = struct.unpack("<H", node.sdo.upload(0x603F, 0)[:2])[0]
        err = f"error code 0x603F = 0x{code:04X}"
    except canopen.SdoAbortedError:
        err = "no error code 0x603F"
    if not allow_reset:
        raise BusError(
            f"node {n}: in FAULT before enabling (statusword 0x{sw:04X}, {err}); nothing was enabled; "
            f"set [can] fault_reset = true to let bring-up reset it"
        )
    deadline = time.monotonic() + timeout_s
    while True:
        # a rising edge of bit 7 each time: a drive still in FAULT REACTION ACTIVE ignores the first
        node.sdo.download(0x6040, 0, struct.pack("<H", cia402.CONTROLWORD[cia402.Command.DISABLE_VOLTAGE]))
        node.sdo.download(0x6040, 0, struct.pack("<H", cia402.CONTROLWORD[cia402.Command.FAULT_RESET]))
        time.sleep(0.02)
        sw = struct.unpack("<H", node.sdo.upload(0x6041, 0)[:2])[0]
        if not sw & cia402.SW_FAULT:
            _check_remote(n, sw)
            return f"node {n}: was in FAULT ({err}), reset at bring-up"
        if time.monotonic() > deadline:
            raise BusError(f"node {n}: still in FAULT {timeout_s:g} s after FAULT_RESET (statusword 0x{sw:04X}, {err})")


def _check_remote(n: int | None, sw: int) -> None:
    """Statusword bit 9 (remote): clear means the drive does not take its controlword from the bus."""
    if not sw & cia402.SW_REMOTE:
        raise BusError(
            f"node {n}: statusword 0x{sw:04X} has bit 9 (remote) clear: the drive is under local control "
            f"and ignores the controlword; nothing was enabled"
        )


def choose_quick_stop(node: canopen.RemoteNode, options: Sequence[int]) -> int:
    """Write 0x605A with each option in turn; return the first the drive accepts.

    Raises
    ------
    BusError
        Every option refused (each abort code listed); another abort is raised as it is.
    """
    refused = []
    for opt in options:
        try:
            node.sdo.download(0x605A, 0, struct.pack("<h", opt))
            return opt
        except canopen.SdoAbortedError as exc:
            if exc.code not in REFUSED_VALUE_ABORTS:
                raise
            refused.append(f"{opt} (0x{exc.code:08X})")
    raise BusError(
        f"node {node.id}: quick stop option code 0x605A refuses every option of can.quick_stop_options: "
        + ", ".join(refused)
    )


def wait_mode(
    node: canopen.RemoteNode, mode: int, timeout_s: float, check_abort: Callable[[], None] = lambda: None
) -> float:
    """Poll 0x6061 until it reads ``mode``; return the time it took, s.

    Raises
    ------
    BusError
        0x6061 shows another mode after ``timeout_s`` (``can.mode_timeout_s``).
    """
    t0 = time.monotonic()
    while True:
        shown = struct.unpack("<b", node.sdo.upload(0x6061, 0)[:1])[0]
        waited = time.monotonic() - t0
        if shown == mode:
            return waited
        if waited > timeout_s:
            raise BusError(
                f"node {node.id}: mode of operation display 0x6061 reads {shown} after {waited:.3f} s, "
                f"expected {mode} (CSP) within can.mode_timeout_s = {timeout_s:g} s"
            )
        check_abort()
        time.sleep(0.01)


def saved_consumer(node: canopen.RemoteNode) -> int | None:
    """The drive's 0x1016:1 before bring-up writes it (None: it cannot be read)."""
    try:
        return _u32(node, 0x1016, 1)
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError):
        return None


def restore_consumers(nodes: Iterable[Any], saved: dict[int, int | None]) -> dict[int, str]:
    """Write every saved 0x1016:1 back (best effort); returns ``{node: what happened}`` for the report."""
    out = {}
    for node in nodes:
        old = saved.get(node.id, 0)
        if old is None:
            old = 0
        try:
            node.sdo.download(0x1016, 1, old.to_bytes(4, "little"))
            out[node.id] = f"0x1016:1 restored to 0x{old:08X}"
        except Exception as exc:  # the bus may be gone at the end: report, do not raise
            out[node.id] = f"0x1016:1 not restored ({type(exc).__name__}: {exc})"
    return out
