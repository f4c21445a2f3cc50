"""The woodctl command: exit codes and one-line errors (docs/design.md, section 4.4)."""

import json
import subprocess
import sys

import pytest

from woodctl.cli import main

PAPER = "examples/paper.toml"


def run(*args, cwd=None):
    r = subprocess.run([sys.executable, "-m", "woodctl.cli", *args], capture_output=True, text=True, cwd=cwd)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture
def root():
    import pathlib

    return pathlib.Path(__file__).resolve().parents[1]


def test_plan_goldspso_sync_writes_plan(tmp_path, root):
    out = tmp_path / "p.json"
    assert main(["plan", str(root / PAPER), "--method", "goldspso", "--mode", "sync", "--seed", "1",
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["format"] == "woodctl.plan/1" and d["method"] == "goldspso" and d["mode"] == "sync"
    assert d["feasible"] is True and d["total_time"] <= 7.483
    assert d["breaks"] == d["waypoint_times"] and len(d["coefficients"]) == 4
    assert main(["verify", str(out)]) == 0


def test_per_joint_table_and_plan(tmp_path, root, capsys):
    out = tmp_path / "pj.json"
    assert main(["plan", str(root / PAPER), "--mode", "per-joint", "--seed", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "combined (max per segment)" in text and "joint 4" in text
    d = json.loads(out.read_text())
    assert len(d["per_joint"]) == 4 and d["feasible"]


def test_fixed_and_verify_exit_codes(tmp_path, root):
    ok = tmp_path / "ok.json"
    assert main(["plan", str(root / PAPER), "--method", "fixed", "--times", "5,5,5", "--out", str(ok)]) == 0
    assert json.loads(ok.read_text())["total_time"] == 15.0
    bad = tmp_path / "bad.json"
    assert main(["plan", str(root / PAPER), "--method", "fixed", "--times", "2.1107,2.9540,2.0025",
                 "--out", str(bad)]) == 1
    code, out, err = run("verify", str(bad), cwd=root)
    assert code == 1
    assert "joint 1 (X) acceleration" in err and len(err.strip().splitlines()) == 1


def test_verify_catches_hand_edited_plan(tmp_path, root):
    f = tmp_path / "p.json"
    assert main(["plan", str(root / PAPER), "--method", "fixed", "--times", "5,5,5", "--out", str(f)]) == 0
    d = json.loads(f.read_text())
    d["coefficients"][2][1][3] *= 40.0   # joint 3, quintic, cubic term
    d["feasible"] = True                  # lying flags are ignored
    f.write_text(json.dumps(d))
    assert main(["verify", str(f)]) == 1


@pytest.mark.parametrize("args,code,needle", [
    (["plan", "missing.toml"], 2, "missing.toml"),
    (["plan", PAPER, "--method", "nope"], 2, "--method"),
    (["plan", PAPER, "--mode", "both"], 2, "--mode"),
    (["plan", PAPER, "--method", "fixed", "--times", "1,x,2"], 2, "--times"),
    (["plan", PAPER, "--method", "fixed", "--times", "1,2"], 2, "--times"),
    (["plan", PAPER, "--method", "fixed"], 2, "--times"),
    (["plan", PAPER, "--seed", "abc"], 2, "--seed"),
    (["plan", PAPER, "--particles", "0"], 2, "--particles"),
    (["verify", "missing.json"], 2, "missing.json"),
    (["frobnicate"], 2, "frobnicate"),
])
def test_bad_input_one_line_no_traceback(args, code, needle, root):
    c, out, err = run(*args, cwd=root)
    assert c == code
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert needle in err


def test_bad_task_field_one_line(tmp_path, root):
    src = (root / PAPER).read_text().replace("v_max = 0.6", "v_max = -0.6", 1)
    f = tmp_path / "t.toml"
    f.write_text(src)
    c, out, err = run("plan", str(f), cwd=root)
    assert c == 2 and "robot.joints[0].v_max" in err and "-0.6" in err and len(err.strip().splitlines()) == 1


def test_malformed_plan_file(tmp_path, root):
    f = tmp_path / "p.json"
    f.write_text("{not json")
    c, out, err = run("verify", str(f), cwd=root)
    assert c == 2 and "malformed JSON" in err
    f.write_text(json.dumps({"format": "other"}))
    c, out, err = run("verify", str(f), cwd=root)
    assert c == 2 and "format" in err


def test_infeasible_task_exit_3(tmp_path, root):
    src = (root / PAPER).read_text().replace("segment_time_bounds = [1.0, 5.0]", "segment_time_bounds = [0.5, 1.2]")
    f = tmp_path / "t.toml"
    f.write_text(src)
    c, out, err = run("plan", str(f), "--iterations", "30", cwd=root)
    assert c == 3 and "joint" in err and len(err.strip().splitlines()) == 1


def test_plot_writes_png(tmp_path, root):
    f = tmp_path / "p.json"
    assert main(["plan", str(root / PAPER), "--method", "fixed", "--times", "5,5,5", "--out", str(f)]) == 0
    for extra, name in (([], "joints.png"), (["--cartesian"], "path.png")):
        out = tmp_path / name
        assert main(["plot", str(f), "--out", str(out), *extra]) == 0
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    c, _, err = run("plot", str(f), "--out", str(tmp_path / "x.gif"), cwd=root)
    assert c == 2 and "--out" in err
