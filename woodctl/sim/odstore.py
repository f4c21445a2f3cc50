"""Object-dictionary store of a simulated drive: live reads, validated writes, stored parameters, PDOs.

canopen's ``LocalNode`` keeps written values in a plain ``data_store`` and
calls read and write callbacks; this module is those callbacks.  Reads of
live objects (statusword, position, errors, ...) and writes with a side effect
or a value check are looked up in tables keyed by index (``_LIVE``,
``_CHECK``, ``_APPLY``).  The PDO configuration (0x1400-0x1BFF) follows the
CiA 301 rules (a PDO's mapping changes only while it is invalid, bit 31 of its
COB-ID) and is compiled into :class:`Pdo` records that the node glue packs
and unpacks with ``struct``.  What the store does with objects an EDS lacks:
``docs/sim.md``.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from canopen.objectdictionary import datatypes as dt
from canopen.sdo.exceptions import SdoAbortedError

from ..cia402 import profile
from ..cia402.compat import od_object
from .axis import DEFAULT_FE_TIMEOUT_S, FE_OFF, Axis, wrap_i32

__all__ = [
    "ObjectStore",
    "Pdo",
    "StoreHooks",
    "ABORT_VALUE_RANGE",
    "ABORT_CANNOT_MAP",
    "ABORT_PDO_LENGTH",
    "ABORT_STATE",
]

# SDO abort codes (CiA 301)
ABORT_VALUE_RANGE = 0x06090030
ABORT_CANNOT_MAP = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_STATE = 0x08000022

#: objects whose writes the homing and the software limits read (0x6098, 0x6099, 0x609A, 0x607C, 0x607D)
HOMING_OBJECTS = (0x6098, 0x6099, 0x609A, 0x607C, 0x607D)
#: manufacturer object of the simulated drive: 1 once homing was attained since power-on (docs/sim.md)
REFERENCED_OBJECT = 0x2100
_PDO_INVALID = 1 << 31
_PDO_EXTENDED = 1 << 29
#: CAN-IDs a PDO must not use (CiA 301 restricted CAN-IDs), as (first, last)
_RESTRICTED_IDS = ((0x000, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F), (0x6E0, 0x6FF), (0x701, 0x7FF))
_STRUCT_CODES = {
    dt.INTEGER8: "b",
    dt.INTEGER16: "h",
    dt.INTEGER32: "i",
    dt.INTEGER64: "q",
    dt.UNSIGNED8: "B",
    dt.UNSIGNED16: "H",
    dt.UNSIGNED32: "I",
    dt.UNSIGNED64: "Q",
    dt.REAL32: "f",
    dt.REAL64: "d",
    dt.BOOLEAN: "?",
}


def _abort(code: int) -> SdoAbortedError:
    return SdoAbortedError(code)


class StoreHooks(Protocol):
    """What the store asks of the node glue."""

    def heartbeat_consumer_changed(self, node: int | None) -> None:
        """0x1016:1 now watches ``node`` (None: nobody)."""

    def heartbeat_producer_written(self) -> None:
        """0x1017 was written (canopen restarted the producer)."""

    def pdos_changed(self) -> None:
        """The PDO configuration changed (re-subscribe RPDO COB-IDs)."""


@dataclass
class Pdo:
    """One valid PDO compiled for the cyclic path.

    ``entries`` are ``(index, subindex)`` in frame order, ``codec`` packs or
    unpacks them; for RPDOs ``cw_at``/``target_at`` give the position of
    0x6040/0x607A in the unpacked tuple (None: not mapped).
    """

    number: int
    cob_id: int
    trans_type: int
    entries: tuple[tuple[int, int], ...]
    codec: struct.Struct
    cw_at: int | None = None
    target_at: int | None = None
    getters: tuple[Callable[[], Any], ...] = ()
    _count: int = field(default=0, repr=False)

    @property
    def synchronous(self) -> bool:
        """RPDO acted on at the next SYNC (types 0..240), not at once (254, 255)."""
        return self.trans_type <= 240

    def due(self) -> bool:
        """Count one SYNC; True on every ``trans_type``-th (TPDO types 1..240)."""
        self._count += 1
        if self._count >= self.trans_type:
            self._count = 0
            return True
        return False


def _restricted(can_id: int) -> bool:
    return any(lo <= can_id <= hi for lo, hi in _RESTRICTED_IDS)


class ObjectStore:
    """The read/write callbacks and the stored parameters of one simulated drive.

    Parameters
    ----------
    od : canopen.ObjectDictionary
    data : dict
        The ``LocalNode.data_store`` (index -> subindex -> raw bytes).
    axis : Axis
        Behaviour the values come from and go to.
    stored : dict
        ``{(index, subindex): value}`` restored at power-on and NMT reset.
    default_cycle_s : float
        Cycle when neither 0x60C2 nor 0x1006 gives one, s.
    hooks : StoreHooks
    """

    def __init__(
        self,
        od: Any,
        data: dict[int, dict[int, bytes]],
        axis: Axis,
        stored: dict[tuple[int, int], int],
        default_cycle_s: float,
        hooks: StoreHooks,
    ) -> None:
        self.od = od
        self.data = data
        self.axis = axis
        self.stored = {k: v for k, v in stored.items() if od_object(od, *k) is not None}
        self.default_cycle_s = default_cycle_s
        self.hooks = hooks
        self.tpdos: list[Pdo] = []
        self.rpdos: dict[int, Pdo] = {}
        self.decel_fallback = float(stored.get((0x6085, 0), 1))
        self.write_checks: dict[int, Callable[[int, int], None]] = {
            0x6060: self._check_mode,
            0x1005: self._check_sync_cob,
            0x605A: self._range(0, 8),
            0x6007: self._range(0, 3),
            0x6085: self._range(1, None),
            0x1003: self._check_history,
        }
        self.write_effects: dict[int, Callable[[int, int], None]] = {
            0x6040: lambda sub, v: axis.controlword(v),
            0x1016: self._apply_hb_consumer,
            0x1017: lambda sub, v: hooks.heartbeat_producer_written(),
            0x1003: lambda sub, v: axis.error_history.clear(),
        }
        for index in (0x6060, 0x1006, 0x60C2, 0x6065, 0x6066, 0x605A, 0x6007, 0x6085, *HOMING_OBJECTS):
            self.write_effects[index] = lambda sub, v: self.load_settings()
        for index in self.pdo_indices():
            is_map = index & 0x0200
            self.write_checks[index] = functools.partial(self._check_pdo_map if is_map else self._check_pdo_comm, index)
            self.write_effects[index] = lambda sub, v: self.build_pdos()
        self.live_readers: dict[int, Callable[[int], Any]] = {
            0x6041: lambda sub: axis.statusword(),
            0x6064: lambda sub: axis.position_counts,
            0x606C: lambda sub: axis.velocity_counts,
            0x6061: lambda sub: axis.settings.mode,
            0x6040: lambda sub: axis.cw,
            0x607A: lambda sub: wrap_i32(axis.target_counts),
            0x1001: lambda sub: axis.error_register,
            0x603F: lambda sub: axis.error_code,
            0x1003: self._error_history,
            0x60FD: lambda sub: axis.switches.inputs(axis.switches.physical(axis.model.position)),
            REFERENCED_OBJECT: lambda sub: int(axis.referenced),
        }

    # ------------------------------------------------------------------ values

    def has(self, index: int, subindex: int = 0) -> bool:
        """Whether the object dictionary has ``index:subindex``."""
        return od_object(self.od, index, subindex) is not None

    def value(self, index: int, subindex: int = 0, fallback: Any = None) -> Any:
        """Stored value (data store, else the EDS value or default), without live reads; else ``fallback``."""
        obj = od_object(self.od, index, subindex)
        if obj is None:
            return fallback
        raw = self.data.get(index, {}).get(subindex)
        if raw is not None:
            return obj.decode_raw(raw)
        for v in (obj.value, obj.default):
            if v is not None:
                return v
        return fallback

    def live(self, index: int, subindex: int = 0) -> Any:
        """The value a read (SDO or TPDO) returns: the live value, else the stored one."""
        reader = self.live_readers.get(index)
        value = reader(subindex) if reader is not None else None
        return self.value(index, subindex, 0) if value is None else value

    def _error_history(self, sub: int) -> int:
        hist = self.axis.error_history
        if sub == 0:
            return len(hist)
        return hist[-sub] if sub <= len(hist) else 0

    def pdo_indices(self) -> list[int]:
        """Every PDO communication and mapping index (0x1400-0x1BFF) in the object dictionary."""
        return [i for i in range(0x1400, 0x1C00) if i in self.od]

    # ------------------------------------------------------------------ canopen callbacks

    def on_read(self, index: int, subindex: int, od: Any) -> Any:
        """``LocalNode`` read callback: a live value, or None to let canopen answer from the store."""
        reader = self.live_readers.get(index)
        return None if reader is None else reader(subindex)

    def on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        """``LocalNode`` write callback: check (SDO abort on a bad value), store, then act."""
        value = od.decode_raw(data)
        check = self.write_checks.get(index)
        if check is not None:
            check(subindex, value)
        self.data.setdefault(index, {})[subindex] = bytes(data)  # canopen stores it again afterwards
        apply = self.write_effects.get(index)
        if apply is not None:
            apply(subindex, value)

    def restore(self, comm_only: bool) -> None:
        """Forget SDO-written values (all, or the communication area 0x1000-0x1FFF) and apply the stored ones."""
        for index in list(self.data):
            if index < 0x2000 or not comm_only:
                del self.data[index]
        for (index, sub), value in self.stored.items():
            if comm_only and index >= 0x2000:
                continue
            obj = od_object(self.od, index, sub)
            self.data.setdefault(index, {})[sub] = obj.encode_raw(value)
        self.load_settings()
        self._apply_hb_consumer(1, int(self.value(0x1016, 1, 0)))
        self.build_pdos()

    def load_settings(self) -> None:
        """Copy the values the behaviour reads into ``axis.settings`` (and the servo cycle)."""
        s, v = self.axis.settings, self.value
        ip_value, ip_index = int(v(0x60C2, 1, 0)), int(v(0x60C2, 2, 0))
        interp_us = round(ip_value * 10.0 ** (ip_index + 6)) if ip_value > 0 else 0
        s.cycle_us = int(v(0x1006, 0, interp_us))  # without 0x1006 the SYNC watchdog uses 0x60C2
        s.fe_window = int(v(0x6065, 0, FE_OFF))
        s.fe_timeout_s = int(v(0x6066, 0, DEFAULT_FE_TIMEOUT_S * 1000)) / 1000.0
        s.qs_option = int(v(0x605A, 0, 2))
        s.abort_option = int(v(0x6007, 0, 1))
        s.decel = float(v(0x6085, 0, self.decel_fallback))
        mode = int(v(0x6060, 0, 0))
        s.mode = mode if mode in (0, profile.MODE_CSP, profile.MODE_HOMING) else 0
        s.home_method = int(v(0x6098, 0, 35))
        s.home_speed_switch, s.home_speed_zero = float(v(0x6099, 1, 0)), float(v(0x6099, 2, 0))
        s.home_accel, s.home_offset = float(v(0x609A, 0, 0)), int(v(0x607C, 0, 0))
        s.sw_min, s.sw_max = int(v(0x607D, 1, 0)), int(v(0x607D, 2, 0))
        self.axis.set_dt(ip_value, ip_index, s.cycle_us, self.default_cycle_s)

    # ------------------------------------------------------------------ checks

    @staticmethod
    def _range(lo: int, hi: int | None) -> Callable[[int, int], None]:
        def check(sub: int, value: int) -> None:
            if value < lo or (hi is not None and value > hi):
                raise _abort(ABORT_VALUE_RANGE)

        return check

    @staticmethod
    def _check_mode(sub: int, value: int) -> None:
        if value not in (0, profile.MODE_CSP, profile.MODE_HOMING):
            raise _abort(ABORT_VALUE_RANGE)  # CSP and homing only

    @staticmethod
    def _check_sync_cob(sub: int, value: int) -> None:
        if value & 0x7FF != profile.SYNC_COB_ID or value & 0x40000000:
            raise _abort(ABORT_VALUE_RANGE)  # fixed SYNC COB-ID, consumer only

    @staticmethod
    def _check_history(sub: int, value: int) -> None:
        if sub != 0 or value != 0:
            raise _abort(ABORT_VALUE_RANGE)  # only "clear the history" is writable

    def _apply_hb_consumer(self, sub: int, raw: int) -> None:
        if sub != 1:
            return
        node, ms = (raw >> 16) & 0x7F, raw & 0xFFFF
        watched = node if node and ms else None
        self.hooks.heartbeat_consumer_changed(watched)
        self.axis.set_heartbeat_consumer(ms / 1000.0 if watched is not None else 0.0)

    def _check_pdo_comm(self, index: int, sub: int, value: int) -> None:
        rx = index < 0x1800
        if sub == 1:
            current = int(self.value(index, 1, _PDO_INVALID))
            if value & _PDO_EXTENDED:
                raise _abort(ABORT_VALUE_RANGE)  # 11-bit identifiers only
            valid_now, valid_new = not current & _PDO_INVALID, not value & _PDO_INVALID
            if valid_now and valid_new and (current & 0x7FF) != (value & 0x7FF):
                raise _abort(ABORT_VALUE_RANGE)  # a valid PDO's id changes only while invalid
            if valid_new and _restricted(value & 0x7FF):
                raise _abort(ABORT_VALUE_RANGE)
            n = int(self.value(index + 0x200, 0, 0))
            if valid_new and not valid_now and n:  # the mapping must hold before the PDO is created
                self._compile(index + 0x200, [int(self.value(index + 0x200, k, 0)) for k in range(1, n + 1)])
                if not rx and not 1 <= int(self.value(index, 2, 0)) <= 240:
                    raise _abort(ABORT_VALUE_RANGE)
        elif sub == 2:
            ok = value <= 240 or value >= 254 if rx else 1 <= value <= 240
            if not ok:
                raise _abort(ABORT_VALUE_RANGE)  # TPDOs on SYNC only; RPDO any but 241..253

    def _check_pdo_map(self, index: int, sub: int, value: int) -> None:
        comm = index - 0x200
        if value == self.value(index, sub):
            return  # rewriting the same value is harmless
        if not int(self.value(comm, 1, _PDO_INVALID)) & _PDO_INVALID:
            raise _abort(ABORT_STATE)  # CiA 301: invalidate the PDO first
        if sub == 0:
            if value:
                entries = [int(self.value(index, k, 0)) for k in range(1, value + 1)]
                self._compile(index, entries)
        elif int(self.value(index, 0, 0)) != 0:
            raise _abort(ABORT_STATE)  # entries change only while sub 0 is 0
        elif value and not self._mappable(value, rx=index < 0x1A00):
            raise _abort(ABORT_CANNOT_MAP)

    def _mappable(self, entry: int, rx: bool) -> bool:
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        obj = od_object(self.od, index, sub)
        if obj is None or not obj.pdo_mappable or obj.data_type not in _STRUCT_CODES:
            return False
        if bits != len(obj) or bits not in (8, 16, 32, 64):
            return False
        return obj.writable if rx else obj.readable

    def _compile(self, map_index: int, entries: list[int]) -> tuple[tuple[tuple[int, int], ...], struct.Struct]:
        rx = map_index < 0x1A00
        if any(not e or not self._mappable(e, rx) for e in entries):
            raise _abort(ABORT_CANNOT_MAP)
        if sum(e & 0xFF for e in entries) > 64:
            raise _abort(ABORT_PDO_LENGTH)
        pairs = tuple((e >> 16, (e >> 8) & 0xFF) for e in entries)
        codes = "".join(_STRUCT_CODES[od_object(self.od, i, s).data_type] for i, s in pairs)
        return pairs, struct.Struct("<" + codes)

    # ------------------------------------------------------------------ PDOs

    def build_pdos(self) -> None:
        """Compile every valid PDO (COB-ID bit 31 clear, mapping not empty) and tell the glue."""
        tpdos, rpdos = [], {}
        for comm in (i for i in self.pdo_indices() if not i & 0x0200):
            cob = int(self.value(comm, 1, _PDO_INVALID))
            n = int(self.value(comm + 0x200, 0, 0))
            if cob & _PDO_INVALID or n == 0:
                continue
            entries = [int(self.value(comm + 0x200, k, 0)) for k in range(1, n + 1)]
            pairs, codec = self._compile(comm + 0x200, entries)
            number = (comm & 0x1FF) + 1
            pdo = Pdo(number, cob & 0x7FF, int(self.value(comm, 2, 255)), pairs, codec)
            if comm < 0x1800:
                indices = [i for i, _ in pairs]
                pdo.cw_at = indices.index(0x6040) if 0x6040 in indices else None
                pdo.target_at = indices.index(0x607A) if 0x607A in indices else None
                rpdos[pdo.cob_id] = pdo
            else:
                if not 1 <= pdo.trans_type <= 240:
                    raise _abort(ABORT_VALUE_RANGE)
                pdo.getters = tuple(self._getter(i, s) for i, s in pairs)
                tpdos.append(pdo)
        self.tpdos, self.rpdos = tpdos, rpdos
        self.hooks.pdos_changed()

    def _getter(self, index: int, sub: int) -> Callable[[], Any]:
        """A zero-argument reader of what a TPDO carries for ``index:sub`` (live, else stored)."""
        reader = self.live_readers.get(index)
        if reader is not None and index != 0x1003:
            return functools.partial(reader, sub)
        return functools.partial(self.live, index, sub)
