"""The planning side's house rules: no import cycles, one-way module boundaries, the public API, sizes.

References: the rules of docs/design.md, section 3 (imports form a DAG: trajectory <- planner ->
{timing, swarm, reference} -> spline; spline, timing, swarm and trajectory import only numpy and the
standard library besides lower woodctl modules; CasADi only in woodctl/reference/, matplotlib only in
woodctl/plot.py; reference never imports trajectory or planner), checked on the source (AST, lazy
imports inside functions included) with the parser of tools/check_layout.py.
"""

from __future__ import annotations

import ast
import importlib.util
import inspect
import pathlib
import pydoc
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "woodctl"


@pytest.fixture(scope="module")
def layout():
    spec = importlib.util.spec_from_file_location("check_layout", ROOT / "tools" / "check_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def graph(layout):
    """{module: [(imported module, lazy)]} for every module under woodctl/."""
    files = sorted(PKG.rglob("*.py"))
    names = {layout.module_name(f, ROOT): f for f in files}
    known = set(names)
    out = {}
    for mod, f in names.items():
        tree = ast.parse(f.read_text())
        out[mod] = [(name, lazy) for name, _, lazy in layout.imports(tree, mod, f.name == "__init__.py", known)]
    return out


def test_public_api():
    import woodctl
    from woodctl import Plan, load_task, plan  # noqa: F401

    params = list(inspect.signature(woodctl.plan).parameters)
    assert params[:5] == ["task", "method", "mode", "seed", "times"] and "patience" in params
    assert inspect.isfunction(woodctl.plan) and inspect.isclass(woodctl.Plan)
    assert "class Plan" in pydoc.render_doc(woodctl.Plan, renderer=pydoc.plaintext)
    assert "plan(task: " in pydoc.render_doc(woodctl.plan, renderer=pydoc.plaintext)


def test_no_import_cycle_eager_or_lazy(graph, layout):
    # a submodule importing its own package is not an edge (Python has the package first)
    edges = {m: {n for n, _ in deps if n in graph and n != m and not m.startswith(n + ".")}
             for m, deps in graph.items()}
    cycles = layout._cycles(edges)
    assert cycles == [], cycles


def _woodctl(deps):
    return {n for n, _ in deps if n.split(".")[0] == "woodctl"}


def _outside(deps):
    return {n.split(".")[0] for n, _ in deps if n.split(".")[0] != "woodctl"}


LOWER = {
    "woodctl.spline": {"woodctl.errors", "woodctl.base.tolerance"},
    "woodctl.swarm": {"woodctl.errors", "woodctl.base.methods"},
    "woodctl.timing": {"woodctl.errors", "woodctl.base.methods", "woodctl.base.tolerance"},
    "woodctl.trajectory": {"woodctl.errors", "woodctl.base.methods", "woodctl.base.tolerance", "woodctl.base.outputs", "woodctl.base.inputs",
                           "woodctl.planchecks"},
    "woodctl.planchecks": {"woodctl.errors"},
}


@pytest.mark.parametrize("layer", sorted(LOWER))
def test_numpy_layers_import_only_numpy_and_lower_modules(graph, layer):
    mods = [m for m in graph if m == layer or m.startswith(layer + ".")]
    assert mods
    allowed_pkg = {"woodctl.spline"} if layer in ("woodctl.timing", "woodctl.trajectory") else set()
    for m in mods:
        for n in _woodctl(graph[m]):
            ok = (n == layer or n.startswith(layer + ".") or n in LOWER[layer]
                  or any(n == p or n.startswith(p + ".") for p in allowed_pkg))
            assert ok, f"{m} imports {n}"
        extra = _outside(graph[m]) - {"numpy"} - set(sys.stdlib_module_names) - {"__future__"}
        assert not extra, f"{m} imports {extra}"


def test_heavy_imports_stay_in_their_place(graph):
    for m, deps in graph.items():
        tops = _outside(deps)
        if "casadi" in tops:
            assert m.startswith("woodctl.reference"), m
        if "matplotlib" in tops:
            assert m == "woodctl.plot", m


def test_reference_returns_data_and_never_imports_the_plan_side(graph):
    for m, deps in graph.items():
        if m.startswith("woodctl.reference"):
            bad = {n for n in _woodctl(deps) if n.split(".")[1] in ("trajectory", "planner", "timing", "swarm")}
            assert not bad, f"{m} imports {bad}"


#: Files the planning engineer owns (their sizes and docstrings are checked here; make lint checks all).
PLANNING = ["__init__.py", "planner.py", "trajectory.py", "timing.py", "task.py", "robot.py", "errors.py",
            "base/tolerance.py", "base/methods.py", "base/outputs.py", "base/inputs.py", "reference/ipopt353.py",
            "reference/ipopt353_exact.py", "commands/plan.py", "commands/verify.py", "commands/plot.py",
            "commands/bench.py", "commands/_common.py", "cli.py"]


def test_planning_modules_are_small_and_point_inside(layout):
    findings = layout.check(PKG)
    mine = [f for f in findings
            if any(f[0].endswith("woodctl/" + p) for p in PLANNING)
            or f[0].startswith(("woodctl/spline/", "woodctl/swarm/"))]
    assert mine == []
