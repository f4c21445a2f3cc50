"""CiA 402 state machine (woodctl.cia402.profile) against the standard's tables.

The references below are written out from CiA 402 / IEC 61800-7-201 (device
control: statusword state coding, controlword command coding, state
transitions 0..16), not derived from the module under test.
"""

from __future__ import annotations

import itertools
import random

import pytest

from woodctl.cia402 import profile as c4
from woodctl.cia402.profile import Command as C
from woodctl.cia402.profile import State as S

# --------------------------------------------------------------------------- references

#: statusword bits 6..0 as in the standard's table ("x" = don't care), bit 6
#: leftmost: e.g. READY_TO_SWITCH_ON is "xxxx xxxx x01x 0001".  Bits 7..15 are
#: never part of the state.
STATUSWORD_PATTERN = {
    S.NOT_READY_TO_SWITCH_ON: "0xx0000",
    S.SWITCH_ON_DISABLED: "1xx0000",
    S.READY_TO_SWITCH_ON: "01x0001",
    S.SWITCHED_ON: "01x0011",
    S.OPERATION_ENABLED: "01x0111",
    S.QUICK_STOP_ACTIVE: "00x0111",
    S.FAULT_REACTION_ACTIVE: "0xx1111",
    S.FAULT: "0xx1000",
}

#: controlword bits 7, 3, 2, 1, 0 per command (standard table; "x" = don't care)
CONTROLWORD_PATTERN = {
    C.SHUTDOWN: "0x110",
    C.SWITCH_ON: "00111",
    C.ENABLE_OPERATION: "01111",
    C.DISABLE_VOLTAGE: "0xx0x",
    C.QUICK_STOP: "0x01x",
}

#: the controlword a master sends for each command (bits 4..15 zero)
CONTROLWORD_VALUE = {
    C.SHUTDOWN: 0x0006, C.SWITCH_ON: 0x0007, C.ENABLE_OPERATION: 0x000F, C.DISABLE_VOLTAGE: 0x0000,
    C.QUICK_STOP: 0x0002, C.DISABLE_OPERATION: 0x0007, C.FAULT_RESET: 0x0080,
}

#: transitions triggered by commands, from the standard's transition table
#: (number, from, command, to).  3+4: "switch on + enable operation" (0x0F) in
#: READY_TO_SWITCH_ON.  Every (state, command) pair not listed keeps the state.
STANDARD_TRANSITIONS = [
    ("2", S.SWITCH_ON_DISABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    ("3", S.READY_TO_SWITCH_ON, C.SWITCH_ON, S.SWITCHED_ON),
    ("3+4", S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
    ("4", S.SWITCHED_ON, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
    ("5", S.OPERATION_ENABLED, C.DISABLE_OPERATION, S.SWITCHED_ON),
    ("6", S.SWITCHED_ON, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    ("7", S.READY_TO_SWITCH_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    ("7", S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    ("8", S.OPERATION_ENABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    ("9", S.OPERATION_ENABLED, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    ("10", S.SWITCHED_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    ("10", S.SWITCHED_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    ("11", S.OPERATION_ENABLED, C.QUICK_STOP, S.QUICK_STOP_ACTIVE),
    ("12", S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    ("15", S.FAULT, C.FAULT_RESET, S.SWITCH_ON_DISABLED),
    ("16", S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
]
STANDARD_AUTOMATIC = {"0", "1", "12", "13", "14"}


def _matches(value: int, pattern: str, bits: list[int]) -> bool:
    return all(ch == "x" or ((value >> b) & 1) == int(ch) for ch, b in zip(pattern, bits))


SW_BITS = [6, 5, 4, 3, 2, 1, 0]
CW_BITS = [7, 3, 2, 1, 0]


# --------------------------------------------------------------------------- statusword

@pytest.mark.parametrize("state", list(S))
def test_decode_statusword_every_state_with_dont_care_bits(state):
    pattern = STATUSWORD_PATTERN[state]
    free = [b for ch, b in zip(pattern, SW_BITS) if ch == "x"] + list(range(7, 16))
    base = sum(1 << b for ch, b in zip(pattern, SW_BITS) if ch == "1")
    low_free = [b for b in free if b < 7]
    rng = random.Random(402)
    for combo in itertools.product((0, 1), repeat=len(low_free)):
        low = sum(bit << b for bit, b in zip(combo, low_free))
        for high in (0, 0xFF80, rng.randrange(0, 0x200) << 7, rng.randrange(0, 0x200) << 7):
            sw = base | low | high
            assert c4.decode_statusword(sw) is state, hex(sw)


def test_statusword_patterns_cover_exactly_the_valid_words():
    for low in range(0x80):
        matching = [s for s, p in STATUSWORD_PATTERN.items() if _matches(low, p, SW_BITS)]
        assert len(matching) <= 1
        if matching:
            assert c4.decode_statusword(low) is matching[0]
        else:
            with pytest.raises(ValueError):
                c4.decode_statusword(low)


@pytest.mark.parametrize("state", list(S))
def test_encode_statusword_round_trip_and_keeps_extra_bits(state):
    rng = random.Random(7)
    for _ in range(50):
        extra = rng.randrange(0, 0x10000)
        sw = c4.encode_statusword(state, extra)
        assert c4.decode_statusword(sw) is state
        assert _matches(sw, STATUSWORD_PATTERN[state], SW_BITS)
        assert sw >> 7 == extra >> 7            # bits 7..15 passed through
        assert 0 <= sw <= 0xFFFF


# --------------------------------------------------------------------------- controlword

def test_controlword_values_are_the_standards():
    assert c4.CONTROLWORD == CONTROLWORD_VALUE


@pytest.mark.parametrize("cw", range(0x100))
def test_controlword_decoding_every_low_byte(cw):
    high = 0x1200                                   # bits 8..15 never change the command
    for prev in (None, 0x0000, 0x0080):
        rising = bool(cw & 0x80) and not ((prev or 0) & 0x80)
        got = c4.controlword_command(cw | high, prev)
        if rising:
            assert got is C.FAULT_RESET
            continue
        lower = cw & 0x7F                           # bit 7 held (no edge) is ignored
        expected = [c for c, p in CONTROLWORD_PATTERN.items() if _matches(lower, "0" + p[1:], CW_BITS)]
        assert len(expected) == 1, (hex(cw), expected)   # the standard's coding is a partition
        assert got is expected[0]


def test_switch_on_and_disable_operation_share_bits_told_apart_by_state():
    for state in S:
        got = c4.controlword_command(0x0007, 0x000F, state)
        assert got is (C.DISABLE_OPERATION if state is S.OPERATION_ENABLED else C.SWITCH_ON)


def test_every_command_value_decodes_to_itself():
    for cmd, value in CONTROLWORD_VALUE.items():
        state = S.OPERATION_ENABLED if cmd is C.DISABLE_OPERATION else S.SWITCHED_ON
        assert c4.controlword_command(value, 0x0000, state) is cmd


# --------------------------------------------------------------------------- transitions

@pytest.mark.parametrize("state", list(S))
@pytest.mark.parametrize("cmd", list(C))
def test_every_state_command_pair_against_the_standard(state, cmd):
    expected = {(f, c): t for _, f, c, t in STANDARD_TRANSITIONS}.get((state, cmd), state)
    assert c4.apply_command(state, cmd) is expected


def test_transition_table_is_exactly_the_standards():
    assert c4.TRANSITIONS == {(f, c): t for _, f, c, t in STANDARD_TRANSITIONS}
    assert c4.TRANSITION_NUMBERS == {(f, c): n for n, f, c, _ in STANDARD_TRANSITIONS}
    numbers = {n for n, *_ in STANDARD_TRANSITIONS} | STANDARD_AUTOMATIC
    assert numbers == {str(i) for i in range(17)} | {"3+4"}
    assert set(c4.AUTOMATIC_TRANSITIONS) == STANDARD_AUTOMATIC
    assert c4.AUTOMATIC_TRANSITIONS["1"][:2] == (S.NOT_READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED)
    assert c4.AUTOMATIC_TRANSITIONS["14"][:2] == (S.FAULT_REACTION_ACTIVE, S.FAULT)
    assert c4.AUTOMATIC_TRANSITIONS["13"][1] is S.FAULT_REACTION_ACTIVE


def test_apply_none_keeps_state():
    for state in S:
        assert c4.apply_command(state, None) is state


def test_quick_stop_option_codes():
    assert [c4.quick_stop_stays_active(o) for o in range(9)] == [False] * 5 + [True] * 4


# --------------------------------------------------------------------------- executor path

AUTO = {S.NOT_READY_TO_SWITCH_ON: S.SWITCH_ON_DISABLED, S.FAULT_REACTION_ACTIVE: S.FAULT}


def _walk(start: S, target: S, steps: int = 8) -> tuple[S, list[C]]:
    state, sent = start, []
    for _ in range(steps):
        cmd = c4.next_command(state, target)
        if cmd is None:
            if state in AUTO:
                state = AUTO[state]              # the drive's automatic transition
                continue
            return state, sent
        sent.append(cmd)
        state = c4.apply_command(state, cmd)
    raise AssertionError(f"no end from {start} to {target}: {sent}")


@pytest.mark.parametrize("start", list(S))
def test_next_command_reaches_operation_enabled(start):
    end, sent = _walk(start, S.OPERATION_ENABLED)
    assert end is S.OPERATION_ENABLED
    assert len(sent) <= 4


@pytest.mark.parametrize("start", list(S))
def test_next_command_reaches_switch_on_disabled(start):
    end, sent = _walk(start, S.SWITCH_ON_DISABLED)
    assert end is S.SWITCH_ON_DISABLED
    assert len(sent) <= 1


@pytest.mark.parametrize("start", list(S))
def test_next_command_quick_stop_ends_in_a_stop_state(start):
    end, sent = _walk(start, S.QUICK_STOP_ACTIVE)
    if start is S.OPERATION_ENABLED:
        assert end is S.QUICK_STOP_ACTIVE and sent == [C.QUICK_STOP]
    else:
        # QUICK_STOP_ACTIVE is entered only from OPERATION_ENABLED (transition 11)
        assert end in (S.QUICK_STOP_ACTIVE, S.SWITCH_ON_DISABLED, S.FAULT)
    assert all(c in (C.QUICK_STOP,) for c in sent)


def test_hold_commands_keep_the_target():
    for target in (S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED, S.QUICK_STOP_ACTIVE):
        assert c4.apply_command(target, c4.hold_command(target)) is target
        assert c4.next_command(target, target) is None


def test_next_command_rejects_other_targets():
    with pytest.raises(ValueError):
        c4.next_command(S.SWITCHED_ON, S.SWITCHED_ON)


# --------------------------------------------------------------------------- PDO layout

def test_cob_ids_and_constants():
    assert c4.SYNC_COB_ID == 0x80
    assert (c4.rpdo1_cob_id(3), c4.tpdo1_cob_id(3), c4.heartbeat_cob_id(3), c4.emcy_cob_id(3)) == \
        (0x203, 0x183, 0x703, 0x83)
    assert c4.EXECUTOR_NODE_ID == 0x7F and c4.EXECUTOR_HEARTBEAT_COB_ID == 0x77F
    assert c4.RPDO1_MAP == ((0x6040, 0, 16), (0x607A, 0, 32))
    assert c4.TPDO1_MAP == ((0x6041, 0, 16), (0x6064, 0, 32))
    assert (c4.EMCY_FOLLOWING_ERROR, c4.EMCY_HEARTBEAT, c4.EMCY_GENERIC) == (0x8611, 0x8130, 0x1000)
    assert c4.MODE_CSP == 8 and c4.SUPPORTED_MODE_CSP_BIT == 0x80


def test_pack_unpack_little_endian():
    assert c4.pack_rpdo(0x000F, -2) == bytes([0x0F, 0x00, 0xFE, 0xFF, 0xFF, 0xFF])
    assert c4.pack_rpdo(0x0006, 0x12345678) == bytes([0x06, 0x00, 0x78, 0x56, 0x34, 0x12])
    assert c4.unpack_tpdo(bytes([0x37, 0x12, 0x00, 0x00, 0x00, 0x80])) == (0x1237, -2 ** 31)
    assert c4.unpack_rpdo(c4.pack_rpdo(0x80, 123456)) == (0x80, 123456)
    assert c4.unpack_tpdo(c4.pack_tpdo(0x0627, -5)) == (0x0627, -5)
    assert c4.PDO_LEN == 6
