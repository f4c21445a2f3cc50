"""The tooling pieces: ``woodctl --version``, ``bench/run_all.py`` and the tracking figure through a stop."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str, path: Path):
    """Import a script of the repository (bench/, tools/) as a module."""
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _run_all():
    return _load("bench_run_all", ROOT / "bench" / "run_all.py")


# ---------------------------------------------------------------------------- --version


def test_version_is_the_installed_distribution(capsys):
    from woodctl.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"woodctl {importlib.metadata.version('woodctl')}"


# ---------------------------------------------------------------------------- bench/run_all.py

SCRIPT = """import sys, pathlib
{decl}
pathlib.Path(sys.argv[0]).with_suffix(".args").write_text(" ".join(sys.argv[1:]))
{tail}
"""


def _bench(tmp_path: Path, name: str, decl: str = "", tail: str = "") -> Path:
    p = tmp_path / f"{name}.py"
    p.write_text(SCRIPT.format(decl=decl, tail=tail))
    return p


def test_quick_mode_convention(tmp_path):
    ra = _run_all()
    assert ra.quick_mode(_bench(tmp_path, "bench_a", "QUICK_ARGS = \"--runs 2 --out 'x y'\"")) == (
        ("--runs", "2", "--out", "x y"),
        "QUICK_ARGS",
    )
    assert ra.quick_mode(
        _bench(tmp_path, "bench_b", 'import argparse\nargparse.ArgumentParser().add_argument("--quick")')
    ) == (("--quick",), "--quick")
    assert ra.quick_mode(_bench(tmp_path, "bench_plan_speed")) == (None, "none")  # no fallback by name
    assert ra.quick_mode(_bench(tmp_path, "bench_c")) == (None, "none")
    with pytest.raises(SystemExit, match="QUICK_ARGS must be a string literal"):
        ra.quick_mode(_bench(tmp_path, "bench_d", "QUICK_ARGS = ['--x']"))


def test_run_all_runs_passes_quick_args_skips_and_fails(tmp_path, capsys):
    ra = _run_all()
    _bench(tmp_path, "bench_ok", 'QUICK_ARGS = "--runs 1"')
    _bench(tmp_path, "bench_noquick")
    _bench(tmp_path, "bench_bad", 'QUICK_ARGS = ""', "raise SystemExit(3)")
    assert ra.main(["--quick", "bench_ok", "bench_noquick", "bench_missing"], bench_dir=tmp_path) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "bench_ok.args").read_text() == "--runs 1"
    assert not (tmp_path / "bench_noquick.args").exists()
    assert "bench_noquick: skipped in --quick" in out
    assert "bench_missing: skipped: bench/bench_missing.py is not in this checkout" in out
    assert ra.main(["bench_ok", "bench_bad", "bench_noquick"], bench_dir=tmp_path) == 1
    out = capsys.readouterr().out
    assert (tmp_path / "bench_ok.args").read_text() == ""  # full mode: the script's own defaults
    assert (tmp_path / "bench_noquick.args").exists()
    assert "FAILED (exit 3)" in out


def test_run_all_timeout_and_log(tmp_path, capsys):
    ra = _run_all()
    _bench(tmp_path, "bench_slow", 'QUICK_ARGS = ""', "print('started', flush=True)\nimport time\ntime.sleep(30)")
    logs = tmp_path / "logs"
    assert ra.main(["--quick", "--timeout", "2", "--log-dir", str(logs), "bench_slow"], bench_dir=tmp_path) == 1
    assert "stopped after 2 s" in capsys.readouterr().out
    assert (logs / "bench_slow.txt").read_text() == "started\n"


# ---------------------------------------------------------------------------- tracking figure through a stop

STOP_S = 0.2  # every axis decelerates linearly to rest over this time after the fault
T_FAULT = 3.0
DT = 0.002


@pytest.fixture(scope="module")
def stopped_run():
    """The paper's task at given times; the 'actual' motion follows the plan until T_FAULT, then a linear stop."""
    from woodctl.planner import plan_from_times
    from woodctl.task import load_task

    task = load_task()
    p = plan_from_times(task, [2.3189, 2.9540, 2.6047])
    t = np.arange(-0.1, 4.0 + DT / 2, DT)
    q, v, a = p.sample(np.clip(t, 0.0, None))
    i_f = int(np.searchsorted(t, T_FAULT))
    s = np.clip(t[i_f:] - t[i_f], 0.0, STOP_S)[:, None]
    v_f, q_f = v[i_f], q[i_f]
    v[i_f:] = v_f * (1 - s / STOP_S)
    q[i_f:] = q_f + v_f * (s - s * s / (2 * STOP_S))
    a[i_f:] = np.where(s < STOP_S, -v_f / STOP_S, 0.0)
    cpu = np.array([1e6, 1e6, 1e5, 1e5])
    hist = {"t": t, "actual_counts": np.round(q * cpu), "v_est": v, "a_est": a, "stream_start_s": 0.5}
    faults = [{"time_s": 0.5 + t[i_f], "node": 2, "kind": "emcy"}]
    return p, hist, cpu, faults, t[i_f], v_f


def test_standstill_after_matches_the_closed_form(stopped_run):
    from woodctl.plot import standstill_after

    p, hist, _, _, t_f, v_f = stopped_run
    v_max = np.array([j.v_max for j in p.joints])
    frac = 0.005
    # |v_j| = |v_f_j| (1 - s / STOP_S) falls below frac * v_max_j at s_j = STOP_S (1 - frac v_max_j / |v_f_j|)
    s_j = STOP_S * (1 - frac * v_max / np.maximum(np.abs(v_f), 1e-300))
    expected = t_f + max(0.0, s_j.max())
    got = standstill_after(hist["t"], hist["v_est"], v_max, t_f, frac)
    assert expected <= got <= expected + DT + 1e-12
    assert standstill_after(hist["t"][:-200], hist["v_est"][:-200] + 1.0, v_max, t_f) is None


def _lines(ax):
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]


def _vlines(ax):
    return sorted(
        float(ln.get_xdata()[0])
        for ln in ax.get_lines()
        if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1]
    )


def _spans(ax):
    """(x0, x1) of each axvspan (a Rectangle in data x since matplotlib 3.9, a Polygon before)."""
    out = []
    for patch in ax.patches:
        if hasattr(patch, "get_width"):
            out.append((float(patch.get_x()), float(patch.get_x() + patch.get_width())))
        else:
            xs = np.asarray(patch.get_xy())[:, 0]
            out.append((float(xs.min()), float(xs.max())))
    return out


def test_tracking_figure_draws_the_stop_ramp(stopped_run):
    from woodctl.plot import tracking_figure

    p, hist, cpu, faults, t_f, _ = stopped_run
    fig = tracking_figure(p, hist, cpu, faults=faults, stop_latency_s=0.15)
    axes = fig.axes
    assert len(axes) == 3 * p.n_joints  # no path-clock row without tau / rate
    for ax in axes:
        actual = [ln for ln in _lines(ax) if ln.get_label() in ("actual", "estimated")]
        assert len(actual) == 1 and float(actual[0].get_xdata()[-1]) == pytest.approx(hist["t"][-1])
        assert _vlines(ax) == pytest.approx([t_f, t_f + 0.15])  # fault and the report's stop
        assert _spans(ax) == [pytest.approx((t_f, t_f + 0.15))]
    # positions after the fault: the actual curve holds the stopping motion, not the plan
    pos = next(ln for ln in _lines(axes[0]) if ln.get_label() == "actual")
    y = np.asarray(pos.get_ydata())
    assert y[-1] == pytest.approx(hist["actual_counts"][-1, 0] / cpu[0])
    assert "first fault at 3.000 s" in fig._suptitle.get_text()


def test_tracking_figure_path_clock_row_and_intervals(stopped_run):
    from woodctl.plot import tracking_figure

    p, hist, cpu, _, _, _ = stopped_run
    t = hist["t"]
    rate = np.clip(1.0 - np.clip(t - 1.0, 0, None) / 0.5, 0.0, 1.0)
    tau = np.concatenate([[0.0], np.cumsum(rate[1:] * DT)]) + min(t[0], 0.0)
    fig = tracking_figure(p, hist, cpu, tau=tau, rate=rate, intervals=[(1.0, 1.5, "ramp"), (1.5, None, "hold")])
    assert len(fig.axes) == 3 * p.n_joints + 2  # the τ row and its twin axis for r
    clock, twin = fig.axes[3 * p.n_joints :]
    assert [ln.get_label() for ln in _lines(clock)] == ["τ = t (r = 1)", "path time τ"]
    assert [ln.get_label() for ln in _lines(twin)] == ["rate r = dτ/dt"]
    assert np.array_equal(_lines(twin)[0].get_ydata(), rate)
    for ax in fig.axes[:-1]:
        assert _spans(ax) == [pytest.approx((1.0, 1.5)), pytest.approx((1.5, t[-1]))]
    only_rate = tracking_figure(p, {**hist, "rate": rate}, cpu)
    assert len(only_rate.axes) == 3 * p.n_joints + 1


def test_plot_tracking_writes_a_small_png_and_nothing_else(stopped_run, tmp_path):
    from woodctl.plot import plot_tracking

    p, hist, cpu, faults, _, _ = stopped_run
    out = plot_tracking(p, hist, cpu, tmp_path / "sub" / "tracking.png", faults=faults, title="test")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert 10_000 < out.stat().st_size < 400_000
    assert sorted(x.name for x in out.parent.iterdir()) == ["tracking.png"]
    assert math.isfinite(out.stat().st_mtime)


def test_planned_along_path_is_the_chain_rule(stopped_run):
    """q(τ(t)) for τ = t - t²/(2 T0): v = q'(τ) r, a = q''(τ) r² + q'(τ) ṙ with r = 1 - t/T0, ṙ = -1/T0."""
    from woodctl.plot import planned_along_path

    p = stopped_run[0]
    T0 = 10.0
    t = np.linspace(0.0, 6.0, 601)
    tau = t - t * t / (2 * T0)
    r = 1 - t / T0
    q, qd, qdd = p.sample(tau)
    for rate in (r, None):  # given, or from numpy.gradient of τ (exact for a quadratic inside)
        tt, qq, vv, aa = planned_along_path(p, t, tau, rate)
        assert np.array_equal(tt, t) and np.allclose(qq, q, rtol=0, atol=1e-12)
        sl = slice(None) if rate is not None else slice(1, -1)
        assert np.allclose(vv[sl], (qd * r[:, None])[sl], rtol=0, atol=1e-9)
        assert np.allclose(aa[2:-2], (qdd * (r * r)[:, None] - qd / T0)[2:-2], rtol=0, atol=1e-6)
    _, q1, v1, a1 = planned_along_path(p, t, t, np.ones_like(t))
    q0, v0, a0 = p.sample(t)
    assert all(np.allclose(x, y, rtol=0, atol=1e-12) for x, y in ((q1, q0), (v1, v0), (a1, a0)))


def test_plot_convergence_draws_the_medians_with_zeros_at_the_floor():
    from woodctl.plot import plot_convergence

    it = np.arange(11)
    medians = {
        "F1": {"PSO": 10.0**-it, "GoldS-PSO": np.where(it < 5, 1.0, 0.0)},
        "F2": {"PSO": np.full(11, 3.0), "GoldS-PSO": np.full(11, 2.0)},
        "F3": {"PSO": np.ones(11), "GoldS-PSO": np.ones(11)},
        "F4": {"PSO": np.ones(11), "GoldS-PSO": np.ones(11)},
        "F5": {"PSO": np.ones(11), "GoldS-PSO": np.ones(11)},
    }
    fig = plot_convergence(medians, {"F1": "sphere"}, title="t", floor=1e-300)
    axes = fig.axes
    assert len(axes) == 8 and [ax.get_visible() for ax in axes] == [True] * 5 + [False] * 3
    assert axes[0].get_title() == "F1 (sphere)" and axes[1].get_title() == "F2"
    pso, gold = axes[0].get_lines()
    assert np.array_equal(pso.get_ydata(), 10.0**-it) and gold.get_label() == "GoldS-PSO"
    assert np.array_equal(gold.get_ydata(), np.where(it < 5, 1.0, 1e-300))
    assert axes[0].get_ylim() == pytest.approx((1e-300, 1.0))
    assert axes[2].get_ylim() == pytest.approx((1.0, 10.0))  # a flat panel spans one decade


# ---------------------------------------------------------------------------- tools/check_layout.py


def _layout():
    return _load("check_layout", ROOT / "tools" / "check_layout.py")


def test_check_layout_finds_each_rule(tmp_path):
    cl = _layout()
    pkg = tmp_path / "woodctl"
    (pkg / "bus").mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""Package."""\n')
    (pkg / "a.py").write_text('"""A (see DESIGN 3.7, docs/nothing.md)."""\nfrom . import b\n')
    (pkg / "b.py").write_text('"""B."""\nfrom .a import x\n\n\ndef f():\n    from . import c\n')
    (pkg / "c.py").write_text('"""C."""\n\n\ndef g():\n    from .b import f\n' + "    y = 1\n" * 100)
    (pkg / "bus" / "__init__.py").write_text('"""Bus."""\n')
    (pkg / "bus" / "loop.py").write_text('"""Loop."""\nimport casadi\n\n\ndef h():\n    import scipy.signal\n')
    (pkg / "plot.py").write_text('"""' + "line\n" * 21 + '"""\nimport matplotlib\n' + "z = 1\n" * 600)
    got = {(path, code, msg) for path, _, code, msg in cl.check(pkg)}
    assert ("woodctl/a.py", "R001", "points outside the repository: 'DESIGN' (use docs/)") in got
    assert ("woodctl/a.py", "R002", "points to docs/nothing.md, which does not exist") in got
    assert ("woodctl/a.py", "C001", "import cycle: woodctl.a <-> woodctl.b") in got
    assert ("woodctl/a.py", "C002", "import cycle through lazy imports: woodctl.a <-> woodctl.b <-> woodctl.c") in got
    assert ("woodctl/c.py", "L100", "function g has 102 lines (> 100)") in got
    assert ("woodctl/bus/loop.py", "I001", "imports casadi (only in woodctl/reference/)") in got
    assert ("woodctl/bus/loop.py", "I001", "imports casadi (never in woodctl/bus/)") in got
    assert ("woodctl/bus/loop.py", "I001", "imports scipy.signal (never in woodctl/bus/)") in got
    assert ("woodctl/plot.py", "L600", "module has 623 lines (> 600)") in got
    assert ("woodctl/plot.py", "L020", "module docstring has 21 lines (> 20)") in got
    assert not any(code == "I001" and path == "woodctl/plot.py" for path, code, _ in got)
    assert len(got) == 10
    assert cl.main(["--root", str(pkg)]) == 1


def test_check_layout_finds_the_protocol_layer_private_names_and_folder_sizes(tmp_path):
    """I002: sim/ and bus/ apart, cia402/ under both; P001: a private name imported or read across modules
    (a private module's public name is fine, so is a module's own); P002: a private attribute this module does
    not define, of another object (``other._m`` of its own class is fine, so is ``os._exit``); F012: a folder
    over 12 modules."""
    cl = _layout()
    pkg = tmp_path / "woodctl"
    for d in ("bus", "sim", "cia402", "many"):
        (pkg / d).mkdir(parents=True)
        (pkg / d / "__init__.py").write_text(f'"""{d}."""\n')
    (pkg / "__init__.py").write_text('"""Package."""\n')
    (pkg / "cia402" / "profile.py").write_text('"""P."""\n_HIDDEN = 1\nOPEN = 2\n\n\ndef f():\n    from ..bus import x\n')
    (pkg / "bus" / "x.py").write_text('"""X."""\nfrom ..cia402 import profile\nfrom ..cia402.profile import _HIDDEN\n'
                                     "y = profile._HIDDEN + profile.OPEN\n")
    (pkg / "bus" / "_core.py").write_text('"""Core."""\nVALUE = 1\n_mine = 2\nz = _mine\n')
    (pkg / "bus" / "z.py").write_text('"""Z."""\nimport os\nfrom ._core import VALUE\nfrom . import _core\n\n\n'
                                     "class A:\n    def g(self, other):\n        self._m = 1\n        return other._m\n\n\n"
                                     "def f(o):\n    return o._hidden, os._exit\n")
    (pkg / "sim" / "drive.py").write_text('"""D."""\nfrom ..cia402 import profile\nfrom ..bus.x import y\n')
    for k in range(12):
        (pkg / "many" / f"m{k}.py").write_text(f'"""M{k}."""\n')
    got = {(path, line, code, msg) for path, line, code, msg in cl.check(pkg)}
    assert got == {
        ("woodctl/cia402/profile.py", 7, "I002", "imports woodctl.bus.x (never in woodctl/cia402/: both stand on cia402/)"),
        ("woodctl/sim/drive.py", 3, "I002", "imports woodctl.bus.x (never in woodctl/sim/: both stand on cia402/)"),
        ("woodctl/bus/x.py", 3, "P001", "imports _HIDDEN from woodctl.cia402.profile (a private name of another module)"),
        ("woodctl/bus/x.py", 4, "P001", "reads profile._HIDDEN of woodctl.cia402.profile (a private name of another module)"),
        ("woodctl/many/", 1, "F012", "folder holds 13 modules (> 12)"),
        ("woodctl/bus/z.py", 14, "P002", "touches o._hidden (a private attribute defined elsewhere)"),
        ("woodctl/bus/x.py", 1, "C002", "import cycle through lazy imports: woodctl.bus.x <-> woodctl.cia402.profile"),
    }, got


def test_check_layout_is_quiet_on_a_clean_package(tmp_path, capsys):
    cl = _layout()
    pkg = tmp_path / "woodctl"
    (pkg / "reference").mkdir(parents=True)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "design.md").write_text("# design\n")
    (pkg / "__init__.py").write_text('"""Package: see docs/design.md §3."""\n')
    (pkg / "reference" / "__init__.py").write_text('"""Ref."""\nimport casadi\nfrom .. import spline\n')
    (pkg / "spline.py").write_text('"""Spline."""\nimport numpy\n')
    assert cl.main(["--root", str(pkg)]) == 0
    assert capsys.readouterr().out.strip() == "layout: 0 finding(s): none"


def test_every_benchmark_has_a_quick_mode():
    """CI runs ``make bench BENCH_ARGS=--quick``: a benchmark without a quick mode would be skipped unseen."""
    ra = _run_all()
    scripts = sorted((ROOT / "bench").glob("bench_*.py"))
    assert len(scripts) >= 10
    missing = [p.name for p in scripts if ra.quick_mode(p)[0] is None]
    assert missing == []


def test_sim_names_nothing_of_the_executor():
    """The simulated drives stand on woodctl/cia402/ alone: not even a comment of woodctl/sim/ points into
    woodctl/bus/ (what the protocol layer's end state is checked by: a text search, not the import graph)."""
    import re

    pat = re.compile(r"from \.\.bus|woodctl\.bus")
    hits = [f"{p.name}:{n}" for p in sorted((ROOT / "woodctl" / "sim").glob("*.py"))
            for n, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert not hits, hits
