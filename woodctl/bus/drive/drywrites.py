"""The PDO writes bring-up will make, predicted from an EDS (what ``--dry-run`` lists).

After NMT reset communication a drive's communication area (0x1000-0x1FFF, the PDO records
included) holds its EDS defaults, so the SDO downloads that bring-up's PDO step makes
(:func:`woodctl.bus.drive.bringup.configure_drive`: RPDO1/TPDO1 written where the default map is not the
CiA 402 layout, every other enabled PDO disabled) follow from the EDS alone.  :func:`pdo_writes`
lists them in the order bring-up sends them; a test compares them frame by frame with a real run.
Without an EDS (the predefined connection set) the drive's PDO defaults are unknown and ``--dry-run``
describes the rule instead.
"""

from __future__ import annotations

from typing import Any

from ...cia402 import profile as cia402
from ...cia402.compat import od_object

__all__ = ["pdo_writes", "default_value"]

_INVALID = 1 << 31
_RTR = 1 << 30


def default_value(od: Any, index: int, sub: int) -> int | None:
    """The EDS value (DCF ``ParameterValue``, else ``DefaultValue``) of ``index:sub``; None: no such object."""
    obj = od_object(od, index, sub)
    if obj is None:
        return None
    v = obj.value if obj.value is not None else obj.default
    return None if v is None else int(v)


def _u(n: int, size: int) -> bytes:
    return int(n).to_bytes(size, "little")


def _pdo1(od: Any, node: int, comm: int, expected: Any, cob: int, trans: int | None) -> list[tuple]:
    raw = default_value(od, comm, 1) or 0
    t = default_value(od, comm, 2)
    n = default_value(od, comm + 0x200, 0) or 0
    entries = []
    for k in range(1, n + 1):
        e = default_value(od, comm + 0x200, k) or 0
        if e >> 16 and e & 0x7F:
            entries.append((e >> 16, (e >> 8) & 0xFF, e & 0x7F))
    ok = (
        tuple(entries) == tuple(expected)
        and raw & 0x1FFFFFFF == cob
        and not raw & _INVALID
        and (trans is None or t == trans)
    )
    if ok:
        return []
    label = "RPDO1" if comm == 0x1400 else "TPDO1"
    tt = trans if trans is not None else cia402.RPDO_TRANSMISSION_TYPE
    rtr = raw & _RTR
    out = [
        (f"{label} COB-ID 0x{cob:03X}, invalid while mapping", comm, 1, _u(cob | rtr | _INVALID, 4)),
        (f"{label} transmission type = {tt}", comm, 2, _u(tt, 1)),
        (f"{label} mapping count = 0", comm + 0x200, 0, _u(0, 1)),
    ]
    for k, (i, s, b) in enumerate(expected, start=1):
        out.append((f"{label} mapping {k} = 0x{i:04X}:{s}/{b}", comm + 0x200, k, _u((i << 16) | (s << 8) | b, 4)))
    out.append((f"{label} mapping count = {len(expected)}", comm + 0x200, 0, _u(len(expected), 1)))
    out.append((f"{label} COB-ID 0x{cob:03X}, valid", comm, 1, _u(cob | rtr, 4)))
    return out


def pdo_writes(od: Any, node: int) -> list[tuple[str, int, int, bytes]]:
    """The SDO downloads of bring-up's PDO step for a drive at the defaults of ``od``, in order.

    Returns
    -------
    list of (text, index, subindex, data)
    """
    out = _pdo1(od, node, 0x1400, cia402.RPDO1_MAP, cia402.rpdo1_cob_id(node), None)
    out += _pdo1(od, node, 0x1800, cia402.TPDO1_MAP, cia402.tpdo1_cob_id(node), cia402.TPDO_TRANSMISSION_TYPE)
    for label, base in (("RPDO", 0x1400), ("TPDO", 0x1800)):
        for comm in sorted(i for i in range(base + 1, base + 0x200) if i in od):
            cob = default_value(od, comm, 1)
            if cob is not None and not cob & _INVALID:
                name = f"{label}{comm - base + 1}"
                out.append((f"{name} disabled (COB-ID bit 31)", comm, 1, _u(cob | _INVALID, 4)))
    return out
