"""CiA 402 (IEC 61800-7-201) drive state machine and the PDO layout, as data.

Shared by the executor (``woodctl.bus``) and the simulated drive
(``woodctl.sim``).  Everything here is a pure, non-blocking function of its
arguments or a constant; nothing waits, nothing touches a bus.  Import cost is
the standard library only (``enum``, ``struct``).

``decode_statusword`` maps a statusword (0x6041) to a :class:`State`;
``controlword_command`` decodes a controlword (0x6040) on the drive side;
``TRANSITION_TABLE`` is the standard's transition table, from which
``TRANSITIONS`` and ``TRANSITION_NUMBERS`` are derived; ``next_command``
gives the executor the next command on the path to a target.  The command
bit patterns, the decoding priority, the quick-stop option codes and the PDO
layout are tabulated in docs/executor.md ("CiA 402 as data").
"""

from __future__ import annotations

import enum
import struct

__all__ = [
    "State",
    "Command",
    "CONTROLWORD",
    "STATUSWORD",
    "TRANSITION_TABLE",
    "TRANSITIONS",
    "TRANSITION_NUMBERS",
    "AUTOMATIC_TRANSITIONS",
    "decode_statusword",
    "encode_statusword",
    "controlword_command",
    "apply_command",
    "next_command",
    "hold_command",
    "quick_stop_stays_active",
    "pack_rpdo",
    "unpack_rpdo",
    "pack_tpdo",
    "unpack_tpdo",
]


# --------------------------------------------------------------------------- states


class State(enum.Enum):
    """CiA 402 drive states.  ``state.name`` is the name used in reports."""

    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"


#: statusword (mask, value) per state (CiA 402 table "state coded in the statusword").
STATUSWORD: dict[State, tuple[int, int]] = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27),
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    State.FAULT: (0x4F, 0x08),
}

# statusword bits beyond the state pattern (CiA 402 / CSP mode)
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_CSP_FOLLOWING = 1 << 12  # CSP: drive follows the command value
SW_CSP_FOLLOWING_ERROR = 1 << 13  # CSP: following error

# controlword bits
CW_SWITCH_ON = 1 << 0
CW_ENABLE_VOLTAGE = 1 << 1
CW_QUICK_STOP = 1 << 2  # 0 = quick stop
CW_ENABLE_OPERATION = 1 << 3
CW_FAULT_RESET = 1 << 7
CW_HALT = 1 << 8


class InvalidStatusword(ValueError):
    """A statusword whose state bits match no CiA 402 state."""


def decode_statusword(sw: int) -> State:
    """Decode a statusword (0x6041) into a :class:`State`.

    Parameters
    ----------
    sw : int
        Statusword, 16 bits.  Bits outside the state mask are ignored.

    Returns
    -------
    State

    Raises
    ------
    InvalidStatusword
        When the state bits (0x6F) match no state (e.g. 0x01).
    """
    for state, (mask, value) in _DECODE_ORDER:
        if sw & mask == value:
            return state
    raise InvalidStatusword(f"statusword 0x{sw:04X} encodes no CiA 402 state")


# 0x6F-masked states first is not required (the patterns are disjoint) but
# keeps the common states quick.
_DECODE_ORDER = tuple(STATUSWORD.items())


def encode_statusword(state: State, extra_bits: int = 0) -> int:
    """Statusword for ``state`` with ``extra_bits`` outside the state mask.

    Parameters
    ----------
    state : State
    extra_bits : int
        Other statusword bits (voltage enabled, remote, target reached, CSP
        following / following error, warning...).  Bits inside the state's mask
        are overwritten by the state pattern; bit 5 (quick stop) is kept from
        ``extra_bits`` for the states whose mask is 0x4F.

    Returns
    -------
    int
        16-bit statusword.
    """
    mask, value = STATUSWORD[state]
    return ((extra_bits & ~mask) | value) & 0xFFFF


# --------------------------------------------------------------------------- commands


class Command(enum.Enum):
    """CiA 402 device control commands (controlword 0x6040)."""

    SHUTDOWN = "SHUTDOWN"
    SWITCH_ON = "SWITCH_ON"
    ENABLE_OPERATION = "ENABLE_OPERATION"
    DISABLE_VOLTAGE = "DISABLE_VOLTAGE"
    QUICK_STOP = "QUICK_STOP"
    DISABLE_OPERATION = "DISABLE_OPERATION"
    FAULT_RESET = "FAULT_RESET"


#: controlword the executor sends for each command (bits 4..15 zero).
CONTROLWORD: dict[Command, int] = {
    Command.SHUTDOWN: 0x0006,
    Command.SWITCH_ON: 0x0007,
    Command.ENABLE_OPERATION: 0x000F,
    Command.DISABLE_VOLTAGE: 0x0000,
    Command.QUICK_STOP: 0x0002,
    Command.DISABLE_OPERATION: 0x0007,
    Command.FAULT_RESET: 0x0080,
}


def controlword_command(cw: int, prev_cw: int | None = None, state: State | None = None) -> Command | None:
    """Decode a controlword into a command (drive side).

    Parameters
    ----------
    cw : int
        Controlword received now (16 bits).
    prev_cw : int or None
        Controlword received before (None: none yet, counts as bit 7 clear).
        FAULT_RESET is returned only on a 0 -> 1 edge of bit 7.
    state : State or None
        Current drive state, only used to tell DISABLE_OPERATION from
        SWITCH_ON (same bits): in OPERATION_ENABLED the pattern 0x07 is
        DISABLE_OPERATION, otherwise SWITCH_ON.

    Returns
    -------
    Command or None
        Never None for a valid integer (every bit combination is a command);
        the return type allows callers to treat "no command" uniformly.
    """
    if cw & CW_FAULT_RESET and not ((prev_cw or 0) & CW_FAULT_RESET):
        return Command.FAULT_RESET
    if not cw & CW_ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not cw & CW_QUICK_STOP:
        return Command.QUICK_STOP
    if not cw & CW_SWITCH_ON:
        return Command.SHUTDOWN
    if not cw & CW_ENABLE_OPERATION:
        return Command.DISABLE_OPERATION if state is State.OPERATION_ENABLED else Command.SWITCH_ON
    return Command.ENABLE_OPERATION


# --------------------------------------------------------------------------- transitions

#: The standard's transitions triggered by a command: (number, state, command, new state).  Pairs not
#: listed leave the state unchanged.  (READY_TO_SWITCH_ON, ENABLE_OPERATION) is the standard's
#: "switch on + enable operation" (3 + 4).  TRANSITIONS and TRANSITION_NUMBERS are derived from it.
TRANSITION_TABLE: tuple[tuple[str, State, Command, State], ...] = (
    ("2", State.SWITCH_ON_DISABLED, Command.SHUTDOWN, State.READY_TO_SWITCH_ON),
    ("3", State.READY_TO_SWITCH_ON, Command.SWITCH_ON, State.SWITCHED_ON),
    ("3+4", State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION, State.OPERATION_ENABLED),
    ("4", State.SWITCHED_ON, Command.ENABLE_OPERATION, State.OPERATION_ENABLED),
    ("5", State.OPERATION_ENABLED, Command.DISABLE_OPERATION, State.SWITCHED_ON),
    ("6", State.SWITCHED_ON, Command.SHUTDOWN, State.READY_TO_SWITCH_ON),
    ("7", State.READY_TO_SWITCH_ON, Command.QUICK_STOP, State.SWITCH_ON_DISABLED),
    ("7", State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),
    ("8", State.OPERATION_ENABLED, Command.SHUTDOWN, State.READY_TO_SWITCH_ON),
    ("9", State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),
    ("10", State.SWITCHED_ON, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),
    ("10", State.SWITCHED_ON, Command.QUICK_STOP, State.SWITCH_ON_DISABLED),
    ("11", State.OPERATION_ENABLED, Command.QUICK_STOP, State.QUICK_STOP_ACTIVE),
    ("12", State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),
    ("15", State.FAULT, Command.FAULT_RESET, State.SWITCH_ON_DISABLED),
    ("16", State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION, State.OPERATION_ENABLED),  # option code 5..8 only
)

#: (state, command) -> new state, from TRANSITION_TABLE.
TRANSITIONS: dict[tuple[State, Command], State] = {(f, c): t for _n, f, c, t in TRANSITION_TABLE}

#: Standard transition number of each entry of TRANSITIONS ("3+4" for the combined one).
TRANSITION_NUMBERS: dict[tuple[State, Command], str] = {(f, c): n for n, f, c, _t in TRANSITION_TABLE}

#: Automatic transitions (no command): number -> (from, to, event).  ``None``
#: as "from" means "any state" (13: a fault is detected).
AUTOMATIC_TRANSITIONS: dict[str, tuple[State | None, State, str]] = {
    "0": (None, State.NOT_READY_TO_SWITCH_ON, "power on / reset application"),
    "1": (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED, "drive initialised"),
    "12": (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, "quick stop completed (option code 1..4)"),
    "13": (None, State.FAULT_REACTION_ACTIVE, "fault detected"),
    "14": (State.FAULT_REACTION_ACTIVE, State.FAULT, "fault reaction completed"),
}


def apply_command(state: State, command: Command | None) -> State:
    """State after ``command`` in ``state`` (unchanged when not in TRANSITIONS)."""
    if command is None:
        return state
    return TRANSITIONS.get((state, command), state)


def quick_stop_stays_active(option_code: int) -> bool:
    """True when quick stop option code 0x605A keeps the drive in QUICK_STOP_ACTIVE.

    Option codes 5..8 stay in QUICK_STOP_ACTIVE after standstill (transition 16
    allowed); 0..4 go to SWITCH_ON_DISABLED (0 at once, 1..4 after the ramp).
    """
    return 5 <= option_code <= 8


_PATH_TO: dict[State, dict[State, Command | None]] = {
    State.OPERATION_ENABLED: {
        State.NOT_READY_TO_SWITCH_ON: None,  # wait for transition 1
        State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
        State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
        State.SWITCHED_ON: Command.ENABLE_OPERATION,
        State.OPERATION_ENABLED: None,
        State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,  # via SWITCH_ON_DISABLED; works for every 0x605A
        State.FAULT_REACTION_ACTIVE: None,  # wait for transition 14
        State.FAULT: Command.FAULT_RESET,
    },
    State.SWITCH_ON_DISABLED: {
        State.NOT_READY_TO_SWITCH_ON: None,
        State.SWITCH_ON_DISABLED: None,
        State.READY_TO_SWITCH_ON: Command.DISABLE_VOLTAGE,
        State.SWITCHED_ON: Command.DISABLE_VOLTAGE,
        State.OPERATION_ENABLED: Command.DISABLE_VOLTAGE,
        State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
        State.FAULT_REACTION_ACTIVE: None,
        State.FAULT: Command.FAULT_RESET,
    },
    State.QUICK_STOP_ACTIVE: {
        # QUICK_STOP_ACTIVE is reachable only from OPERATION_ENABLED.  From
        # READY_TO_SWITCH_ON / SWITCHED_ON the quick stop command leads to
        # SWITCH_ON_DISABLED (7, 10), which is what a stop request wants; from
        # the other states the drive produces no torque and nothing is sent.
        State.NOT_READY_TO_SWITCH_ON: None,
        State.SWITCH_ON_DISABLED: None,
        State.READY_TO_SWITCH_ON: Command.QUICK_STOP,
        State.SWITCHED_ON: Command.QUICK_STOP,
        State.OPERATION_ENABLED: Command.QUICK_STOP,
        State.QUICK_STOP_ACTIVE: None,
        State.FAULT_REACTION_ACTIVE: None,
        State.FAULT: None,
    },
}

#: Command to keep sending once a target is reached (so the drive stays there).
HOLD: dict[State, Command] = {
    State.OPERATION_ENABLED: Command.ENABLE_OPERATION,
    State.SWITCH_ON_DISABLED: Command.DISABLE_VOLTAGE,
    State.QUICK_STOP_ACTIVE: Command.QUICK_STOP,
}


def next_command(current: State, target: State) -> Command | None:
    """Next command on the path from ``current`` to ``target`` (executor side).

    Parameters
    ----------
    current : State
        State decoded from the drive's latest statusword.
    target : State
        OPERATION_ENABLED, SWITCH_ON_DISABLED or QUICK_STOP_ACTIVE.

    Returns
    -------
    Command or None
        None when nothing is to be sent: the target is reached, the drive is in
        an automatic transition (NOT_READY_TO_SWITCH_ON, FAULT_REACTION_ACTIVE),
        or (target QUICK_STOP_ACTIVE) the drive is already without torque in
        SWITCH_ON_DISABLED or FAULT.  When None, keep sending
        ``CONTROLWORD[hold_command(target)]``: in QUICK_STOP_ACTIVE with option
        code 5..8 an ENABLE_OPERATION controlword would re-enable the drive.
        For FAULT_RESET send a controlword with bit 7 clear first (rising edge).

    Raises
    ------
    ValueError
        When ``target`` is not one of the three supported targets.
    """
    try:
        path = _PATH_TO[target]
    except KeyError:
        raise ValueError(f"next_command: unsupported target state {target!r}") from None
    return path[current]


def hold_command(target: State) -> Command:
    """Command that keeps a drive in ``target`` (see :func:`next_command`)."""
    return HOLD[target]


# --------------------------------------------------------------------------- drive-side timing
# (the executor's own time limits are woodctl.bus.config.LoopTimeouts)

#: Drive: SYNC timeout as a multiple of the communication cycle period 0x1006.
SYNC_TIMEOUT_FACTOR = 1.5


def cycle_ns(cycle_s: float) -> int:
    """The cycle (s, a float from the task or a flag) as whole ns: the one conversion of master and drives.

    ``round``, never ``int``: ``int(0.000123 * 1e9)`` is 122999.
    """
    return round(cycle_s * 1e9)


def cycle_us(cycle_s: float) -> int:
    """The cycle as whole µs: the value of 0x1006 (CiA 301 communication cycle period) and of 0x60C2."""
    return round(cycle_s * 1e6)


# --------------------------------------------------------------------------- CiA 301 / PDO layout

SYNC_COB_ID = 0x80
EMCY_BASE = 0x80
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
SDO_TX_BASE = 0x580  # server -> client
SDO_RX_BASE = 0x600  # client -> server
HEARTBEAT_BASE = 0x700
NMT_COB_ID = 0x000
EXECUTOR_NODE_ID = 0x7F
EXECUTOR_HEARTBEAT_COB_ID = HEARTBEAT_BASE + EXECUTOR_NODE_ID  # 0x77F

#: heartbeat / boot-up state byte (CiA 301)
NMT_BOOTUP = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F

#: mode of operation 0x6060 / 0x6061 value for cyclic synchronous position
MODE_CSP = 8
#: mode of operation 0x6060: homing (CiA 402)
MODE_HOMING = 6
#: 0x6502 supported drive modes: bit 7 = CSP
SUPPORTED_MODE_CSP_BIT = 1 << 7

#: TPDO transmission type 1 = synchronous, every SYNC
TPDO_TRANSMISSION_TYPE = 1
#: RPDO transmission type (synchronous: acted on at the next SYNC)
RPDO_TRANSMISSION_TYPE = 1

#: object index, subindex, bit length of the mapped objects, in frame order
RPDO1_MAP = ((0x6040, 0, 16), (0x607A, 0, 32))
TPDO1_MAP = ((0x6041, 0, 16), (0x6064, 0, 32))

#: EMCY error codes (CiA 301 / CiA 402)
EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_HEARTBEAT = 0x8130  # life guard error or heartbeat error
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_SYNC = 0x8700  # sync controller (SYNC lost)
#: error register 0x1001 bits
ERR_REG_GENERIC = 1 << 0
ERR_REG_COMMUNICATION = 1 << 4
ERR_REG_PROFILE = 1 << 5

PDO_STRUCT = struct.Struct("<Hi")
PDO_LEN = PDO_STRUCT.size  # 6 bytes


def rpdo1_cob_id(node: int) -> int:
    """COB-ID of RPDO1 of ``node`` (0x200 + node)."""
    return RPDO1_BASE + node


def tpdo1_cob_id(node: int) -> int:
    """COB-ID of TPDO1 of ``node`` (0x180 + node)."""
    return TPDO1_BASE + node


def heartbeat_cob_id(node: int) -> int:
    """COB-ID of the heartbeat / boot-up of ``node`` (0x700 + node)."""
    return HEARTBEAT_BASE + node


def emcy_cob_id(node: int) -> int:
    """COB-ID of the EMCY of ``node`` (0x80 + node)."""
    return EMCY_BASE + node


def pack_rpdo(cw: int, target: int) -> bytes:
    """RPDO1 payload: controlword (u16 LE) + target position (i32 LE, counts)."""
    return PDO_STRUCT.pack(cw, target)


def unpack_rpdo(data: bytes) -> tuple[int, int]:
    """(controlword, target position in counts) from an RPDO1 payload (6 bytes)."""
    return PDO_STRUCT.unpack_from(data)


def pack_tpdo(sw: int, pos: int) -> bytes:
    """TPDO1 payload: statusword (u16 LE) + position actual value (i32 LE, counts)."""
    return PDO_STRUCT.pack(sw, pos)


def unpack_tpdo(data: bytes) -> tuple[int, int]:
    """(statusword, position actual value in counts) from a TPDO1 payload (6 bytes)."""
    return PDO_STRUCT.unpack_from(data)
