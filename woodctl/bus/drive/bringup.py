"""Bring-up of the drives over NMT and SDO with canopen: what ``woodctl stream --dry-run`` prints.

1. NMT reset communication and every drive's boot-up (the executor's receive listener).
2. Per drive, by SDO: mode 0x6060 = 8 (CSP, read back from 0x6061), interpolation period
   0x60C2, communication cycle 0x1006, heartbeat producer 0x1017 and consumer 0x1016:1
   (watching the executor), following-error window 0x6065 and time-out 0x6066, quick-stop
   option 0x605A (:func:`describe`).  0x1006 and 0x6066 are skipped when the drive's object
   dictionary has none (``woodctl.cia402.eds.OPTIONAL_OBJECTS``).
3. RPDO1 (controlword + target) and TPDO1 (statusword + position, every SYNC) read with
   canopen's ``node.rpdo[1]`` / ``node.tpdo[1]``, written when they differ, read back; every
   other RPDO and TPDO the drive has is disabled (COB-ID bit 31) and read back, so the drive
   sends exactly the frames the bus-load estimate counts (``woodctl.cia402.busload``).
4. The cyclic loop then starts (SYNC and the executor heartbeat come from it) and enables
   the drives through the CiA 402 state machine (:mod:`woodctl.cia402.profile`).

:func:`executor_od` is the object dictionary canopen needs when the task names no EDS.  The
RPDO frame layout of the cyclic loop comes from the map read back (:class:`PdoLayout`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import canopen
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt

from ...cia402 import profile as cia402
from ...cia402.eds import OPTIONAL_OBJECTS, skipped_objects
from ...errors import BusError
from ..config import FE_TIMEOUT_CYCLES
from . import drivecheck, drivelimits
from .drywrites import pdo_writes

__all__ = [
    "executor_od",
    "PdoLayout",
    "DriveSettings",
    "drive_settings",
    "configure_drive",
    "interpolation_period",
    "describe",
    "disable_unused_pdos",
    "SDO_TIMEOUT_S",
    "PDO_INVALID",
]

#: SDO response timeout (canopen's default is 0.3 s; virtual machines are slow).
SDO_TIMEOUT_S = 1.0
#: Quick-stop option code written to 0x605A: ramp down and stay in QUICK_STOP_ACTIVE.
QUICK_STOP_OPTION = 6
#: PDOs per direction of the CiA 301 predefined connection set (checked on a drive without an EDS)
PREDEFINED_PDOS = 4
#: COB-ID bit 31: the PDO does not exist (is disabled)
PDO_INVALID = 1 << 31
#: SDO aborts that mean "the drive has no such object"
_NO_OBJECT_ABORTS = (0x06020000, 0x06090011)


def _var(name: str, index: int, sub: int, typ: int, access: str = "rw", default: int | None = None) -> ODVariable:
    v = ODVariable(name, index, sub)
    v.data_type = typ
    v.access_type = access
    v.default = default
    v.pdo_mappable = index >= 0x6000
    return v


def _pdo_records(od: ObjectDictionary, com: int, mapping: int, cob: int, trans: int, entries: int = 8) -> None:
    rec = ODRecord(f"PDO communication 0x{com:04X}", com)
    rec.add_member(_var("Highest sub-index supported", com, 0, dt.UNSIGNED8, "const", 5))
    rec.add_member(_var("COB-ID", com, 1, dt.UNSIGNED32, "rw", cob))
    rec.add_member(_var("Transmission type", com, 2, dt.UNSIGNED8, "rw", trans))
    rec.add_member(_var("Inhibit time", com, 3, dt.UNSIGNED16, "rw", 0))
    rec.add_member(_var("Event timer", com, 5, dt.UNSIGNED16, "rw", 0))
    od.add_object(rec)
    m = ODRecord(f"PDO mapping 0x{mapping:04X}", mapping)
    m.add_member(_var("Number of mapped objects", mapping, 0, dt.UNSIGNED8, "rw", 0))
    for i in range(1, entries + 1):
        m.add_member(_var(f"Mapped object {i}", mapping, i, dt.UNSIGNED32, "rw", 0))
    od.add_object(m)


def executor_od(node: int) -> ObjectDictionary:
    """The objects bring-up writes, reads and maps, with their CiA 301/402 types (used without an EDS).

    Parameters
    ----------
    node : int
        Node id (for the default COB-IDs).
    """
    od = ObjectDictionary()
    od.node_id = node
    for index, name, typ in (
        (0x6040, "Controlword", dt.UNSIGNED16),
        (0x6041, "Statusword", dt.UNSIGNED16),
        (0x607A, "Target position", dt.INTEGER32),
        (0x6064, "Position actual value", dt.INTEGER32),
        (0x6060, "Modes of operation", dt.INTEGER8),
        (0x6061, "Modes of operation display", dt.INTEGER8),
        (0x1006, "Communication cycle period", dt.UNSIGNED32),
        (0x1017, "Producer heartbeat time", dt.UNSIGNED16),
        (0x6065, "Following error window", dt.UNSIGNED32),
        (0x6066, "Following error time out", dt.UNSIGNED16),
        (0x605A, "Quick stop option code", dt.INTEGER16),
        (0x607F, "Max profile velocity", dt.UNSIGNED32),
    ):
        od.add_object(_var(name, index, 0, typ))
    for index, name, subs in (
        (0x1016, "Consumer heartbeat time", ((1, dt.UNSIGNED32),)),
        (0x60C2, "Interpolation time period", ((1, dt.UNSIGNED8), (2, dt.INTEGER8))),
        (0x607D, "Software position limit", ((1, dt.INTEGER32), (2, dt.INTEGER32))),
    ):
        rec = ODRecord(name, index)
        rec.add_member(_var("Highest sub-index supported", index, 0, dt.UNSIGNED8, "const", len(subs)))
        for sub, typ in subs:
            rec.add_member(_var(f"{name} {sub}", index, sub, typ))
        od.add_object(rec)
    # the predefined connection set: PDOs 2..4 may exist on the drive; bring-up disables them
    for k in range(PREDEFINED_PDOS):
        _pdo_records(od, 0x1400 + k, 0x1600 + k, 0x200 + 0x100 * k + node, cia402.RPDO_TRANSMISSION_TYPE)
        _pdo_records(od, 0x1800 + k, 0x1A00 + k, 0x180 + 0x100 * k + node, cia402.TPDO_TRANSMISSION_TYPE)
    return od


@dataclass(frozen=True)
class PdoLayout:
    """Byte layout of a 6-byte PDO read from the drive's map.

    ``fields`` is ``((index, subindex, bit offset, bit length), ...)`` in frame
    order; ``struct_format`` the matching little-endian struct format.
    """

    cob_id: int
    trans_type: int | None
    fields: tuple[tuple[int, int, int, int], ...]

    @classmethod
    def from_map(cls, pdo_map) -> PdoLayout:
        """From a canopen ``PdoMap`` after ``read()``."""
        return cls(
            int(pdo_map.cob_id),
            pdo_map.trans_type,
            tuple((v.index, v.subindex, v.offset, v.length) for v in pdo_map.map if v.length),
        )

    def entries(self) -> tuple[tuple[int, int, int], ...]:
        """``(index, subindex, bits)`` in frame order, comparable to ``cia402.RPDO1_MAP``."""
        return tuple((i, s, n) for i, s, _, n in self.fields)

    @property
    def struct_format(self) -> str:
        """Little-endian struct format of the mapped objects (signed where CiA 402 says so)."""
        codes = {16: "H", 32: "I", 8: "B"}
        signed = {0x607A, 0x6064}
        out = "<"
        for index, _sub, _off, bits in self.fields:
            c = codes[bits]
            out += c.lower() if index in signed else c
        return out


@dataclass(frozen=True)
class DriveSettings:
    """What :func:`configure_drive` writes (all integers as sent)."""

    cycle_us: int
    heartbeat_ms: int
    heartbeat_timeout_ms: int
    following_error_counts: int
    following_error_timeout_ms: int
    quick_stop_option: int = QUICK_STOP_OPTION
    #: the drive's limits (``woodctl.bus.drive.drivelimits.limit_steps``): (text, index, subindex, data)
    limits: tuple[tuple[str, int, int, bytes], ...] = ()
    #: 0x605A options tried in order (the first the drive accepts is used); empty: ``quick_stop_option``
    quick_stop_options: tuple[int, ...] = ()
    #: node id of the executor's heartbeat, written into 0x1016:1
    heartbeat_node: int = cia402.EXECUTOR_NODE_ID
    #: how long 0x6061 may take to show CSP after 0x6060 is written, s
    mode_timeout_s: float = 0.5
    #: expected 0x1018 (vendor, product, revision); None: the EDS's
    identity: tuple[int | None, int | None, int | None] | None = None
    #: reset a drive found in FAULT before enabling (else refuse it)
    fault_reset: bool = False

    @property
    def qs_options(self) -> tuple[int, ...]:
        """The 0x605A preference list."""
        return self.quick_stop_options or (self.quick_stop_option,)


def drive_settings(o: Any, cycle_us: int) -> list[DriveSettings]:
    """What bring-up writes and checks per drive (a job, a move and homing alike), one per axis.

    ``o`` is the executor's ``StreamOptions``; ``cycle_us`` the checked cycle (``executor.check_cycle``).
    """
    fe_ms = max(1, math.ceil(FE_TIMEOUT_CYCLES * o.cycle_s * 1e3))
    return [
        DriveSettings(
            cycle_us=cycle_us,
            heartbeat_ms=o.heartbeat_ms,
            heartbeat_timeout_ms=o.heartbeat_timeout_ms,
            following_error_counts=round(a.fe_counts),
            following_error_timeout_ms=fe_ms,
            limits=drivelimits.limit_steps(a, a.range),
            quick_stop_options=o.quick_stop_options,
            heartbeat_node=o.heartbeat_node,
            mode_timeout_s=o.mode_timeout_s,
            identity=o.identity,
            fault_reset=o.fault_reset,
        )
        for a in o.axes
    ]


def interpolation_period(cycle_us: int) -> tuple[int, int]:
    """0x60C2 (value, index): period = value * 10^index s (ms when whole, else µs)."""
    if cycle_us % 1000 == 0 and cycle_us // 1000 <= 255:
        return cycle_us // 1000, -3
    if cycle_us <= 255:
        return cycle_us, -6
    if cycle_us % 100 == 0 and cycle_us // 100 <= 255:
        return cycle_us // 100, -4
    raise ValueError(f"cycle {cycle_us} us cannot be written to 0x60C2 (u8 value with a power-of-ten index)")


def _u(fmt: str, v: int) -> bytes:
    return struct.pack(fmt, v)


def _qs_else(options: Sequence[int]) -> str:
    rest = ", ".join(map(str, options[1:]))
    return f" (refused: the first accepted of {rest})" if rest else ""


def _sdo_steps(
    s: DriveSettings, node: int | None = None, od: ObjectDictionary | None = None
) -> list[tuple[str, int, int, bytes]]:
    """The SDO writes of :func:`configure_drive` as (text, index, subindex, data), without the optional
    objects ``od`` lacks (``node`` is not used; kept for callers that pass it)."""
    ip_val, ip_idx = interpolation_period(s.cycle_us)
    steps = [
        ("mode of operation = 8 (CSP)", 0x6060, 0, _u("<b", cia402.MODE_CSP)),
        (f"interpolation period = {ip_val} x 10^{ip_idx} s", 0x60C2, 1, _u("<B", ip_val)),
        ("interpolation period index", 0x60C2, 2, _u("<b", ip_idx)),
        (f"communication cycle period = {s.cycle_us} us", 0x1006, 0, _u("<I", s.cycle_us)),
        (f"heartbeat producer = {s.heartbeat_ms} ms", 0x1017, 0, _u("<H", s.heartbeat_ms)),
        (
            f"heartbeat consumer: node 0x{s.heartbeat_node:02X}, {s.heartbeat_timeout_ms} ms",
            0x1016,
            1,
            _u("<I", (s.heartbeat_node << 16) | s.heartbeat_timeout_ms),
        ),
        (f"following error window = {s.following_error_counts} counts", 0x6065, 0, _u("<I", s.following_error_counts)),
        (
            f"following error timeout = {s.following_error_timeout_ms} ms",
            0x6066,
            0,
            _u("<H", s.following_error_timeout_ms),
        ),
        (
            f"quick stop option code = {s.qs_options[0]}" + _qs_else(s.qs_options),
            0x605A,
            0,
            _u("<h", s.qs_options[0]),
        ),
        *s.limits,
    ]
    skip = set(skipped_objects(od)) if od is not None else set()
    return [step for step in steps if step[1] not in skip]


#: how bring-up covers an optional object the drive lacks (``--dry-run`` says it)
COVERED_BY = {
    0x1006: "the drive takes its cycle from 0x60C2 (interpolation period)",
    0x6066: "the executor's stale-TPDO and following-error checks watch the axis",
    0x1016: "no drive-side heartbeat consumer: the drive relies on its SYNC watchdog, the executor on its own",
    0x605A: "the drive's own quick-stop reaction is used; standstill is judged from the position feedback",
}


def describe(
    nodes: Sequence[int], settings: Sequence[DriveSettings], ods: Sequence[ObjectDictionary | None] | None = None
) -> list[str]:
    """The bring-up sequence as text lines (for ``--dry-run``); per-node values listed where they differ.

    ``ods`` (one object dictionary per node, from the EDS) names the optional objects that are skipped;
    every ``write`` line is an SDO download the real run makes, in its order (the quick-stop option shown
    is the first of the preference list; a drive that refuses it gets the next).
    """
    lines = ["NMT reset communication (each node); wait for the boot-up of nodes " + ", ".join(str(n) for n in nodes)]
    lines.append(f"per node ({', '.join(str(n) for n in nodes)}), by SDO:")
    s0 = settings[0]
    ident = "can.identity" if s0.identity is not None else "the EDS's 0x1018 values (where not 0)"
    lines.append(f"  read 0x1000 (device type: profile 402) and 0x1018:1..3 (identity), compare with {ident}")
    lines.append("  read the factor group 0x608F/0x6091/0x6092/0x6093 where the EDS has it (reported)")
    lines.append(
        "  read 0x6041: a drive in FAULT is "
        + ("reset (0x6040 = 0x0000, then 0x0080)" if s0.fault_reset else "refused (can.fault_reset = false)")
    )
    steps = [_sdo_steps(s) for s in settings]
    per_od = [set(skipped_objects(od)) if od is not None else set() for od in (ods or [None] * len(nodes))]
    if not any(0x1016 in sk for sk in per_od):
        lines.append("  read 0x1016:1 (consumer heartbeat; written back at the end)")
    for j, (text, index, sub, data) in enumerate(steps[0]):
        skip = [n for n, sk in zip(nodes, per_od, strict=True) if index in sk]
        if skip:
            who = "" if len(skip) == len(nodes) else f" on node(s) {', '.join(map(str, skip))}"
            lines.append(f"  skip 0x{index:04X}:{sub} {OPTIONAL_OBJECTS[index]}{who}: the EDS has no such object")
            lines.append(f"    covered: {COVERED_BY.get(index, 'not needed')}")
        rows = [(n, st) for n, st, sk in zip(nodes, steps, per_od, strict=True) if index not in sk]
        if not rows:
            continue
        who = "" if len(rows) == len(nodes) else f" (node(s) {', '.join(str(n) for n, _ in rows)})"
        values = {st[j][3] for _, st in rows}
        if len(values) == 1:
            lines.append(f"  write 0x{index:04X}:{sub} {text} ({data.hex()}){who}")
        else:  # per-node values: one line each
            for n, st in rows:
                lines.append(f"  write 0x{index:04X}:{sub} {st[j][0]} ({st[j][3].hex()}) (node {n})")
    lines.append(f"  read 0x6061 (mode of operation display) until it shows 8, at most {s0.mode_timeout_s:g} s")
    lines.append("  RPDO1 0x1400/0x1600 (COB-ID 0x200+n): 0x6040 controlword u16 + 0x607A target position i32")
    lines.append(
        "  TPDO1 0x1800/0x1A00 (COB-ID 0x180+n, transmission type 1 = every SYNC): 0x6041 statusword u16 "
        "+ 0x6064 position actual i32"
    )
    lines.append("  (PDO maps read back, written if different, read back again)")
    lines.append("  every other RPDO and TPDO the drive has: disabled (COB-ID bit 31 set), read back")
    if ods and all(od is not None for od in ods):
        for n, od in zip(nodes, ods, strict=True):
            writes = pdo_writes(od, n)
            if not writes:
                lines.append(f"  node {n}: the EDS's PDO defaults are what the cycle needs: no PDO write")
            for text, index, sub, data in writes:
                lines.append(f"  write 0x{index:04X}:{sub} {text} ({data.hex()}) (node {n})")
    lines.append(
        f"cyclic loop: SYNC 0x080, one RPDO per drive each cycle, executor heartbeat "
        f"0x{0x700 + s0.heartbeat_node:03X}; NMT start; actual positions from the first TPDOs "
        f"(refuse beyond the start tolerance); first target = actual position; CiA 402 enable "
        f"(SHUTDOWN, SWITCH_ON, ENABLE_OPERATION); stream; hold the final setpoint to settle; "
        f"DISABLE_OPERATION (transition 5, brake engaged), the brake delay, DISABLE_VOLTAGE; NMT pre-operational"
    )
    if not any(0x1016 in sk for sk in per_od):
        lines.append("at the end, per node: write 0x1016:1 back to the value read at bring-up")
    return lines


def _check_map(pdo_map, expected, cob_id: int, trans: int | None) -> str | None:
    lay = PdoLayout.from_map(pdo_map)
    problems = []
    if lay.entries() != tuple(expected):
        problems.append("mapping " + ", ".join(f"0x{i:04X}:{s}/{b}" for i, s, b in lay.entries()))
    if lay.cob_id != cob_id:
        problems.append(f"COB-ID 0x{lay.cob_id:X}")
    if not pdo_map.enabled:
        problems.append("disabled")
    if trans is not None and pdo_map.trans_type != trans:
        problems.append(f"transmission type {pdo_map.trans_type}")
    return "; ".join(problems) or None


def _write_map(node: canopen.RemoteNode, comm: int, expected, cob_id: int, trans: int) -> None:
    """The CiA 301 sequence by plain SDO (canopen's ``PdoMap.save`` swallows some aborts): invalidate,
    transmission type, count 0, entries, count, valid COB-ID.  An abort raises with its code."""
    old = _u32(node.sdo.upload(comm, 1))
    rtr = old & (1 << 30)
    node.sdo.download(comm, 1, _u("<I", cob_id | rtr | PDO_INVALID))
    node.sdo.download(comm, 2, _u("<B", trans))
    node.sdo.download(comm + 0x200, 0, _u("<B", 0))
    for k, (index, sub, bits) in enumerate(expected, start=1):
        node.sdo.download(comm + 0x200, k, _u("<I", (index << 16) | (sub << 8) | bits))
    node.sdo.download(comm + 0x200, 0, _u("<B", len(expected)))
    node.sdo.download(comm, 1, _u("<I", cob_id | rtr))


def _configure_pdo1(node: canopen.RemoteNode, label: str) -> PdoLayout:
    """Read PDO1 of one direction, write it when it is not the CiA 402 layout, read it back."""
    n = node.id
    assert n is not None
    if label == "RPDO1":
        pdo_map, expected, cob, trans = node.rpdo[1], cia402.RPDO1_MAP, cia402.rpdo1_cob_id(n), None
    else:
        pdo_map, expected, cob, trans = (
            node.tpdo[1],
            cia402.TPDO1_MAP,
            cia402.tpdo1_cob_id(n),
            cia402.TPDO_TRANSMISSION_TYPE,
        )
    pdo_map.read()
    if _check_map(pdo_map, expected, cob, trans) is not None:
        _write_map(
            node,
            0x1400 if label == "RPDO1" else 0x1800,
            expected,
            cob,
            trans if trans is not None else cia402.RPDO_TRANSMISSION_TYPE,
        )
        pdo_map.read()
        bad = _check_map(pdo_map, expected, cob, trans)
        if bad is not None:
            raise BusError(
                f"node {n}: {label} map reads back as {bad}, expected "
                + ", ".join(f"0x{i:04X}:{s_}/{b}" for i, s_, b in expected)
            )
    # the cyclic loop decodes TPDOs itself: no canopen PDO callback on the receive thread
    if pdo_map.cob_id in node.network.subscribers:
        try:
            node.network.unsubscribe(pdo_map.cob_id, pdo_map.on_message)
        except (KeyError, ValueError):
            pass
    return PdoLayout.from_map(pdo_map)


def _u32(data: bytes) -> int:
    return int.from_bytes(data[:4], "little")


def disable_unused_pdos(node: canopen.RemoteNode, check_abort: Callable[[], None] = lambda: None) -> list[str]:
    """Disable (COB-ID bit 31) every RPDO and TPDO but the first that the drive has; returns their names.

    The PDOs are those of the node's object dictionary (its EDS; without one, the predefined
    connection set of :func:`executor_od`).  A PDO the drive answers "no such object" for is
    skipped.  Raises ``BusError`` when a PDO reads back enabled.
    """
    disabled = []
    for label, base in (("RPDO", 0x1400), ("TPDO", 0x1800)):
        for comm in sorted(i for i in range(base + 1, base + 0x200) if i in node.object_dictionary):
            name = f"{label}{comm - base + 1}"
            try:
                cob = _u32(node.sdo.upload(comm, 1))
            except canopen.SdoAbortedError as exc:
                if exc.code in _NO_OBJECT_ABORTS:
                    continue
                raise
            if not cob & PDO_INVALID:
                node.sdo.download(comm, 1, (cob | PDO_INVALID).to_bytes(4, "little"))
                back = _u32(node.sdo.upload(comm, 1))
                if not back & PDO_INVALID:
                    raise BusError(
                        f"node {node.id}: {name} (0x{comm:04X}) stays enabled: its COB-ID reads "
                        f"0x{back:08X} after writing bit 31"
                    )
                disabled.append(name)
            check_abort()
    return disabled


def configure_drive(
    node: canopen.RemoteNode,
    s: DriveSettings,
    check_abort: Callable[[], None] = lambda: None,
    notes: dict[str, Any] | None = None,
) -> tuple[PdoLayout, PdoLayout]:
    """Check one drive, write its settings and PDOs; return its RPDO1 and TPDO1 layouts.

    ``notes`` (when given) receives what bring-up found for the report: ``identity``, ``fault_reset``,
    ``consumer_1016`` (the old 0x1016:1, written back at the end), ``quick_stop_option`` (the one the
    drive accepted), ``mode_wait_s`` (how long 0x6061 took).

    Raises
    ------
    IdentityError
        (exit 2) 0x1000 is not a CiA 402 device or 0x1018 differs from the task's or the EDS's identity.
    BusError
        On an SDO timeout or abort (one line with the code and its meaning), a drive in FAULT that may
        not be reset, a mode that does not show 8 within ``mode_timeout_s``, every quick-stop option
        refused, a PDO map that cannot be set to the CiA 402 layout of :mod:`cia402`, or another PDO
        that cannot be disabled.
    """
    n = node.id
    notes = {} if notes is None else notes
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    od = node.object_dictionary
    step = "0x1000/0x1018 (device type, identity)"
    try:
        notes["identity"] = drivecheck.check_identity(node, s.identity, od if len(od) and 0x1018 in od else None)
        step = "factor group (0x608F/0x6091/0x6092/0x6093)"
        notes["factor_group"] = drivecheck.factor_group(node, od if len(od) else None)
        step = "0x6041 (statusword before enabling)"
        notes["fault_reset"] = drivecheck.check_not_in_fault(node, s.fault_reset, 2.0)
        if 0x1016 not in skipped_objects(od):
            step = "0x1016:1 (consumer heartbeat, read)"
            notes["consumer_1016"] = drivecheck.saved_consumer(node)
        for text, index, sub, data in _sdo_steps(s, od=od):
            step = f"0x{index:04X}:{sub} ({text})"
            try:
                if index == 0x605A:
                    notes["quick_stop_option"] = drivecheck.choose_quick_stop(node, s.qs_options)
                else:
                    node.sdo.download(index, sub, data)
            except canopen.SdoAbortedError as exc:
                # an optional object the EDS names but the drive lacks: covered as if the EDS had none
                if index not in OPTIONAL_OBJECTS or exc.code not in _NO_OBJECT_ABORTS:
                    raise
                notes.setdefault("absent", []).append(f"0x{index:04X}: {COVERED_BY[index]}")
                if index == 0x1016:
                    notes.pop("consumer_1016", None)
            check_abort()
        step = "limits read back"
        drivelimits.read_back(node, [st for st in _sdo_steps(s, od=node.object_dictionary) if st in s.limits])
        step = "0x6061:0 (mode of operation display)"
        notes["mode_wait_s"] = round(drivecheck.wait_mode(node, cia402.MODE_CSP, s.mode_timeout_s, check_abort), 4)
        layouts = []
        for label in ("RPDO1", "TPDO1"):
            step = f"{label} map"
            layouts.append(_configure_pdo1(node, label))
            check_abort()
        step = "disabling the other PDOs"
        disable_unused_pdos(node, check_abort)
        return layouts[0], layouts[1]
    except canopen.SdoAbortedError as exc:
        raise BusError(drivecheck.sdo_abort_line(n, step, exc)) from None
    except canopen.SdoCommunicationError as exc:
        raise BusError(f"node {n}: SDO {step}: {exc}") from None
