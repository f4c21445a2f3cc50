"""Homing (CiA 402 mode 6) by the executor: the objects, the loop phase, the run.

Sequence (:func:`run_homing`, after bring-up, over the same bus session):

1. per joint that needs homing, by SDO, written and read back: method 0x6098,
   speeds 0x6099:1 (switch search) and 0x6099:2 (zero search), acceleration
   0x609A and home offset 0x607C (task units x counts_per_unit), then mode
   0x6060 = 6, checked in 0x6061 (:func:`homing_steps`);
2. one cyclic loop (SYNC every cycle, TPDO feedback, EMCY, heartbeats and every
   watchdog of :mod:`woodctl.bus.loop.watchdogs`): NMT start, enable, then
   :class:`HomingPhase` starts the groups of ``can.homing.order`` in turn with
   controlword bit 4 and watches statusword bits 10/12/13; a homing error, a
   timeout, a drive fault or a lost heartbeat stops every axis (quick stop)
   and the run ends with exit 4; otherwise disable, NMT pre-operational;
3. mode 0x6060 = 8 again (0x6061 checked), position actual 0x6064 read: the
   homed positions.

``docs/executor.md`` ("Homing") has the phase and the messages.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ...cia402 import profile as cia402
from ...cia402.profile import Command, State
from ...errors import BusError
from ...task.homing import HomingConfig, JointHoming
from ..config import AxisConfig
from ..loop.faultlog import Fault, FaultKind
from ..loop.phase import Phase
from ..loop.phases import LoopLogic

__all__ = [
    "HomingObjects",
    "HomingPhase",
    "HomingResult",
    "HomingFailed",
    "homing_objects",
    "homing_steps",
    "homing_lines",
    "write_homing",
    "back_to_csp",
    "HOMING_ERROR",
    "HOMING_TIMEOUT",
    "REFERENCED_OBJECT",
]

#: fault kinds of the homing phase
HOMING_ERROR = "homing-error"
HOMING_TIMEOUT = "homing-timeout"
#: drive-side record "homed since power-on" the refusal reads (the simulated drive's 0x2100:0, docs/sim.md)
REFERENCED_OBJECT = (0x2100, 0)
SW_HOMING_ATTAINED = 1 << 12
SW_HOMING_ERROR = 1 << 13
#: cycles after the start edge before bits 10/12/13 count (RPDO at SYNC k acts at k+1, its TPDO comes after)
START_CYCLES = 4
_U32 = 2**32 - 1
_CW = cia402.CONTROLWORD
_CW_START = _CW[Command.ENABLE_OPERATION] | (1 << 4)

Step = tuple[str, int, int, bytes]


class HomingFailed(BusError):
    """Homing ended in a fault (after the controlled stop of every axis): exit 4."""


@dataclass(frozen=True)
class HomingObjects:
    """The homing objects of one drive, as written (counts, counts/s, counts/s^2)."""

    method: int
    speed_switch: int
    speed_zero: int
    acceleration: int
    offset: int
    timeout_s: float


def homing_objects(j: JointHoming, counts_per_unit: float, where: str = "can.homing") -> HomingObjects:
    """Task units -> counts (speeds and acceleration rounded up to at least 1 for a moving method)."""
    from ...errors import TaskError

    c = counts_per_unit

    def u32(v: float, name: str) -> int:
        n = max(1, round(v * c)) if v > 0 else 0
        if n > _U32:
            raise TaskError(f"{where}.{name}: {v:g} is {n} counts, over the drive's 32-bit range")
        return n

    off = round(j.offset * c)
    if not -(2**31) <= off < 2**31:
        raise TaskError(f"{where}.offset: {j.offset:g} is {off} counts, over the drive's 32-bit range")
    return HomingObjects(
        j.method,
        u32(j.speed_switch, "speed_switch"),
        u32(j.speed_zero, "speed_zero"),
        u32(j.acceleration, "acceleration"),
        off,
        j.timeout_s,
    )


def homing_steps(h: HomingObjects) -> list[Step]:
    """The SDO writes of one drive's homing, then mode 6: ``(text, index, subindex, data)``."""
    return [
        (f"homing method = {h.method}", 0x6098, 0, struct.pack("<b", h.method)),
        (f"homing speed, switch search = {h.speed_switch} counts/s", 0x6099, 1, struct.pack("<I", h.speed_switch)),
        (f"homing speed, zero search = {h.speed_zero} counts/s", 0x6099, 2, struct.pack("<I", h.speed_zero)),
        (f"homing acceleration = {h.acceleration} counts/s^2", 0x609A, 0, struct.pack("<I", h.acceleration)),
        (f"home offset = {h.offset} counts", 0x607C, 0, struct.pack("<i", h.offset)),
        ("mode of operation = 6 (homing)", 0x6060, 0, struct.pack("<b", cia402.MODE_HOMING)),
    ]


def homing_lines(axes: Sequence[AxisConfig], cfg: HomingConfig) -> list[str]:
    """The homing sequence as text (for ``--dry-run`` and ``woodctl home --dry-run``)."""
    lines = []
    for a, j in zip(axes, cfg.joints, strict=True):
        if j.absolute:
            lines.append(f"joint {a.name} (node {a.node}): absolute = true, not homed")
            continue
        h = homing_objects(j, a.counts_per_unit)
        lines.append(f"joint {a.name} (node {a.node}), by SDO, each read back:")
        lines += [f"  write 0x{idx:04X}:{sub} {text} ({data.hex()})" for text, idx, sub, data in homing_steps(h)]
        lines.append("  read 0x6061 (mode of operation display), expect 6")
    groups = "; then ".join(", ".join(axes[i].name for i in g) for g in cfg.order)
    lines.append(
        f"cyclic loop: NMT start, enable, controlword bit 4 to {groups or 'nobody'}; wait for statusword "
        f"bits 10 + 12 (homing attained), bit 13 = homing error; disable; NMT pre-operational"
    )
    lines.append("per homed joint: write 0x6060 = 8, read 0x6061 (expect 8), read 0x6064 (the homed position)")
    return lines


def _sdo_checked(node: Any, steps: Sequence[Step]) -> None:
    for text, index, sub, data in steps:
        node.sdo.download(index, sub, data)
        back = bytes(node.sdo.upload(index, sub))[: len(data)]
        if back != data and index != 0x6060:
            raise BusError(
                f"node {node.id}: 0x{index:04X}:{sub} ({text.split(' = ')[0]}) reads back as 0x{back[::-1].hex()}, "
                f"wrote 0x{data[::-1].hex()}"
            )


def _mode_is(node: Any, mode: int) -> None:
    got = struct.unpack("<b", node.sdo.upload(0x6061, 0)[:1])[0]
    if got != mode:
        time.sleep(0.05)  # some drives switch mode asynchronously
        got = struct.unpack("<b", node.sdo.upload(0x6061, 0)[:1])[0]
    if got != mode:
        raise BusError(f"node {node.id}: mode of operation display 0x6061 reads {got}, expected {mode}")


def _sdo(what: str, node: Any, fn: Callable[[], Any]) -> Any:
    import canopen

    try:
        return fn()
    except canopen.SdoAbortedError as exc:
        raise BusError(f"node {node.id}: SDO {what} aborted: {exc}") from None
    except canopen.SdoCommunicationError as exc:
        raise BusError(f"node {node.id}: SDO {what}: {exc}") from None


def write_homing(node: Any, h: HomingObjects) -> None:
    """Write one drive's homing objects and mode 6, each read back (BusError naming node and object)."""
    _sdo("homing objects", node, lambda: _sdo_checked(node, homing_steps(h)))
    _sdo("0x6061 (mode display)", node, lambda: _mode_is(node, cia402.MODE_HOMING))


def back_to_csp(node: Any) -> int:
    """Mode 8 again (0x6061 checked); returns position actual 0x6064, counts."""
    csp = [("mode of operation = 8 (CSP)", 0x6060, 0, struct.pack("<b", cia402.MODE_CSP))]
    _sdo("0x6060 (mode)", node, lambda: _sdo_checked(node, csp))
    _sdo("0x6061 (mode display)", node, lambda: _mode_is(node, cia402.MODE_CSP))
    raw = _sdo("0x6064 (position actual)", node, lambda: node.sdo.upload(0x6064, 0))
    return int(struct.unpack("<i", bytes(raw)[:4])[0])


@dataclass
class HomingPhase:
    """Phase.HOMING of :class:`~woodctl.bus.loop.phases.LoopLogic`: the groups in turn, bit 4, bits 10/12/13.

    ``objects[i]`` is None for an axis not homed (absolute): it stays in CSP, held where it stands.
    """

    axes: Sequence[AxisConfig]
    objects: Sequence[HomingObjects | None]
    groups: Sequence[Sequence[int]]
    group: int = 0
    k_group: int = 0
    attained: list[bool] = field(default_factory=list)
    attained_s: list[float | None] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.attained = [False] * len(self.axes)
        self.attained_s = [None] * len(self.axes)

    def current(self) -> Sequence[int]:
        """Axis indices of the group homing now (empty once all are done)."""
        return self.groups[self.group] if self.group < len(self.groups) else ()

    def begin(self, logic: LoopLogic, k: int) -> None:
        """Every drive is enabled: the first group starts."""
        self.group, self.k_group = 0, k

    def step(self, logic: LoopLogic, k: int, now_ns: int) -> None:
        """Controlwords for this cycle; the checks of the running group."""
        track = logic.track
        group = self.current()
        for i in range(logic.n):
            logic.cw[i] = _CW_START if i in group else _CW[Command.ENABLE_OPERATION]
            if self.objects[i] is not None:
                logic.target[i] = track.pos[i]  # mode 6 ignores 0x607A; CSP after homing starts where the axis is
        for i in range(logic.n):
            s = track.states[i]
            if (
                track.fresh[i]
                and s is not State.OPERATION_ENABLED
                and s not in (State.FAULT, State.FAULT_REACTION_ACTIVE)
            ):
                logic.fault(
                    FaultKind.DRIVE_STATE, i, f"drive left OPERATION_ENABLED: {s.name if s else '?'}", now_ns, k
                )
        if not group:
            logic.enter(Phase.FINISH, k)
            return
        elapsed = (k - self.k_group) * logic.cycle_s
        counting = k - self.k_group >= START_CYCLES
        for i in group:
            h = self.objects[i]
            assert h is not None
            sw = track.sw[i]
            if counting and track.fresh[i] and sw & SW_HOMING_ERROR:
                logic.fault(HOMING_ERROR, i, f"statusword 0x{sw:04X}: bit 13 (homing error)", now_ns, k)
            elif counting and track.fresh[i] and sw & SW_HOMING_ATTAINED and sw & cia402.SW_TARGET_REACHED:
                if not self.attained[i]:
                    self.attained[i], self.attained_s[i] = True, elapsed
            elif not self.attained[i] and elapsed > h.timeout_s:
                logic.fault(HOMING_TIMEOUT, i, f"not homed within {h.timeout_s:g} s", now_ns, k)
        if all(self.attained[i] for i in group):
            self.group, self.k_group = self.group + 1, k


@dataclass
class HomingResult:
    """What :func:`run_homing` returns: exit code 0 (homed) or 4, positions, the loop's result."""

    exit_code: int
    homed: list[bool]
    positions_counts: list[int | None]
    positions: list[float | None]
    loop: Any
    faults: list[Fault]
    message: str = ""
    attained_s: list[float | None] = field(default_factory=list)

    def as_dict(self, axes: Sequence[AxisConfig], objects: Sequence[HomingObjects | None]) -> dict[str, Any]:
        """The report's ``homing`` section."""
        return {
            "exit_code": self.exit_code,
            "message": self.message,
            "joints": [
                {
                    "name": a.name,
                    "node": a.node,
                    "method": None if h is None else h.method,
                    "offset_counts": None if h is None else h.offset,
                    "homed": self.homed[i],
                    "position_counts": self.positions_counts[i],
                    "position": self.positions[i],
                    "time_s": self.attained_s[i] if self.attained_s else None,
                }
                for i, (a, h) in enumerate(zip(axes, objects, strict=True))
            ],
            "faults": [f.as_dict() for f in self.faults],
        }


def failure_line(
    faults: Sequence[Fault], axes: Sequence[AxisConfig], objects: Sequence[HomingObjects | None], group: Sequence[int]
) -> str:
    """One line naming the joint, the method and what happened (the first fault)."""
    f = faults[0]
    idx = next((i for i, a in enumerate(axes) if a.node == f.node), None)
    who = [idx] if idx is not None else list(group)

    def name(i: int) -> str:
        h = objects[i]
        return f"joint {axes[i].name} (node {axes[i].node}, method {h.method if h else 'none'})"

    return f"homing failed: {', '.join(name(i) for i in who) or 'no joint'}: {f.kind}: {f.detail}"
