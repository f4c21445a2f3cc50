"""Real-drive quirks for the simulated drive (issue 19): what CiA 301/402 allow and real drives do.

``python -m woodctl.sim --quirks SPEC`` (repeatable); a spec is ``[node=N:]name[=value]:...``
(no ``node``: every drive), e.g. ``--quirks node=2:late-mode=0.3:slow-enable=2.5``.  Names:

=====================  ==========================================================================
``late-mode=S``        0x6061 shows the mode written to 0x6060 only S seconds later
``slow-enable=S``      transition 4 (SWITCHED_ON -> OPERATION_ENABLED) takes S seconds
``qs-options=A/B/..``  0x605A accepts only these option codes (others: abort 0x06090030)
``no-bit10``           statusword bit 10 never set in QUICK_STOP_ACTIVE (reserved there in CSP)
``static-pdo``         the PDO mappings 0x1600.. / 0x1A00.. are read-only (abort 0x06010002)
``no-1016``            the drive has no 0x1016 (consumer heartbeat): SDO abort 0x06020000
``boot-emcy=0xNNNN``   an EMCY with that code at every boot, no fault (a warning)
``boot-fault=0xNNNN``  the drive enters FAULT at every boot, with that EMCY
``vendor=V``           0x1018:1 reads V (another vendor's identity); ``product=P``, ``revision=R`` too
=====================  ==========================================================================

A warning EMCY while streaming: ``--inject emcy:node=N:at=T:code=0xNNNN:fault=0``.  The hooks
replace methods on one drive's instances, so quirks apply per node (docs/sim.md, "Quirks").
:func:`gate_sdo` (always on) silences the SDO server in NMT STOPPED (CiA 301).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from canopen.sdo.exceptions import SdoAbortedError

from ..cia402 import profile
from ..cia402.compat import nmt_state_code
from ..cia402.profile import State
from ..errors import UsageError

__all__ = ["Quirks", "parse_quirks", "quirks_from", "apply_quirks", "gate_sdo", "QUIRK_NAMES"]

QUIRK_NAMES = (
    "late-mode",
    "slow-enable",
    "qs-options",
    "no-bit10",
    "static-pdo",
    "no-1016",
    "boot-emcy",
    "boot-fault",
    "vendor",
    "product",
    "revision",
)
_FLAGS = ("no-bit10", "static-pdo", "no-1016")
_NMT_STOPPED = 0x04
_ABORT_NO_OBJECT = 0x06020000
_ABORT_READ_ONLY = 0x06010002
_ABORT_VALUE_RANGE = 0x06090030


@dataclass
class Quirks:
    """The quirks of one drive (defaults: none)."""

    late_mode_s: float = 0.0
    slow_enable_s: float = 0.0
    qs_options: tuple[int, ...] | None = None
    no_bit10: bool = False
    static_pdo: bool = False
    no_1016: bool = False
    boot_emcy: int | None = None
    boot_fault: int | None = None
    identity: dict[int, int] = field(default_factory=dict)  # 0x1018 sub-index -> value

    def merged(self, other: Quirks) -> Quirks:
        """This drive's quirks with ``other``'s set ones added (a per-node spec over an all-node one)."""
        out = Quirks(**{k: v for k, v in self.__dict__.items() if k != "identity"}, identity=dict(self.identity))
        for k, v in other.__dict__.items():
            if k == "identity":
                out.identity.update(v)
            elif v not in (0.0, None, False):
                setattr(out, k, v)
        return out


def _bad(spec: str, why: str) -> UsageError:
    return UsageError(f"--quirks: bad value {spec!r}: {why}")


def _int(spec: str, name: str, value: str, lo: int, hi: int) -> int:
    try:
        v = int(value, 0)
    except ValueError:
        raise _bad(spec, f"{name}={value!r} is not an integer") from None
    if not lo <= v <= hi:
        raise _bad(spec, f"{name}={value} must be in {lo}..0x{hi:X}")
    return v


def _seconds(spec: str, name: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise _bad(spec, f"{name}={value!r} is not a number of seconds") from None
    if not 0 < v <= 60:
        raise _bad(spec, f"{name}={value} must be in (0, 60] s")
    return v


def _one(q: Quirks, spec: str, name: str, value: str | None) -> None:
    if name in _FLAGS:
        if value is not None:
            raise _bad(spec, f"{name} takes no value")
        setattr(q, name.replace("-", "_"), True)
        return
    if value is None:
        raise _bad(spec, f"{name} needs a value ({name}=...)")
    if name == "late-mode":
        q.late_mode_s = _seconds(spec, name, value)
    elif name == "slow-enable":
        q.slow_enable_s = _seconds(spec, name, value)
    elif name == "qs-options":
        q.qs_options = tuple(_int(spec, name, x, -32768, 32767) for x in value.split("/"))
    elif name in ("boot-emcy", "boot-fault"):
        code = _int(spec, name, value, 1, 0xFFFF)
        setattr(q, name.replace("-", "_"), code)
    else:
        q.identity[{"vendor": 1, "product": 2, "revision": 3}[name]] = _int(spec, name, value, 0, 0xFFFFFFFF)


def parse_quirks(specs: Sequence[str], nodes: Sequence[int]) -> dict[int, Quirks]:
    """``--quirks`` values -> quirks per node (only nodes with a quirk appear).

    Raises
    ------
    woodctl.errors.UsageError
        (exit 2) an unknown name, a bad value, or a node not among ``nodes``; naming ``--quirks``.
    """
    out: dict[int, Quirks] = {}
    for spec in specs:
        q, target = Quirks(), None
        items = [p.strip() for p in spec.split(":") if p.strip()]
        if not items:
            raise _bad(spec, f"empty; expected [node=N:]name[=value]:..., names {', '.join(QUIRK_NAMES)}")
        for item in items:
            name, sep, value = item.partition("=")
            name = name.strip().lower()
            if name == "node":
                target = _int(spec, "node", value, 1, 127)
                if target not in nodes:
                    raise _bad(spec, f"node {target} is not one of --nodes {list(nodes)}")
                continue
            if name not in QUIRK_NAMES:
                raise _bad(spec, f"unknown quirk {name!r}; expected one of {', '.join(QUIRK_NAMES)}")
            _one(q, spec, name, value.strip() if sep else None)
        for n in [target] if target is not None else nodes:
            out[n] = out[n].merged(q) if n in out else q
    return out


# ---------------------------------------------------------------------------- hooks


def gate_sdo(drive: Any) -> None:
    """CiA 301: no SDO in NMT STOPPED. Re-subscribe the SDO server behind an NMT-state check."""
    node, net = drive.node, drive.network
    server = node.sdo.on_request

    def on_request(can_id: int, data: bytearray, timestamp: float) -> None:
        if nmt_state_code(node.nmt) != _NMT_STOPPED:
            server(can_id, data, timestamp)

    subs = net.subscribers[node.sdo.rx_cobid]
    subs[subs.index(server)] = on_request
    node.sdo.on_request = on_request  # what LocalNode.remove_network unsubscribes


def apply_quirks(drive: Any, q: Quirks) -> None:
    """Install ``q`` on one :class:`~woodctl.sim.node.SimDrive` (before its first boot)."""
    axis, store = drive.axis, drive.store
    drive.quirks = q
    if q.late_mode_s:
        _late_mode(drive, q.late_mode_s)
    if q.slow_enable_s:
        _slow_enable(axis, q.slow_enable_s)
    if q.qs_options is not None:
        allowed = frozenset(q.qs_options)

        def check_qs(sub: int, value: int) -> None:
            if value not in allowed:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)

        store.write_checks[0x605A] = check_qs
    if q.no_bit10:
        plain = axis.statusword
        axis.statusword = lambda: plain() & ~profile.SW_TARGET_REACHED
    if q.static_pdo:
        for index in [i for i in store.pdo_indices() if 0x1600 <= i < 0x1800 or 0x1A00 <= i < 0x1C00]:
            store.write_checks[index] = _read_only(store, index)
    if q.no_1016 and 0x1016 in store.od:
        del store.od[0x1016]
        store.stored = {k: v for k, v in store.stored.items() if k[0] != 0x1016}
    for sub, value in q.identity.items():
        store.stored[(0x1018, sub)] = value
    if q.identity or q.no_1016:
        store.restore(comm_only=True)
    if q.boot_emcy is not None or q.boot_fault is not None:
        _boot_emcy(drive, q)


def _late_mode(drive: Any, delay_s: float) -> None:
    store, axis, clock = drive.store, drive.axis, drive.clock
    state = {"shown": int(axis.settings.mode), "since": -1e9, "pending": int(axis.settings.mode)}
    apply_mode = store.write_effects[0x6060]

    def on_mode(sub: int, value: int) -> None:
        state["shown"] = display(0)
        state["pending"], state["since"] = int(value), clock()
        apply_mode(sub, value)

    def display(sub: int) -> int:
        if clock() - state["since"] >= delay_s:
            state["shown"] = state["pending"]
        return int(state["shown"])

    store.write_effects[0x6060] = on_mode
    store.live_readers[0x6061] = display


def _slow_enable(axis: Any, delay_s: float) -> None:
    enter, poll, sync = axis.enter, axis.poll, axis.sync
    pending = {"at": None}

    def _enter(new: State) -> None:
        if new is State.OPERATION_ENABLED and axis.state in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON):
            if axis.state is State.READY_TO_SWITCH_ON:
                enter(State.SWITCHED_ON)  # transitions 3 + 4 in one controlword: 3 now, 4 after the delay
            if pending["at"] is None:
                pending["at"] = axis.clock() + delay_s
            return  # still switching on (brake release, commutation search)
        pending["at"] = None
        enter(new)

    def _due() -> None:
        at = pending["at"]
        if at is not None and axis.clock() >= at:
            pending["at"] = None
            enter_cw = profile.controlword_command(axis.cw, None, State.SWITCHED_ON)
            if axis.state is State.SWITCHED_ON and enter_cw is profile.Command.ENABLE_OPERATION:
                enter(State.OPERATION_ENABLED)

    def _poll(now: float) -> None:
        _due()
        poll(now)

    def _sync(now: float) -> bool:
        _due()
        return sync(now)

    axis.enter, axis.poll, axis.sync = _enter, _poll, _sync


def _read_only(store: Any, index: int) -> Any:
    def check(sub: int, value: int) -> None:
        if value != store.value(index, sub):
            raise SdoAbortedError(_ABORT_READ_ONLY)

    return check


def _boot_emcy(drive: Any, q: Quirks) -> None:
    boot = drive.boot

    def _boot() -> None:
        boot()
        with drive.lock:
            if q.boot_fault is not None:
                from .axis import error_register_bits

                drive.axis.fault(q.boot_fault, error_register_bits(q.boot_fault))
            elif q.boot_emcy is not None:
                drive.axis.signal_error(q.boot_emcy, 0, drive.clock())

    drive.boot = _boot


def quirks_from(specs: Sequence[str] | Mapping[int, Quirks] | None, nodes: Sequence[int]) -> dict[int, Quirks]:
    """Quirks per node from ``--quirks`` strings or an already parsed mapping (None: none)."""
    if not specs:
        return {}
    if isinstance(specs, Mapping):
        return dict(specs)
    return parse_quirks(list(specs), nodes)
