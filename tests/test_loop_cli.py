"""``woodctl demo`` outputs and injections: checked up front, written atomically, a full disk is a fault.

The full-disk runs stream the real demo with its frame log on a file system
that refuses to grow the file mid-stream: a per-file size limit
(``RLIMIT_FSIZE``, every write past it fails with EFBIG, always available),
and, where this user may mount one, a 64 KiB tmpfs (ENOSPC).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys

import pytest

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _demo(args, preexec=None, timeout=120):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "woodctl.cli", "demo", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, env=env, preexec_fn=preexec, timeout=timeout)


@pytest.mark.parametrize("flag,value", [("--json", "{tmp}/missing/r.json"), ("--json", "{tmp}"),
                                        ("--out", "/proc/woodctl-demo"), ("--out", "{tmp}/file")])
def test_bad_output_refused_before_planning(tmp_path, flag, value):
    (tmp_path / "file").write_text("x")
    r = _demo([flag, value.format(tmp=tmp_path)])
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and r.stderr.count("\n") == 1 and flag in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("spec", ["emcy:node=2:at=1000", "master-stall:at=9:ms=50"])
def test_injection_after_the_plan_end_is_bad_input(spec):
    r = _demo(["--inject", spec])
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "--inject" in r.stderr and "plan's end" in r.stderr and r.stderr.count("\n") == 1
    assert "bus load" not in r.stdout                       # nothing streamed


def _limit_file_size(limit):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def _check_full_disk_run(r, out_dir):
    assert r.returncode == 4, (r.stdout[-2000:], r.stderr)
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "log-write" in r.stderr and "controlled stop done" in r.stderr, r.stderr
    assert "frames:" in r.stdout and "fault:" in r.stdout          # the summary on stdout in any case
    left = sorted(p.name for p in out_dir.iterdir())
    assert "frames.blf" not in left and not [n for n in left if n.startswith(".")], left   # no partial file
    return left


def test_frame_log_write_failure_is_a_fault_with_a_controlled_stop(tmp_path):
    """The frame log hits the file-size limit mid-stream: log-write fault, controlled stop, report, exit 4."""
    out_dir = tmp_path / "demo"
    rep = tmp_path / "r.json"
    r = _demo(["--out", out_dir, "--json", rep], preexec=_limit_file_size(400_000))
    left = _check_full_disk_run(r, out_dir)
    report = json.loads(rep.read_text())
    first = report["faults"][0]
    assert first["kind"] == "log-write" and "frames.blf" in first["detail"], first
    assert report["exit_reason"] == "fault" and report["log_path"] is None and report["log_frames"] == 0
    assert all(j["final_state"] in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for j in report["joints"])
    assert report["stop_latency_s"] is not None and "report.json" in left


def test_frame_log_on_a_full_tmpfs(tmp_path):
    """The same on a 64 KiB tmpfs (ENOSPC), where mounting is permitted."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True)
    if m.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {m.stderr.decode().strip()}")
    try:
        out_dir = mnt / "demo"
        r = _demo(["--out", out_dir])
        _check_full_disk_run(r, out_dir)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
