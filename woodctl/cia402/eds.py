"""EDS files of the drives: load one with a clear error, check it has what bring-up needs.

``load_eds`` parses an EDS (or DCF) with canopen for one node id and turns
every parse failure into one line naming the field and the path.
``check_eds`` is the check ``prepare()`` runs so that ``--dry-run`` refuses
what bring-up would trip over: it names every object bring-up writes or reads
that the EDS lacks.  Four objects are optional (:data:`OPTIONAL_OBJECTS`,
optional in CiA 301/402 too): bring-up skips them when the EDS has none.
``default_tpdos`` lists the TPDOs a drive sends by default (before
bring-up disables the ones it does not use).
"""

from __future__ import annotations

import logging
import os
import warnings
from typing import Any

from ..errors import TaskError
from . import profile as cia402
from .compat import od_object

__all__ = [
    "load_eds",
    "check_eds",
    "missing_objects",
    "skipped_objects",
    "default_tpdos",
    "REQUIRED_OBJECTS",
    "OPTIONAL_OBJECTS",
    "MAX_EDS_BYTES",
]

#: largest EDS file read, bytes (real ones are tens of KiB)
MAX_EDS_BYTES = 4 * 1024 * 1024

#: objects bring-up or the cyclic loop cannot do without: (index, subindex, what)
REQUIRED_OBJECTS = (
    (0x6040, 0, "controlword"),
    (0x6041, 0, "statusword"),
    (0x607A, 0, "target position"),
    (0x6064, 0, "position actual value"),
    (0x6060, 0, "modes of operation"),
    (0x6061, 0, "modes of operation display"),
    (0x60C2, 1, "interpolation period value"),
    (0x60C2, 2, "interpolation period index"),
    (0x1017, 0, "producer heartbeat time"),
    (0x6065, 0, "following error window"),
    (0x1400, 1, "RPDO1 COB-ID"),
    (0x1400, 2, "RPDO1 transmission type"),
    (0x1600, 0, "RPDO1 mapping"),
    (0x1600, 1, "RPDO1 mapping entry 1"),
    (0x1600, 2, "RPDO1 mapping entry 2"),
    (0x1800, 1, "TPDO1 COB-ID"),
    (0x1800, 2, "TPDO1 transmission type"),
    (0x1A00, 0, "TPDO1 mapping"),
    (0x1A00, 1, "TPDO1 mapping entry 1"),
    (0x1A00, 2, "TPDO1 mapping entry 2"),
)
#: objects bring-up writes when the EDS has them and skips otherwise: index -> what
OPTIONAL_OBJECTS = {
    0x1006: "communication cycle period",
    0x6066: "following error time out",
    0x607D: "software position limit",
    0x607F: "max profile velocity",
    0x60C5: "max acceleration",
    0x60C6: "max deceleration",
    0x1016: "consumer heartbeat time",
    0x605A: "quick stop option code",
}
#: the sub-index whose presence decides (0x1016: its first entry)
_OPTIONAL_SUB = {0x1016: 1}


def load_eds(path: str | os.PathLike, node_id: int, field: str = "can.eds") -> Any:
    """Parse an EDS/DCF file for ``node_id`` (``$NODEID`` resolved).

    Parameters
    ----------
    path : str or path-like
    node_id : int
        Node id 1..127.
    field : str
        What to name in an error (``can.eds``, ``--eds``, ...).

    Returns
    -------
    canopen.ObjectDictionary

    Raises
    ------
    woodctl.errors.TaskError
        (exit 2) a missing, unreadable, oversized or unparsable file; one line
        naming ``field``, the path and the reason.
    """
    from canopen.objectdictionary import eds as _eds

    p = os.fspath(path)
    try:
        size = os.stat(p).st_size
        if not os.path.isfile(p):
            raise TaskError(f"{field}: {p}: not a regular file")
        if size > MAX_EDS_BYTES:
            raise TaskError(f"{field}: {p}: {size} bytes, larger than {MAX_EDS_BYTES} (not an EDS)")
        with open(p, "rb") as f:
            f.read(1)
    except OSError as exc:
        raise TaskError(f"{field}: {p}: cannot read ({exc.strerror or exc})") from None
    quiet = logging.getLogger("canopen")
    handler = logging.NullHandler()  # canopen's parse warnings must not reach stderr
    quiet.addHandler(handler)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # canopen 2.4.1 calls the deprecated logger.warn
            od = _eds.import_eds(p, node_id)
    except Exception as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise TaskError(f"{field}: {p}: not a valid EDS ({type(exc).__name__}: {reason})") from None
    finally:
        quiet.removeHandler(handler)
    if not len(od):
        raise TaskError(f"{field}: {p}: not a valid EDS (no objects)")
    return od


def missing_objects(od: Any) -> list[str]:
    """The required objects (:data:`REQUIRED_OBJECTS`) an object dictionary lacks, as ``0xIIII:S (what)``.

    The objects the two PDOs map must also be PDO-mappable.
    """
    out = [f"0x{i:04X}:{s} ({what})" for i, s, what in REQUIRED_OBJECTS if od_object(od, i, s) is None]
    for index, sub, _bits in cia402.RPDO1_MAP + cia402.TPDO1_MAP:
        obj = od_object(od, index, sub)
        if obj is not None and not obj.pdo_mappable:
            out.append(f"0x{index:04X}:{sub} (not PDO-mappable)")
    return out


def skipped_objects(od: Any) -> list[int]:
    """The optional objects (:data:`OPTIONAL_OBJECTS`) bring-up skips because ``od`` has none."""
    return [i for i in OPTIONAL_OBJECTS if od_object(od, i, _OPTIONAL_SUB.get(i, 0)) is None]


def check_eds(path: str | os.PathLike, node_id: int) -> None:
    """Refuse an EDS that does not parse or lacks an object bring-up writes or reads.

    Raises
    ------
    woodctl.errors.TaskError
        (exit 2) one line naming ``can.eds``, the path and every missing object.
    """
    od = load_eds(path, node_id)
    missing = missing_objects(od)
    if missing:
        raise TaskError(f"can.eds: {os.fspath(path)}: lacks objects bring-up writes or reads: " + ", ".join(missing))


def default_tpdos(od: Any) -> list[tuple[int, int]]:
    """The TPDOs ``od`` enables by default, as (data bytes, every n-th SYNC).

    Only synchronous TPDOs (transmission types 1..240) are listed: those load
    the bus in every cycle.  Bring-up disables all but TPDO1.
    """
    tpdos: list[tuple[int, int]] = []
    for comm in range(0x1800, 0x1A00):
        cob = _default(od, comm, 1)
        n = _default(od, comm + 0x200, 0)
        trans = _default(od, comm, 2) or 0
        if cob is None or cob & (1 << 31) or not n or not 1 <= trans <= 240:
            continue
        bits = sum((_default(od, comm + 0x200, k) or 0) & 0xFF for k in range(1, n + 1))
        tpdos.append((bits // 8, trans))
    return tpdos


def _default(od: Any, index: int, sub: int) -> int | None:
    obj = od_object(od, index, sub)
    if obj is None:
        return None
    v = obj.value if obj.value is not None else obj.default
    return None if v is None else int(v)
