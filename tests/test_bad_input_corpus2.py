"""Bad input, round two (issue 20): every case holds the contract of docs/design.md, section 4.4.

Same rules as tests/test_bad_input_corpus.py: the command line runs in-process with warnings as
errors; the exit code, one line on stderr naming the file, field or flag (and the value), no
traceback, nothing written.  Plans that start moving, run past ``total_time`` or start at negative
time are refused by ``verify``, ``verify --task`` and ``stream --dry-run`` at every override; outputs
never touch an input or a special file; inputs must be regular files (real FIFOs, with a timeout in
a subprocess so a regression cannot hang the suite); numbers have one parser with caps; signals at
start-up and SIGHUP during IPOPT end with one line and exit 130.
"""

from __future__ import annotations

import copy
import json
import os
import pathlib
import signal
import stat
import subprocess
import sys
import warnings

import pytest

from woodctl.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "examples" / "paper.toml")
PY = sys.executable
STREAM = ["stream", "PLAN", "--task", PAPER, "--interface", "virtual", "--channel", "c20", "--dry-run"]
CASES: list[tuple] = []


def case(cid, kind, payload, args, code, *needles):
    CASES.append((cid, kind, payload, args, code, needles))


def _set(path, value):
    def edit(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
        return d
    return edit


# -- 1. plans the drives cannot follow from standstill: verify, verify --task, stream --dry-run at every override
MOVING = {
    "start-velocity": (_set(("coefficients", 0, 0, 1), -0.55), ["joint 1 (X) velocity at the start -0.55 m/s"]),
    "start-acceleration": (_set(("coefficients", 1, 0, 2), 0.05), ["joint 2 (Z) acceleration at the start 0.1 m/s^2"]),
    "end-velocity": (lambda d: (d["coefficients"][2][2].__setitem__(1, d["coefficients"][2][2][1] + 0.3), d)[1],
                     ["joint 3 (A) velocity at the end"]),
    "tail-past-total": (lambda d: {**d, "breaks": d["breaks"][:-1] + [16.0]},
                        ["breaks end at 16 s, must end at total_time = 15 s"]),
    "negative-breaks": (lambda d: {**d, "breaks": [b - 3.0 for b in d["breaks"]]}, ["breaks start at -3 s"]),
    "waypoint-times-outside": (lambda d: {**d, "waypoint_times": [0.0, 5.0, 10.0, 15.5]}, ["breaks end at 15 s"]),
    "breaks-1e308": (lambda d: {**d, "breaks": d["breaks"][:-1] + [1e308]}, ["breaks end at 1e+308 s"]),
}
for name, (edit, needles) in MOVING.items():
    case(f"moving-{name}-verify", "plan", edit, ["verify", "PLAN"], 1, "p.json", *needles)
    case(f"moving-{name}-verify-task", "plan", edit, ["verify", "PLAN", "--task", PAPER], 1, *needles)
    for r in ("1", "0.5", "1.2", "0"):
        case(f"moving-{name}-stream-{r}", "plan", edit, STREAM + ["--override", r], 1, *needles)

# -- 3. plan-file numbers: types, sizes, degree, empty lists
case("coefficient-string", "plan", _set(("coefficients", 0, 0, 0), "1.5"), ["verify", "PLAN"], 2,
     "coefficients", "numbers only", "'1.5'")
case("coefficient-bool", "plan", _set(("coefficients", 0, 0, 0), True), ["verify", "PLAN"], 2, "coefficients", "True")
case("breaks-string", "plan", _set(("breaks", 1), "5"), ["verify", "PLAN"], 2, "breaks", "'5'")
case("waypoint-bool", "plan", _set(("waypoints", 0, 0), False), ["stream"] + STREAM[1:], 2, "waypoints", "False")
case("empty-coefficients", "plan", lambda d: {**d, "coefficients": [[[] for _ in m] for m in d["coefficients"]]},
     STREAM, 2, "coefficients", "empty")
case("degree-19999", "plan", lambda d: {**d, "coefficients": [[[0.0] * 20000 for _ in m] for m in d["coefficients"]]},
     ["verify", "PLAN"], 2, "coefficients", "20000 per piece", "at most 12")
case("degree-1500", "plan", lambda d: {**d, "coefficients": [[c + [0.0] * 1494 for c in m] for m in d["coefficients"]]},
     ["verify", "PLAN"], 2, "coefficients", "1500 per piece")
case("int-too-large", "plan-text-edit", lambda t: t.replace('"breaks": [', '"breaks": [' + "9" * 400 + ", ", 1),
     ["verify", "PLAN"], 2, "breaks", "NaN or inf")
case("int-5000-digits", "plan-text-edit", lambda t: t.replace('"coefficients": [[[', '"coefficients": [[[' + "1" * 5000
                                                              + ", ", 1), ["verify", "PLAN"], 2, "coefficients")
case("int-big-coefficient", "plan", _set(("coefficients", 0, 0, 0), 10**200), ["verify", "PLAN"], 1, "upper end 1 m")

# -- 3. task numbers that overflow later
case("following-error-huge", "task-edit", ("following_error = [0.01,", "following_error = [1e30,"),
     ["plan", "TASK", "--out", "OUT/p.json"], 2, "can.following_error[0]", "0x6065")
case("cycle-below-floor", "task-edit", ("cycle_ms = 2.0", "cycle_ms = 0.01"), ["plan", "TASK", "--out", "OUT/p.json"],
     2, "can.cycle_ms", "at least 0.5 ms", "0.01")

# -- 3. flags: one parser, caps, empty items
for k, (flags, needles) in enumerate([
        (["--method", "fixed", "--times", "1,,2,3"], ("--times", "empty item", "'1,,2,3'")),
        (["--method", "fixed", "--times", ",2,2"], ("--times", "empty item")),
        (["--method", "fixed", "--times", "2,2,2,"], ("--times", "empty item")),
        (["--method", "jerk", "--jerk-scale", "1e308"], ("--jerk-scale", "1e308")),
        (["--method", "jerk", "--jerk-scale", "1e-308"], ("--jerk-scale", "1e-308")),
        (["--jerk-scale", "9" * 5000], ("--jerk-scale", "5000 characters")),
        (["--method", "fixed", "--times", "1" * 5000 + ",2,2"], ("--times",))]):
    case(f"plan-number-{k}", "none", None, ["plan", PAPER] + flags, 2, *needles)
for k, (flags, needles) in enumerate([
        (["--particles", "1000000000"], ("--particles", "100000")), (["--particles", "1e9"], ("--particles", "1e9")),
        (["--dim", "1000000000"], ("--dim", "10000")), (["--iters", "1000000000"], ("--iters", "100000000")),
        (["--iters", "1e9"], ("--iters",)), (["--runs", "9" * 5000], ("--runs", "5000 characters")),
        (["--particles", "100000", "--dim", "10000", "--runs", "1"], ("--particles x --dim", "at most"))]):
    case(f"bench-cap-{k}", "none", None, ["bench", "--out", "OUT/b"] + flags, 2, *needles)
for k, v in enumerate(["0.01", "1e308", "0.4999", "1001", "nan", "9" * 400]):
    case(f"stream-cycle-{k}", "plan", lambda d: d, STREAM + ["--cycle-ms", v], 2, "--cycle-ms")
    case(f"demo-cycle-{k}", "none", None, ["demo", "--cycle-ms", v], 2, "--cycle-ms")

# -- 10. a demo must end; stream compares path points with --task like verify --task
case("demo-override-0", "none", None, ["demo", "--override", "0"], 2, "--override", "stays at 0")
case("demo-hold-no-resume", "none", None, ["demo", "--inject", "hold:at=1"], 2, "hold:at=1", "no resume")
case("demo-override-inject-0", "none", None, ["demo", "--inject", "override:at=1:r=0"], 2, "override:at=1",
     "stays at 0")
case("demo-resume-before-hold", "none", None, ["demo", "--inject", "resume:at=1", "--inject", "hold:at=2"], 2,
     "hold:at=2")
SIX = ["verify", "PLAN", "--task", PAPER]


def _six_points(d):
    d = copy.deepcopy(d)
    d["waypoints"] = d["waypoints"] + [d["waypoints"][-1], d["waypoints"][-1]]
    d["waypoint_times"] = d["waypoint_times"][:-1] + [14.0, 14.5, 15.0]
    return d


case("six-points-verify-task", "plan", _six_points, SIX, 2, "task.waypoints", "4 path points", "has 6")
case("six-points-stream", "plan", _six_points, STREAM, 2, "task.waypoints", "4 path points", "has 6")
def _moved(d):
    d["coefficients"][0][1][0] += 0.01                 # X passes the second point 1 cm off
    return d


case("moved-point-verify-task", "plan", _moved, SIX, 1, "path points missed by 0.01")
case("moved-point-stream", "plan", _moved, STREAM, 1, "joint 1 (X)")  # the 1 cm jump: the setpoint table

# -- 9. exit 3 in one line, without nan, naming the limit that cannot be met at the bound
TINY = ("segment_time_bounds = [1.0, 5.0]", "segment_time_bounds = [1e-300, 2e-300]")
for m in ("goldspso", "pso", "ipopt"):
    extra = ["--iterations", "20"] if m != "ipopt" else []
    case(f"tiny-bounds-{m}", "task-edit", TINY, ["plan", "TASK", "--method", m, *extra], 3, "2e-300", "velocity peak",
         "exceeds limit")
    case(f"subnormal-a-max-{m}", "task-edit", ("a_max = 0.8", "a_max = 1e-310"),
         ["plan", "TASK", "--method", m, *extra],
         3, "joint 1 (X) acceleration peak", "exceeds limit 1e-310")

# -- 2. outputs never touch an input or another output
case("plan-out-is-task", "task-copy", None, ["plan", "TASK", "--out", "TASK"], 2, "--out", "TASK", "same file")
case("plan-out-symlink-to-task", "task-copy", None, ["plan", "TASK", "--out", "LINK"], 2, "--out", "TASK")
case("plan-out-hardlink-to-task", "task-copy", None, ["plan", "TASK", "--out", "HARD"], 2, "--out", "TASK")
case("stream-report-is-plan", "plan", lambda d: d, STREAM + ["--report", "PLAN"], 2, "--report", "PLAN")
case("stream-log-is-plan", "plan-asc", lambda d: d, STREAM + ["--log", "PLAN"], 2, "--log", "PLAN")
case("stream-report-is-task", "plan", lambda d: d, STREAM + ["--report", PAPER], 2, "--report", "--task")
case("stream-log-is-report", "plan", lambda d: d, STREAM + ["--log", "OUT/x.asc", "--report", "OUT/x.asc"], 2,
     "--report", "--log")
case("plot-out-is-plan", "plan-png", lambda d: d, ["plot", "PLAN", "--out", "PLAN"], 2, "--out", "PLAN")
case("demo-json-in-out-dir", "none", None, ["demo", "--out", "OUT", "--json", "OUT/report.json"], 2,
     "--out (report.json)", "--json")
# -- 2. and 4. special files: outputs refused (stat only), inputs refused before they are opened
case("plan-out-dev-null", "none", None, ["plan", PAPER, "--out", "/dev/null"], 2, "--out", "character device")
case("task-dev-null", "none", None, ["plan", "/dev/null"], 2, "/dev/null", "character device")
case("plan-file-dev-null", "none", None, ["verify", "/dev/null"], 2, "/dev/null", "character device")
case("stream-report-dev-null", "plan", lambda d: d, STREAM + ["--report", "/dev/null"], 2, "--report", "device")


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
    plan_name = {"plan-asc": "p.asc", "plan-png": "p.png"}.get(kind, "p.json")
    subs = {"OUT": str(out), "TASK": str(work / "t.toml"), "PLAN": str(work / plan_name),
            "LINK": str(work / "link.json"), "HARD": str(work / "hard.json")}
    text = pathlib.Path(PAPER).read_text()
    if kind in ("plan", "plan-asc", "plan-png"):
        (work / plan_name).write_text(json.dumps(payload(copy.deepcopy(plan_doc))))
    elif kind == "plan-text-edit":
        (work / plan_name).write_text(payload(json.dumps(plan_doc)))
    elif kind == "task-edit":
        old, new = payload
        assert old in text, old
        (work / "t.toml").write_text(text.replace(old, new, 1))
    elif kind == "task-copy":
        (work / "t.toml").write_text(text)
        os.symlink(work / "t.toml", work / "link.json")
        os.link(work / "t.toml", work / "hard.json")
    return work, out, subs


def _sub(arg: str, subs: dict) -> str:
    for k in ("TASK", "PLAN", "OUT", "LINK", "HARD"):
        if arg == k or arg.startswith(k + "/"):
            return subs[k] + arg[len(k):]
    return arg


def _snapshot(folder: pathlib.Path) -> dict:
    return {p.name: (p.stat().st_mode, p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


def test_corpus2_is_large():
    assert len(CASES) >= 90
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("cid, kind, payload, args, code, needles", CASES, ids=[c[0] for c in CASES])
def test_bad_input_round_two(tmp_path, capsys, plan_doc, cid, kind, payload, args, code, needles):
    work, out, subs = _setup(tmp_path, kind, payload, plan_doc)
    before = _snapshot(work)
    argv = [_sub(a, subs) for a in args]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            got = main(argv)
        except SystemExit as exc:
            got = exc.code
    err = capsys.readouterr().err
    assert got == code, err
    assert "Traceback" not in err and (code != 3 or "nan" not in err), err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n.replace("PLAN", subs["PLAN"]).replace("TASK", subs["TASK"]) in lines[0] or n in lines[0], (n, err)
    assert _snapshot(work) == before, "an input was touched"
    if code != 1:
        assert sorted(p.name for p in out.rglob("*")) == ["file"], list(out.rglob("*"))
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# --------------------------------------------------------------------------- FIFOs, in a subprocess with a timeout
def _cli(args, timeout=120, **kw):
    return subprocess.run([PY, "-m", "woodctl.cli", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, **kw)


@pytest.mark.parametrize("where", ["task", "plan", "stream-task", "out", "report"])
def test_fifo_inputs_and_outputs_are_refused_without_hanging(tmp_path, plan_doc, where):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    plan = tmp_path / "p.json"
    plan.write_text(json.dumps(plan_doc))
    args = {"task": ["plan", str(fifo)], "plan": ["verify", str(fifo)],
            "stream-task": ["stream", str(plan), "--task", str(fifo), "--interface", "virtual", "--channel", "c",
                            "--dry-run"],
            "out": ["plan", PAPER, "--out", str(fifo)],
            "report": ["stream", str(plan), "--task", PAPER, "--interface", "virtual", "--channel", "c",
                       "--dry-run", "--report", str(fifo)]}[where]
    r = _cli(args, timeout=60)                            # a regression blocks on open: TimeoutExpired, not a hang
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "FIFO" in lines[0] and str(fifo) in lines[0], r.stderr
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)           # still the FIFO


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root")
def test_output_on_a_copy_of_dev_null_keeps_the_device(tmp_path):
    dev = tmp_path / "null"
    os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    r = _cli(["plan", PAPER, "--out", str(dev)])
    assert r.returncode == 2 and "character device" in r.stderr, r.stderr
    assert stat.S_ISCHR(os.stat(dev).st_mode)


def test_plan_file_honours_the_umask(tmp_path):
    out = tmp_path / "p.json"
    r = _cli(["plan", PAPER, "--method", "fixed", "--times", "5,5,5", "--out", str(out)],
             preexec_fn=lambda: os.umask(0o077))
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o600


def test_evidently_too_little_space_is_refused(tmp_path):
    from woodctl.base.outputs import check_free_space
    from woodctl.errors import UsageError

    vfs = os.statvfs(tmp_path)
    free = vfs.f_bavail * vfs.f_frsize
    check_free_space(tmp_path / "r.json", "--report", 1)            # room for one byte
    with pytest.raises(UsageError, match=r"--report: .* bytes free"):
        check_free_space(tmp_path / "r.json", "--report", free + (1 << 40))


# --------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_signal_during_start_up_is_one_line_and_130(sig):
    """The console script's first line installs the handlers: a signal during the imports after it."""
    code = ("import sys; sys.argv[0] = 'woodctl'; import woodctl, os, signal, time; "
            f"os.kill(os.getpid(), signal.{sig}); time.sleep(10)")
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert r.stderr == f"woodctl: interrupted ({sig} during start-up); nothing was done\n"


def test_sighup_during_ipopt_plan_is_like_sigterm(tmp_path):
    out = tmp_path / "p.json"
    env = dict(os.environ, WOODCTL_PROGRESS_AFTER="0")   # a progress line at the first IPOPT iteration
    proc = subprocess.Popen([PY, "-m", "woodctl.cli", "plan", PAPER, "--method", "ipopt", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    assert proc.stderr is not None
    first = proc.stderr.readline()                        # IPOPT is solving: inside the guarded region
    assert "IPOPT" in first and "iteration" in first, first
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (first, err)
    lines = [ln for ln in err.splitlines() if ln.startswith("woodctl: error:")]   # besides the progress lines
    assert len(lines) == 1 and "interrupted by SIGHUP" in lines[0] and "nothing written" in lines[0], err
    assert "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".p.json.*"))
