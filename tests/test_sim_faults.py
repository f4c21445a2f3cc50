"""``--inject`` specs (woodctl.sim.faults): every kind, the emcy error code, times past the plan's end.

References: CiA 301 (EMCY error-code classes, error register bits), the spec
grammar of the command-line contract.
"""

from __future__ import annotations

import pytest

from woodctl.errors import UsageError
from woodctl.sim.faults import DRIVE_KINDS, EXECUTOR_KINDS, Injection, check_times, emcy_code_problem, parse_inject, parse_injects


@pytest.mark.parametrize(
    "spec, expected",
    [
        ("heartbeat-loss:node=3:at=2.0", Injection("heartbeat-loss", 2.0, 3)),
        ("emcy:node=2:at=1.5", Injection("emcy", 1.5, 2)),
        ("emcy:node=2:at=1.5:code=0x2310", Injection("emcy", 1.5, 2, code=0x2310)),
        ("emcy:node=2:at=1.5:code=29456", Injection("emcy", 1.5, 2, code=0x7310)),
        ("stall:node=1:at=2.0", Injection("stall", 2.0, 1)),
        ("tpdo-drop:node=4:at=1.0:k=5", Injection("tpdo-drop", 1.0, 4, 5)),
        ("sync-loss:node=2:at=2.0", Injection("sync-loss", 2.0, 2)),
        ("sigint:at=2.0", Injection("sigint", 2.0)),
        ("master-stall:at=1.5:ms=40", Injection("master-stall", 1.5, ms=40.0)),
        ("master-stall:ms=250.5:at=0", Injection("master-stall", 0.0, ms=250.5)),
        ("hold:at=1", Injection("hold", 1.0)),
        ("resume:at=2.5", Injection("resume", 2.5)),
        ("override:at=1:r=0.5", Injection("override", 1.0, r=0.5)),
        ("override:at=1:r=0", Injection("override", 1.0, r=0.0)),
        ("override:at=1:r=1.2", Injection("override", 1.0, r=1.2)),
        ("  STALL:at=0:node=0x10 ", Injection("stall", 0.0, 16)),
    ],
)
def test_parse_every_kind_round_trips(spec, expected):
    inj = parse_inject(spec)
    assert inj == expected
    assert parse_inject(inj.spec()) == inj
    assert inj.on_drive == (inj.kind in DRIVE_KINDS)
    assert (inj.kind in EXECUTOR_KINDS) != inj.on_drive


def test_emcy_code_defaults_to_generic_error():
    assert parse_inject("emcy:node=1:at=1").emcy_code == 0x1000
    assert parse_inject("emcy:node=1:at=1:code=0x8611").emcy_code == 0x8611


@pytest.mark.parametrize(
    "code", [0x1000, 0x2310, 0x3210, 0x4310, 0x5530, 0x6100, 0x7121, 0x8611, 0x8700, 0x9000, 0xF000, 0xFF01]
)
def test_cia_error_codes_accepted(code):
    assert emcy_code_problem(code) is None


@pytest.mark.parametrize(
    "code, why",
    [
        (0x0000, "no error"),
        (0x1100, "not a CiA"),
        (0xA000, "not a CiA"),
        (0x2400, "not a CiA"),
        (0x8B00, "not a CiA"),
        (0x10000, "16-bit"),
    ],
)
def test_other_error_codes_refused(code, why):
    assert why in emcy_code_problem(code)


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "bogus:node=1:at=1",
        "stall:node=1",
        "stall:at=1",
        "stall:node=0:at=1",
        "stall:node=128:at=1",
        "stall:node=1:at=-1",
        "stall:node=1:at=x",
        "stall:node=1:at=nan",
        "stall:node=1:at=inf",
        "tpdo-drop:node=1:at=1:k=0",
        "sigint:node=1:at=2",
        "stall:node=1:at=1:at=2",
        "stall:node=1:at=1:foo=2",
        "stall:node=1:at",
        "stall:node=1.5:at=1",
        "emcy:node=1:at=1:code=0",
        "emcy:node=1:at=1:code=0xA000",
        "emcy:node=1:at=1:code=zz",
        "stall:node=1:at=1:code=0x1000",
        "master-stall:at=1",
        "master-stall:at=1:ms=0",
        "master-stall:at=1:ms=-5",
        "master-stall:at=1:ms=1e9",
        "master-stall:node=1:at=1:ms=5",
        "override:at=1",
        "override:at=1:r=1.3",
        "override:at=1:r=-0.1",
        "override:at=1:r=nan",
        "hold:node=2:at=1",
        "resume",
    ],
)
def test_bad_specs_one_line_exit_2(spec):
    with pytest.raises(UsageError) as info:
        parse_inject(spec)
    msg = str(info.value)
    assert "--inject" in msg and repr(spec) in msg and "\n" not in msg
    assert info.value.exit_code == 2


def test_parse_injects_list_and_commas():
    assert [i.kind for i in parse_injects("stall:node=1:at=1,hold:at=2")] == ["stall", "hold"]
    assert [i.kind for i in parse_injects(["sigint:at=1"])] == ["sigint"]
    assert parse_injects(None) == []


def test_check_times_refuses_at_after_the_plans_end():
    injections = parse_injects(["emcy:node=2:at=7.5", "hold:at=1"])
    check_times(injections, 7.5)  # at the end: accepted
    with pytest.raises(UsageError) as info:
        check_times(parse_injects(["hold:at=1", "emcy:node=2:at=1000"]), 7.5)
    msg = str(info.value)
    assert info.value.exit_code == 2 and "\n" not in msg
    assert "--inject" in msg and "'emcy:node=2:at=1000'" in msg and "7.5 s" in msg
