"""``[can.homing]`` (woodctl.task.homing), the homing objects in counts, the drive limits, the dry runs."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from woodctl.bus.drive import drivelimits
from woodctl.bus.config import AxisConfig
from woodctl.bus.drive.homing import HomingObjects, homing_objects, homing_steps
from woodctl.cli import main
from woodctl.errors import TaskError
from woodctl.task import load_task
from woodctl.task.homing import JointHoming

ROOT = Path(__file__).resolve().parents[1]
SHORT = (ROOT / "hil" / "data" / "short.toml").read_text()
HOMING = """
[can.homing]
order = [["Z"], ["X", "A"]]
[can.homing.X]
method = 19
speed_switch = 0.2
speed_zero = 0.05
acceleration = 1.0
offset = 0.8
timeout_s = 20
[can.homing.Z]
method = 1
speed_switch = 0.1
speed_zero = 0.01
acceleration = 0.5
[can.homing.A]
method = 35
offset = 3.0
[can.homing.B]
absolute = true
"""


def _task(tmp_path: Path, extra: str = HOMING):
    p = tmp_path / "t.toml"
    p.write_text(SHORT + extra)
    return load_task(p), p


def test_homing_table_parses_per_joint_and_order(tmp_path):
    task, _ = _task(tmp_path)
    h = task.can.homing
    assert h is not None
    x, z, a, b = h.joints
    assert (x.method, x.speed_switch, x.speed_zero, x.acceleration) == (19, 0.2, 0.05, 1.0)
    assert (x.offset, x.timeout_s) == (0.8, 20)
    assert z.method == 1 and z.offset == 0.0 and z.timeout_s == 60.0
    assert a.method == 35 and a.offset == 3.0 and a.needs_homing
    assert b.absolute and not b.needs_homing
    assert h.order == ((1,), (0, 2))


def test_without_order_every_joint_that_needs_homing_homes_together(tmp_path):
    task, _ = _task(tmp_path, HOMING.replace('order = [["Z"], ["X", "A"]]\n', ""))
    assert task.can.homing.order == ((0, 1, 2),)


def test_without_homing_table_no_joint_needs_homing(tmp_path):
    task, _ = _task(tmp_path, "")
    assert task.can.homing is None


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("method = 19", "method = 7", "can.homing.X.method"),
        ("method = 19", 'method = "19"', "can.homing.X.method"),
        ("speed_switch = 0.2", "speed_switch = -0.2", "can.homing.X.speed_switch"),
        ("timeout_s = 20", "timeout_s = 0", "can.homing.X.timeout_s"),
        ("[can.homing.B]\nabsolute = true", "", "can.homing.B"),
        ("[can.homing.B]\nabsolute = true", "[can.homing.B]\nabsolute = true\nmethod = 35", "can.homing.B.method"),
        ("[can.homing.B]\nabsolute = true", "[can.homing.B]\nabsolute = 1", "can.homing.B.absolute"),
        ('order = [["Z"], ["X", "A"]]', 'order = [["Z"], ["X"]]', "can.homing.order"),
        ('order = [["Z"], ["X", "A"]]', 'order = [["Z"], ["X", "A", "Z"]]', "can.homing.order"),
        ('order = [["Z"], ["X", "A"]]', 'order = [["Z"], ["X", "A", "B"]]', "can.homing.order"),
        ('order = [["Z"], ["X", "A"]]', 'order = [["Q"], ["X", "A", "Z"]]', "can.homing.order"),
        ("[can.homing.X]", "[can.homing.Y]\n[can.homing.X]", "can.homing.Y"),
        ("offset = 0.8", "offset = 0.8\nspeed = 1", "can.homing.X.speed"),
    ],
)
def test_bad_homing_input_is_one_line_naming_the_field(tmp_path, old, new, field):
    assert old in HOMING
    with pytest.raises(TaskError) as info:
        _task(tmp_path, HOMING.replace(old, new))
    msg = str(info.value)
    assert f": {field}" in msg and "\n" not in msg, msg


def test_homing_objects_in_counts_and_their_sdo_bytes():
    h = homing_objects(JointHoming(False, 19, 0.2, 0.05, 1.0, -0.25, 5.0), 1e6)
    assert h == HomingObjects(19, 200_000, 50_000, 1_000_000, -250_000, 5.0)
    steps = {(i, s): d for _t, i, s, d in homing_steps(h)}
    assert steps[(0x6098, 0)] == struct.pack("<b", 19)
    assert steps[(0x6099, 1)] == (200_000).to_bytes(4, "little")
    assert steps[(0x6099, 2)] == (50_000).to_bytes(4, "little")
    assert steps[(0x609A, 0)] == (1_000_000).to_bytes(4, "little")
    assert steps[(0x607C, 0)] == (-250_000).to_bytes(4, "little", signed=True)
    assert steps[(0x6060, 0)] == b"\x06"
    assert [i for _t, i, _s, _d in homing_steps(h)][-1] == 0x6060  # the mode last, after the objects
    with pytest.raises(TaskError, match=r"can\.homing\.offset"):
        homing_objects(JointHoming(False, 35, offset=3000.0), 1e6)


def test_drive_limit_steps_from_the_range_v_max_and_a_max():
    ax = AxisConfig(1, "X", 1e6, 0.6, 0.8, 0.01, 0.001, range=(0.0000005, 1.0000005))
    steps = {(i, s): d for _t, i, s, d in drivelimits.limit_steps(ax, ax.range)}
    # the range rounded outward, so a plan on the range end is never clamped
    assert struct.unpack("<i", steps[(0x607D, 1)])[0] == 0 and struct.unpack("<i", steps[(0x607D, 2)])[0] == 1_000_001
    assert struct.unpack("<I", steps[(0x607F, 0)])[0] == 600_000
    assert struct.unpack("<I", steps[(0x60C5, 0)])[0] == 800_000 == struct.unpack("<I", steps[(0x60C6, 0)])[0]
    from woodctl.bus.drive.bringup import executor_od

    od_steps = drivelimits.limit_steps(ax, None, od=executor_od(1))
    assert [i for _t, i, _s, _d in od_steps] == [0x607F]  # no range: no 0x607D; the OD lacks 0x60C5/0x60C6


def test_the_range_bypass_drops_only_range_violations(monkeypatch):
    from types import SimpleNamespace

    from woodctl.errors import LimitExcess

    excess = (LimitExcess(0, "X", "range_max", 1.2, 1.0, "m"), LimitExcess(0, "X", "v_max", 0.7, 0.6, "m"))
    rep = SimpleNamespace(excess=excess, violations=[e.describe() for e in excess])
    monkeypatch.delenv(drivelimits.BYPASS_ENV, raising=False)
    assert len(drivelimits.blocking_violations(rep)) == 2
    monkeypatch.setenv(drivelimits.BYPASS_ENV, "1")
    assert drivelimits.blocking_violations(rep) == [rep.violations[1]]


def test_home_dry_run_lists_limits_homing_objects_and_the_groups(tmp_path, capsys):
    _, path = _task(tmp_path)
    assert main(["home", str(path), "--interface", "virtual", "--channel", "x", "--dry-run"]) == 0
    out = capsys.readouterr().out
    for text in ("write 0x607D:1 software position limit min = 0 counts (00000000) (node 1)",
                 "write 0x607D:1 software position limit min = -524288 counts (0000f8ff) (node 3)",
                 "write 0x607D:2 software position limit max = 1000000 counts (40420f00) (node 1)",
                 "write 0x607D:2 software position limit max = 1500000 counts (60e31600) (node 2)",
                 "write 0x607F:0 max profile velocity = 600000 counts/s (c0270900) (node 1)",
                 "write 0x6098:0 homing method = 19", "write 0x6099:1 homing speed, switch search = 200000",
                 "write 0x607C:0 home offset = 800000 counts", "write 0x6060:0 mode of operation = 6",
                 "joint B (node 4): absolute = true", "controlword bit 4 to Z; then X, A"):
        assert text in out, text


def test_home_without_homing_table_is_exit_2_naming_the_file(tmp_path, capsys):
    _, path = _task(tmp_path, "")
    assert main(["home", str(path), "--interface", "virtual", "--channel", "x"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "[can.homing]" in err and len(err.strip().splitlines()) == 1


def _plan(tmp_path: Path) -> Path:
    from woodctl.planner import plan_from_times

    p = plan_from_times(load_task(ROOT / "hil" / "data" / "short.toml"), (0.69, 0.9, 0.78))
    path = tmp_path / "plan.json"
    p.to_json(path)
    return path


def test_stream_dry_run_with_home_lists_the_homing(tmp_path, capsys):
    _, task = _task(tmp_path)
    plan = _plan(tmp_path)
    args = ["stream", str(plan), "--task", str(task), "--interface", "virtual", "--channel", "x", "--dry-run"]
    assert main([*args, "--home"]) == 0
    out = capsys.readouterr().out
    assert "write 0x6098:0 homing method = 1 (" in out and "controlword bit 4 to Z; then X, A" in out
    assert main(args) == 0
    assert "0x6098" not in capsys.readouterr().out


def test_stream_home_without_homing_table_is_exit_2_naming_the_flag(tmp_path, capsys):
    _, task = _task(tmp_path, "")
    plan = _plan(tmp_path)
    code = main(["stream", str(plan), "--task", str(task), "--interface", "virtual", "--channel", "x", "--home",
                 "--bitrate", "0"])
    err = capsys.readouterr().err
    assert code == 2 and "--home" in err and len(err.strip().splitlines()) == 1, err


def test_woodctl_home_brings_the_drives_up_with_the_tasks_real_drive_keys():
    """Homing brings the drives up as a job does: the [can] keys for real drives (mode-display timeout,
    quick-stop preference, identity, heartbeat node, fault reset) reach its bring-up too (they once did not:
    `woodctl home` waited 0.5 s for 0x6061 whatever the task said)."""
    from woodctl.bus.drive.homing_run import prepare_homing
    from woodctl.bus.executor import options_from_task, prepare
    from woodctl.planner import plan_from_times

    task = load_task(None)
    o = options_from_task(task, interface="virtual", channel="x", bitrate=0, mode_timeout_s=2.5,
                          quick_stop_options=(2, 1), identity=(0x1234, None, 7), heartbeat_node=0x70,
                          fault_reset=True)
    homing = prepare_homing(o).settings
    assert len(homing) == task.n_joints
    for s in homing:
        assert (s.mode_timeout_s, s.qs_options, s.identity, s.heartbeat_node, s.fault_reset) == \
            (2.5, (2, 1), (0x1234, None, 7), 0x70, True), s
    job = prepare(plan_from_times(task, (20.0, 20.0, 20.0)), o).settings
    assert homing == job
