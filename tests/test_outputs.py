"""Output files of plan, plot and bench: refused up front when unwritable, never left partial.

References: the output contract (docs/design.md, section 4.4: exit 2 with one line, checked before
any work; a failure leaves the old file or none).  Write failures are real: the kernel refuses
writes past ``RLIMIT_FSIZE`` in a child process (always runs), and a 64 KiB tmpfs fills up (runs
where mounting is permitted); an interrupt during a figure is raised inside ``savefig``.
"""

from __future__ import annotations

import os
import pathlib
import resource
import signal
import subprocess
import sys

import pytest

from woodctl.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "examples" / "paper.toml")
FIXED_PLAN: list[str] = []
COMMANDS = {
    "plan": lambda out: ["plan", PAPER, "--out", out],
    "plot": lambda out: ["plot", FIXED_PLAN[0], "--out", out],
}


@pytest.fixture(scope="module", autouse=True)
def fixed_plan(tmp_path_factory):
    path = tmp_path_factory.mktemp("fixed") / "fixed_plan.json"
    assert main(["plan", PAPER, "--method", "fixed", "--times", "5,5,5", "--out", str(path)]) == 0
    FIXED_PLAN[:] = [str(path)]
    return path


def _run(args, limit=None, cwd=ROOT):
    def child():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)            # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    r = subprocess.run([sys.executable, "-m", "woodctl.cli", *args], capture_output=True, text=True, cwd=cwd,
                       preexec_fn=child if limit is not None else None, timeout=300)
    return r.returncode, r.stdout, r.stderr


def _one_line(err):
    assert "Traceback" not in err and "Warning" not in err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def _error_line(err):
    """The one error line of a command that also draws a progress bar on stderr (bench)."""
    assert "Traceback" not in err and "Warning" not in err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and not ln.startswith("bench [")]
    assert len(lines) == 1, err
    return lines[0]


def _leftovers(folder: pathlib.Path):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("command", ["plan", "plot"])
@pytest.mark.parametrize("where", ["directory", "missing folder", "proc", "file as folder"])
def test_unwritable_output_is_refused_before_the_work(tmp_path, command, where):
    (tmp_path / "f").write_text("x")
    out = {"directory": str(tmp_path), "missing folder": str(tmp_path / "nope" / "p.json"),
           "proc": "/proc/woodctl-test/p.json" if command == "plan" else "/proc/self/x.png",
           "file as folder": str(tmp_path / "f" / "p.json")}[where]
    if command == "plot" and not out.endswith(".png"):
        out = out + ".png" if where != "directory" else out
    code, stdout, err = _run(COMMANDS[command](out))
    assert code == 2
    line = _one_line(err)
    assert "--out" in line
    assert stdout == ""                                           # nothing planned or drawn first
    assert _leftovers(tmp_path) == ["f"]


@pytest.mark.parametrize("command", ["plan", "plot"])
def test_write_failure_leaves_no_file(tmp_path, command):
    out = tmp_path / ("p.json" if command == "plan" else "p.png")
    code, stdout, err = _run(COMMANDS[command](str(out)), limit=4096)   # the plan file is ~15 kB, the PNG more
    assert code == 2
    line = _one_line(err)
    assert "--out" in line and "nothing was written" in line
    assert _leftovers(tmp_path) == []


def test_write_failure_keeps_the_old_file(tmp_path):
    out = tmp_path / "p.json"
    out.write_text("old contents\n")
    code, _, err = _run(COMMANDS["plan"](str(out)), limit=4096)
    assert code == 2 and "nothing was written" in _one_line(err)
    assert out.read_text() == "old contents\n" and _leftovers(tmp_path) == ["p.json"]


BENCH = ["bench", "--runs", "2", "--iters", "5", "--particles", "5", "--dim", "2", "--functions", "F1",
         "--algorithms", "pso"]


def test_bench_write_failure_leaves_no_partial_file(tmp_path):
    code, _, err = _run(BENCH + ["--out", str(tmp_path / "b")], limit=2048)   # the tables fit, the figure not
    assert code == 2 and "convergence.png" in _error_line(err)
    files = _leftovers(tmp_path / "b")
    assert files == ["table3.csv", "table3.md"]
    assert (tmp_path / "b" / "table3.csv").read_text().startswith("function,algorithm,mean,best,std\nF1,pso,")


@pytest.mark.parametrize("out", ["/proc/woodctl-test", "FILE"])
def test_bench_unwritable_out_refused_up_front(tmp_path, out):
    f = tmp_path / "file"
    f.write_text("x")
    code, stdout, err = _run(["bench", "--iters", "100000000", "--out", str(f) if out == "FILE" else out])
    assert code == 2 and "--out" in _error_line(err) and stdout == ""


def test_interrupt_during_a_figure_leaves_no_file(tmp_path, monkeypatch):
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def interrupted(self, fh, *a, **k):
        fh.write(b"\x89PNG partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", interrupted)
    assert main(BENCH + ["--out", str(tmp_path)]) == 130
    assert "convergence.png" not in _leftovers(tmp_path)
    assert all(not n.endswith(".tmp") for n in _leftovers(tmp_path))
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", real)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs (real ENOSPC); skipped where mounting is not permitted."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_full_disk(tiny_disk):
    ballast = tiny_disk / "ballast"
    fd = os.open(ballast, os.O_WRONLY | os.O_CREAT)              # fill it up, then free a few kB
    try:
        while True:
            os.write(fd, b"\0" * 1024)
    except OSError:
        pass
    finally:
        os.close(fd)
    os.truncate(ballast, max(ballast.stat().st_size - 6 * 1024, 0))
    for command in ("plan", "plot"):
        out = tiny_disk / ("p.json" if command == "plan" else "p.png")
        code, _, err = _run(COMMANDS[command](str(out)))
        assert code == 2
        assert "No space left on device" in _one_line(err)
        assert _leftovers(tiny_disk) == ["ballast"]
