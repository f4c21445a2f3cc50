"""A corpus of bad inputs for the planning commands (plan, verify, plot, bench; task and plan files).

Every case runs the command line in-process (``woodctl.cli.main``) with warnings turned into errors
and asserts the contract of docs/design.md, section 4.4: the exit code, one line on stderr naming
the file, field or flag (and the value where there is one), no traceback, no warning, and no file
left in the output folder.  Cases are kept from the project's earlier tests and the reports of
bad inputs, plus the bounds of docs/inputs.md.
"""

from __future__ import annotations

import copy
import json
import math
import pathlib
import tomllib
import warnings

import numpy as np
import pytest

from woodctl.cli import main
from woodctl.task import DEFAULT_TASK

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "examples" / "paper.toml")
BASE = tomllib.loads(DEFAULT_TASK.read_text())


# --------------------------------------------------------------------------- a small TOML writer
def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml(d: dict) -> str:
    out = []
    for k, v in d.items():
        if not isinstance(v, dict):
            out.append(f"{k} = {_value(v)}")
    for name, tbl in d.items():
        if not isinstance(tbl, dict):
            continue
        out.append(f"[{name}]")
        for k, v in tbl.items():
            if not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
                out.append(f"{k} = {_value(v)}")
        for k, v in tbl.items():
            if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for row in v:
                    out.append(f"[[{name}.{k}]]")
                    out += [f"{kk} = {_value(vv)}" for kk, vv in row.items()]
    return "\n".join(out) + "\n"


def variant(path, value=None, delete=False):
    d = copy.deepcopy(BASE)
    node = d
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


# --------------------------------------------------------------------------- the cases
# Each case: (id, kind, payload, args, exit code, needles).  kind "task": payload is a task dict (written to
# t.toml); "task-text": payload is the file's text; "plan": payload edits a valid plan file (p.json);
# "plan-text": the plan file's text; "none": only args.  In args, TASK / PLAN / OUT stand for the files.
CASES: list[tuple] = []


def case(cid, kind, payload, args, code, *needles):
    CASES.append((cid, kind, payload, args, code, needles))


PLAN_ARGS = ["plan", "TASK", "--out", "OUT/p.json"]

# -- task file, whole-file problems
case("missing-file", "none", None, ["plan", "OUT/nope.toml"], 2, "nope.toml", "file not found")
case("directory", "none", None, ["plan", "OUT"], 2, "is a directory")
case("dev-zero", "none", None, ["plan", "/dev/zero", "--out", "OUT/p.json"], 2, "/dev/zero", "4 MiB")
case("too-big", "task-text", "# " + "x" * (5 << 20) + "\n", PLAN_ARGS, 2, "t.toml", "4 MiB")
case("not-utf8", "task-text", b"\xff\xfe[robot]\n", PLAN_ARGS, 2, "t.toml", "UTF-8")
case("empty-file", "task-text", "", PLAN_ARGS, 2, "t.toml", "robot")
for i, bad in enumerate(["[robot\nname = ", "[robot]\nname = \"x", "a = = 1", "[[robot.joints]]\nname = 1 2",
                         "[robot]\n[robot]\n"]):
    case(f"malformed-toml-{i}", "task-text", bad, PLAN_ARGS, 2, "t.toml", "malformed TOML")
case("deep-arrays", "task-text", "x = " + "[" * 4000 + "]" * 4000 + "\n", PLAN_ARGS, 2, "t.toml", "4000 deep")
case("deep-inline-tables", "task-text", "x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n", PLAN_ARGS, 2,
     "t.toml", "3000 deep")
case("deep-in-strings-is-fine-but-bad-key", "task-text", 'x = "' + "[" * 5000 + '"\n', PLAN_ARGS, 2,
     "t.toml", "x", "unknown field")
case("unknown-table", "task", {**BASE, "extra": {"a": 1}}, PLAN_ARGS, 2, "extra", "unknown field")
case("no-robot", "task", variant(("robot",), delete=True), PLAN_ARGS, 2, "robot")
case("no-task", "task", variant(("task",), delete=True), PLAN_ARGS, 2, "task")

# -- robot and joints
for field, values in {
    "name": [5, [1]],
    "type": ["linear", 1, ""],
    "theta": ["x", math.nan, math.inf, True, [1.0]],
    "d": ["x", math.nan, -math.inf],
    "alpha": ["x", math.inf],
    "a": [math.nan, "x"],
    "range": [[1.0, 0.0], [0.0], "x", [0.0, math.nan], [0.0, math.inf], [True, 1.0], [0.5, 0.5]],
    "v_max": [0.0, -1.0, math.nan, math.inf, "fast", True],
    "a_max": [0.0, -0.8, math.nan, "x"],
    "j_max": [0.0, -1.0, "x", math.nan],
    "speed": [1.0],
}.items():
    for k, v in enumerate(values):
        j = k % 4
        expect = [f"robot.joints[{j}].{field}"]
        case(f"joint-{field}-{k}", "task", variant(("robot", "joints", j, field), v), PLAN_ARGS, 2, *expect)
for field in ("type", "range", "v_max", "a_max"):
    case(f"joint-missing-{field}", "task", variant(("robot", "joints", 1, field), delete=True), PLAN_ARGS, 2,
         f"robot.joints[1].{field}", "missing")
case("joints-empty", "task", variant(("robot", "joints"), []), PLAN_ARGS, 2, "robot.joints")
case("joints-missing", "task", variant(("robot", "joints"), delete=True), PLAN_ARGS, 2, "robot.joints")
case("joints-not-tables", "task", variant(("robot", "joints"), [1, 2]), PLAN_ARGS, 2, "robot.joints[0]")
for k, v in enumerate(["x", math.nan, math.inf]):
    case(f"tool-offset-{k}", "task", variant(("robot", "tool_offset"), v), PLAN_ARGS, 2, "robot.tool_offset")
    case(f"base-offset-{k}", "task", variant(("robot", "base_offset"), v), PLAN_ARGS, 2, "robot.base_offset")
case("robot-unknown", "task", variant(("robot", "colour"), "red"), PLAN_ARGS, 2, "robot.colour")

# -- task table
WP = BASE["task"]["waypoints"]
for k, (v, fld) in enumerate([
        ("x", "task.waypoints"), ([], "task.waypoints"), ([[0.8, 1.2, 3.141]] * 4, "task.waypoints"),
        ([[0.8, 1.2, 3.141, 0.0], [0.5, 0.5]], "task.waypoints"), ([[0.8, 1.2, 3.141, "x"]] * 4, "task.waypoints[0][3]"),
        ([[0.8, 1.2, 3.141, math.nan]] * 4, "task.waypoints[0][3]"), ([[0.8, 1.2, 3.141, math.inf]] * 4, "task.waypoints[0][3]"),
        ([[1.5, 1.2, 3.141, 0.0]] + WP[1:], "task.waypoints[0][0]"), ([[0.8, 1.2, 3.2, 0.0]] + WP[1:], "task.waypoints[0][2]"),
        ([[0.8, 1.2, 3.141, 0.0]], "task.waypoints"), ([[0.8, 1.2, 3.141, True]] * 4, "task.waypoints[0][3]"),
        ([1.0, 2.0], "task.waypoints")]):
    case(f"waypoints-{k}", "task", variant(("task", "waypoints"), v), PLAN_ARGS, 2, fld)
case("waypoints-missing", "task", variant(("task", "waypoints"), delete=True), PLAN_ARGS, 2, "task.waypoints")
case("both-waypoint-kinds", "task", variant(("task", "waypoints_pose"), [np.eye(4).tolist()]), PLAN_ARGS, 2,
     "task.waypoints_pose")
for k, v in enumerate([[5.0, 1.0], [0.0, 1.0], [1.0], "x", [1.0, math.nan], [1.0, math.inf], [2.0, 2.0],
                       [-1.0, 5.0], [True, 5.0]]):
    case(f"bounds-{k}", "task", variant(("task", "segment_time_bounds"), v), PLAN_ARGS, 2, "task.segment_time_bounds")
case("task-unknown", "task", variant(("task", "speed"), 1), PLAN_ARGS, 2, "task.speed")


def _pose_task(poses):
    d = variant(("task", "waypoints"), delete=True)
    d["task"]["waypoints_pose"] = poses
    return d


case("pose-not-list", "task", _pose_task("x"), PLAN_ARGS, 2, "task.waypoints_pose")
case("pose-3x3", "task", _pose_task([np.eye(3).tolist()] * 4), PLAN_ARGS, 2, "task.waypoints_pose[0]")
case("pose-nan", "task", _pose_task([[[math.nan] * 4] * 4] * 4), PLAN_ARGS, 2, "task.waypoints_pose[0]")
case("pose-unreachable", "task", _pose_task([np.eye(4).tolist()] * 4), PLAN_ARGS, 2, "task.waypoints_pose[0]",
     "unreachable")

# -- optimizer
for fld, values in {"particles": [0, 1, 1_000_000, "x", 2.5, True], "iterations": [0, 2.5, 100_000_000, "x"],
                    "seed": [-1, "x", 1.5], "patience": [-1, "x", 100_000_000]}.items():
    for k, v in enumerate(values):
        case(f"optimizer-{fld}-{k}", "task", variant(("optimizer", fld), v), PLAN_ARGS, 2, f"optimizer.{fld}")
case("optimizer-unknown", "task", variant(("optimizer", "speed"), 1), PLAN_ARGS, 2, "optimizer.speed")
case("optimizer-not-table", "task", {**copy.deepcopy(BASE), "optimizer": 5}, PLAN_ARGS, 2, "optimizer")

# -- can
for fld, values in {
    "nodes": [[1, 1, 2, 3], [0, 1, 2, 3], [1, 2, 3, 128], [1, 2], "x", [1, 2, 3, True]],
    "cycle_ms": [-2.0, 0.0, 1e6, 1e300, "x", math.nan, math.inf],
    "bitrate": [5, 2_000_000, "x", 1.5],
    "heartbeat_ms": [0, 70000, "x"],
    "heartbeat_timeout_ms": [10, 0],
    "counts_per_unit": [[1.0, 2.0], -1.0, "x", [1.0, 1.0, 1.0, math.nan]],
    "following_error": [0.0, [0.1, -0.1, 0.1, 0.1]],
    "start_tolerance": [-1.0, "x"],
    "eds": [5, "", "nope.eds", "/nonexistent/dir/x.eds", ".", "/proc"],
    "colour": ["red"],
}.items():
    for k, v in enumerate(values):
        case(f"can-{fld}-{k}", "task", variant(("can", fld), v), PLAN_ARGS, 2, f"can.{fld}")
case("can-not-table", "task", {**copy.deepcopy(BASE), "can": "x"}, PLAN_ARGS, 2, "can")
case("cycle-ms-short-value", "task", variant(("can", "cycle_ms"), 1e300), PLAN_ARGS, 2, "can.cycle_ms", "1e+300")

# -- task does not suit the method
FIVE = variant(("task", "waypoints"), WP + [WP[0]])
for method in ("goldspso", "pso", "ipopt", "fixed"):
    for mode in ("sync", "per-joint"):
        extra = ["--times", "2,2,2"] if method == "fixed" else []
        case(f"five-points-{method}-{mode}", "task", FIVE, PLAN_ARGS + ["--method", method, "--mode", mode] + extra, 2,
             "task.waypoints", "exactly 4 path points", "(use --method jerk")
case("jerk-without-j-max", "task", BASE, PLAN_ARGS + ["--method", "jerk"], 2, "robot.joints[0].j_max", "--jerk-scale")

# -- plan flags
FLAGS = [
    (["--method", "nope"], "--method"), (["--mode", "both"], "--mode"), (["--constraints", "x"], "--constraints"),
    (["--coords", "x"], "--coords"), (["--method", "fixed"], "--times"),
    (["--method", "fixed", "--times", "1,x,2"], "--times"), (["--method", "fixed", "--times", "1,2"], "--times"),
    (["--method", "fixed", "--times", "1,2,3,4"], "--times"), (["--method", "fixed", "--times", "0,1,1"], "--times"),
    (["--method", "fixed", "--times", "-1,2,2"], "--times"), (["--method", "fixed", "--times", "nan,2,2"], "--times"),
    (["--method", "fixed", "--times", "inf,2,2"], "--times"), (["--method", "fixed", "--times", "1e6,1e6,1e6"], "--times"),
    (["--method", "fixed", "--times", "0.5,2,2"], "--times"), (["--method", "fixed", "--times", "2,2,5.5"], "--times"),
    (["--times", "2,2,2"], "--times"), (["--seed", "-1"], "--seed"), (["--seed", "abc"], "--seed"),
    (["--seed", "1.5"], "--seed"), (["--seed", "9" * 400], "--seed"), (["--particles", "0"], "--particles"),
    (["--particles", "1"], "--particles"), (["--particles", "1000000000"], "--particles"),
    (["--particles", "x"], "--particles"), (["--iterations", "0"], "--iterations"),
    (["--iterations", "1000000000000"], "--iterations"), (["--iterations", "x"], "--iterations"),
    (["--patience", "-1"], "--patience"), (["--patience", "x"], "--patience"), (["--jerk-scale", "0"], "--jerk-scale"),
    (["--jerk-scale", "-1"], "--jerk-scale"), (["--jerk-scale", "nan"], "--jerk-scale"),
    (["--jerk-scale", "x"], "--jerk-scale"), (["--jerk-scale", "inf", "--method", "jerk"], "--jerk-scale"),
    (["--jerk-intervals", "0"], "--jerk-intervals"), (["--jerk-intervals", "x"], "--jerk-intervals"),
    (["--method", "jerk", "--jerk-scale", "2", "--jerk-intervals", "10000000"], "--jerk-intervals"),
    (["--out", ""], "--out"), (["--bogus"], "--bogus"),
]
for k, (flags, needle) in enumerate(FLAGS):
    case(f"plan-flag-{k}", "none", None, ["plan", PAPER] + flags, 2, needle)
for k, out in enumerate(["OUT", "OUT/nope/p.json", "/proc/woodctl/p.json", "OUT/file/p.json"]):
    case(f"plan-out-{k}", "none", None, ["plan", PAPER, "--out", out], 2, "--out")
case("plan-no-task-arg", "none", None, ["plan"], 2, "TASK")

# -- infeasible and limit-violating plans
case("infeasible-bounds-swarm", "task", variant(("task", "segment_time_bounds"), [0.5, 1.2]),
     PLAN_ARGS + ["--iterations", "30"], 3, "joint", "exceeds limit")
case("infeasible-bounds-ipopt", "task", variant(("task", "segment_time_bounds"), [0.5, 1.2]),
     PLAN_ARGS + ["--method", "ipopt"], 3, "joint", "exceeds limit")
case("infeasible-range", "none", None, ["plan", str(ROOT / "examples" / "range_infeasible.toml"),
                                         "--out", "OUT/p.json"], 3, "joint 1 (X)", "upper end 1 m (by")
case("fixed-over-limit", "none", None, ["plan", PAPER, "--method", "fixed", "--times", "2.1107,2.9540,2.0025"], 1,
     "joint 1 (X) acceleration")


# -- plan files (verify)
def _plan_edit(fn):
    return fn


PLAN_EDITS = {
    "root-array": lambda d: [d],
    "format-wrong": lambda d: {**d, "format": "other"},
    "format-missing": lambda d: {k: v for k, v in d.items() if k != "format"},
    "joints-missing": lambda d: {k: v for k, v in d.items() if k != "joints"},
    "joints-empty": lambda d: {**d, "joints": []},
    "joints-not-list": lambda d: {**d, "joints": "x"},
    "joint-not-object": lambda d: {**d, "joints": [1] * 4},
    "breaks-missing": lambda d: {k: v for k, v in d.items() if k != "breaks"},
    "coefficients-missing": lambda d: {k: v for k, v in d.items() if k != "coefficients"},
    "waypoints-missing": lambda d: {k: v for k, v in d.items() if k != "waypoints"},
    "waypoint-times-missing": lambda d: {k: v for k, v in d.items() if k != "waypoint_times"},
    "breaks-decreasing": lambda d: {**d, "breaks": d["breaks"][::-1]},
    "breaks-short": lambda d: {**d, "breaks": [0.0]},
    "breaks-text": lambda d: {**d, "breaks": ["a", "b", "c", "d"]},
    "breaks-2d": lambda d: {**d, "breaks": [d["breaks"]]},
    "coefficients-ragged": lambda d: {**d, "coefficients": [[[1.0]], [[1.0, 2.0]]]},
    "coefficients-shape": lambda d: {**d, "coefficients": d["coefficients"][:3]},
    "waypoints-shape": lambda d: {**d, "waypoints": d["waypoints"][:3]},
    "method-unknown": lambda d: {**d, "method": "magic"},
    "mode-unknown": lambda d: {**d, "mode": "both"},
}
for fld in ("v_max", "a_max", "j_max"):
    for k, v in enumerate([0, -1, "x", True]):
        PLAN_EDITS[f"joint-{fld}-{k}"] = (lambda f, val: lambda d: {**d, "joints": [{**j, f: val} for j in d["joints"]]})(fld, v)
for k, v in enumerate([[1.0, 0.0], [0.0], "x", [0.0, True]]):
    PLAN_EDITS[f"joint-range-{k}"] = (lambda val: lambda d: {**d, "joints": [{**j, "range": val} for j in d["joints"]]})(v)
PLAN_EDITS["joint-unit"] = lambda d: {**d, "joints": [{**j, "unit": "furlong"} for j in d["joints"]]}
NEEDLE = {"root-array": "<root>", "format-wrong": "format", "format-missing": "format", "joint-not-object": "joints[0]",
          "coefficients-ragged": "coefficients", "coefficients-shape": "coefficients", "waypoints-shape": "waypoints",
          "method-unknown": "method", "mode-unknown": "mode", "joint-unit": "joints[0].unit"}
for name, edit in PLAN_EDITS.items():
    if name in NEEDLE:
        needle = NEEDLE[name]
    elif name.startswith("joint-"):
        needle = "joints[0]." + name.split("-")[1]
    else:
        needle = {"breaks": "breaks", "coefficients": "coefficients", "waypoints": "waypoints", "waypoint": "waypoint_times",
                  "joints": "joints"}[name.split("-")[0]]
    case(f"planfile-{name}", "plan", edit, ["verify", "PLAN"], 2, "p.json", needle)
for k, text in enumerate(["", "{not json", "[" * 100000 + "]" * 100000, "\xff"]):
    case(f"planfile-text-{k}", "plan-text", text, ["verify", "PLAN"], 2, "p.json")
case("planfile-nan", "plan", lambda d: {**d, "joints": [{**j, "v_max": math.nan} for j in d["joints"]]},
     ["verify", "PLAN"], 2, "joints[0].v_max", "nan")
case("planfile-nan-coefficient", "plan", lambda d: (d["coefficients"][0][1].__setitem__(3, math.nan), d)[1],
     ["verify", "PLAN"], 2, "coefficients", "NaN")
case("planfile-missing", "none", None, ["verify", "OUT/nope.json"], 2, "nope.json", "file not found")
case("planfile-dir", "none", None, ["verify", "OUT"], 2, "is a directory")
case("planfile-dev-zero", "none", None, ["verify", "/dev/zero"], 2, "/dev/zero", "64 MiB")
case("planfile-huge-coefficient", "plan", lambda d: (d["coefficients"][0][1].__setitem__(3, 1e300), d)[1],
     ["verify", "PLAN"], 1, "joint 1 (X) velocity peak")
case("planfile-overflow", "plan", lambda d: (d["coefficients"][0][1].__setitem__(5, 1e308), d)[1],
     ["verify", "PLAN"], 1, "non-finite")
case("verify-task-names", "plan", lambda d: {**d, "joints": [{**j, "name": "Q"} for j in d["joints"]]},
     ["verify", "PLAN", "--task", PAPER], 2, "robot.joints", "names")
case("verify-task-count", "plan", lambda d: {**d, "joints": d["joints"][:3], "coefficients": d["coefficients"][:3],
                                           "waypoints": [w[:3] for w in d["waypoints"]]},
     ["verify", "PLAN", "--task", PAPER], 2, "robot.joints", "3")
case("verify-task-bad", "plan", lambda d: d, ["verify", "PLAN", "--task", "OUT/nope.toml"], 2, "nope.toml")
case("verify-no-arg", "none", None, ["verify"], 2, "PLAN")

# -- plot
for k, out in enumerate(["OUT/x.gif", "OUT/x", "OUT", "OUT/nope/x.png", "/proc/woodctl/x.png", "OUT/file/x.png"]):
    case(f"plot-out-{k}", "plan", lambda d: d, ["plot", "PLAN", "--out", out], 2, "--out")
case("plot-missing-plan", "none", None, ["plot", "OUT/nope.json", "--out", "OUT/x.png"], 2, "nope.json")
case("plot-bad-plan", "plan", lambda d: {**d, "format": "x"}, ["plot", "PLAN", "--out", "OUT/x.png"], 2, "format")
case("plot-overflow", "plan", lambda d: (d["coefficients"][0][1].__setitem__(5, 1e308), d)[1],
     ["plot", "PLAN", "--out", "OUT/x.png"], 2, "coefficients", "overflows")
case("plot-cartesian-joints", "plan", lambda d: d, ["plot", "PLAN", "--cartesian", "--task", "TASK5",
                                                   "--out", "OUT/x.png"], 2, "robot.joints")

# -- bench
B = ["bench", "--out", "OUT/b"]
for k, (flags, needle) in enumerate([
        (["--runs", "0"], "--runs"), (["--runs", "x"], "--runs"), (["--runs", "-1"], "--runs"), (["--iters", "0"], "--iters"),
        (["--iters", "1.5"], "--iters"), (["--particles", "0"], "--particles"), (["--dim", "0"], "--dim"),
        (["--dim", "x"], "--dim"), (["--algorithms", "nope"], "--algorithms"), (["--algorithms", ""], "--algorithms"),
        (["--algorithms", "pso,pso"], "--algorithms"), (["--functions", "F9"], "--functions"),
        (["--functions", "F1,f1"], "--functions"), (["--functions", ","], "--functions"), (["--workers", "0"], "--workers"),
        (["--seed", "-1"], "--seed"), (["--coords", "x"], "--coords"), (["--bogus"], "--bogus")]):
    case(f"bench-flag-{k}", "none", None, B + flags, 2, needle)
for k, out in enumerate(["OUT/file", "/proc/woodctl", ""]):
    case(f"bench-out-{k}", "none", None, ["bench", "--iters", "100000000", "--out", out], 2, "--out")

# -- the command line itself
case("unknown-command", "none", None, ["frobnicate"], 2, "frobnicate")
case("no-command", "none", None, [], 2, "usage")


# --------------------------------------------------------------------------- the runner
@pytest.fixture(scope="module")
def plan_doc(tmp_path_factory):
    f = tmp_path_factory.mktemp("plan") / "ok.json"
    assert main(["plan", PAPER, "--method", "fixed", "--times", "5,5,5", "--out", str(f)]) == 0
    return json.loads(f.read_text())


def _setup(tmp_path, kind, payload, plan_doc):
    work, out = tmp_path / "work", tmp_path / "out"
    work.mkdir()
    out.mkdir()
    (out / "file").write_text("x")
    subs = {"OUT": str(out), "TASK": str(work / "t.toml"), "PLAN": str(work / "p.json"),
            "TASK5": str(work / "t5.toml")}
    three = variant(("robot", "joints"), BASE["robot"]["joints"][:3])
    three["task"]["waypoints"] = [w[:3] for w in WP]
    three["can"] = {}
    (work / "t5.toml").write_text(toml(three))
    if kind == "task":
        (work / "t.toml").write_text(toml(payload))
    elif kind == "task-text":
        (work / "t.toml").write_bytes(payload if isinstance(payload, bytes) else payload.encode())
    elif kind == "plan":
        (work / "p.json").write_text(json.dumps(payload(copy.deepcopy(plan_doc))))
    elif kind == "plan-text":
        (work / "p.json").write_text(payload)
    return out, subs


def _sub(arg: str, subs: dict) -> str:
    for k in ("TASK5", "TASK", "PLAN", "OUT"):
        if arg == k or arg.startswith(k + "/"):
            return subs[k] + arg[len(k):]
    return arg


def test_corpus_is_large():
    assert len(CASES) >= 250
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("cid, kind, payload, args, code, needles", CASES, ids=[c[0] for c in CASES])
def test_bad_input(tmp_path, capsys, plan_doc, cid, kind, payload, args, code, needles):
    out, subs = _setup(tmp_path, kind, payload, plan_doc)
    argv = [_sub(a, subs) for a in args]
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # a warning is a failure
        try:
            got = main(argv)
        except SystemExit as exc:                      # argparse's one-line errors
            got = exc.code
    err = capsys.readouterr().err
    assert got == code, err
    assert "Traceback" not in err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    error_lines = [ln for ln in lines if not ln.startswith(("bench [", "usage:", "  ", "positional", "options"))]
    assert len(error_lines) == 1, err
    for n in needles:
        assert n in error_lines[0] or (cid == "no-command" and n in err), (n, err)
    if code != 1:                                      # nothing written (exit 1 plans are written on purpose)
        assert sorted(p.name for p in out.rglob("*")) == ["file"], list(out.rglob("*"))


def test_huge_but_finite_coefficients_plot_and_verify_without_warnings(tmp_path, capsys, plan_doc):
    d = copy.deepcopy(plan_doc)
    d["coefficients"][0][1][3] = 1e300
    f = tmp_path / "p.json"
    f.write_text(json.dumps(d))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["plot", str(f), "--out", str(tmp_path / "x.png")]) == 0
        assert main(["plot", str(f), "--cartesian", "--out", str(tmp_path / "y.png")]) == 0
        assert main(["verify", str(f)]) == 1
    err = capsys.readouterr().err
    assert "Warning" not in err and len(err.strip().splitlines()) == 1
