"""The house rules that ruff and mypy do not check, on ``woodctl/`` (run by ``make lint``).

    .venv/bin/python tools/check_layout.py [--root woodctl] [--statistics]

One line per finding, ``path:line: CODE message``, then the count per code; exit 1 when there is one.
Codes (the rules are in docs/design.md §3.2 and §8):

- ``L100`` a function longer than 100 lines (nested functions count on their own, and in their parent)
- ``L600`` a module longer than 600 lines
- ``L020`` a module docstring longer than 20 lines
- ``C001`` an import cycle between woodctl modules (module-level imports; ``C002``: through lazy imports)
- ``I001`` a heavy import outside its place: CasADi outside woodctl/reference/, matplotlib outside
  woodctl/plot.py, CasADi / scipy / filterpy / python-control / matplotlib in woodctl/bus/
- ``I002`` sim/ and bus/ importing each other, or cia402/ or canbus/ importing either (both stand on cia402/)
- ``P001`` a private name (``_x``) of another woodctl module imported or read (``from m import _x``, ``m._x``)
- ``P002`` a private attribute (``obj._x``) of an object of another module read or set (``self``/``cls``
  aside; ``cia402/compat.py`` holds the shims for third-party private attributes)
- ``F012`` a folder holding more than 12 modules (``__init__.py`` and ``__main__.py`` count)
- ``R001`` a pointer outside the repository ("DESIGN 3.7", "issue item 5", "items 3-6", "../shared")
- ``R002`` a pointer to a file under docs/ that does not exist

Standard library only; nothing is imported from the checked package.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

MAX_FUNCTION = 100
MAX_MODULE = 600
MAX_MODULE_DOC = 20
MAX_FOLDER = 12
DOCS = re.compile(r"\bdocs/[\w./-]*\w")
OUTSIDE = re.compile(r"DESIGN(\.md)?\b|\bissue items?\b|\bitems? \d+(-\d+)?\b|\.\./shared|/work/shared")
#: (top-level package, where it may be imported: path prefixes relative to the root's parent)
PLACES: dict[str, tuple[str, ...]] = {
    "casadi": ("woodctl/reference/",),
    "matplotlib": ("woodctl/plot.py",),
}
#: never imported by these paths
BANNED: dict[str, tuple[str, ...]] = {
    "woodctl/bus/": ("casadi", "scipy", "filterpy", "control", "matplotlib"),
}
#: (path prefix, woodctl packages it never imports): the protocol layer under master and drives
APART: dict[str, tuple[str, ...]] = {
    "woodctl/sim/": ("woodctl.bus",),
    "woodctl/bus/": ("woodctl.sim",),
    "woodctl/cia402/": ("woodctl.bus", "woodctl.sim", "woodctl.canbus"),
    "woodctl/canbus/": ("woodctl.bus", "woodctl.sim"),
}


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(tree: ast.Module, mod: str, is_pkg: bool, known: set[str]) -> Iterator[tuple[int, str]]:
    """(line, what) for every private name of another woodctl module that ``tree`` imports or reads.

    ``from m import _x`` (``m`` a woodctl module, ``m._x`` not a module of its own) and ``a._x`` where
    ``a`` is a name this module bound to a woodctl module by an import.
    """
    bound: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = _resolve(mod, is_pkg, node)
            if target not in known:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in known:
                    bound[alias.asname or alias.name] = sub
                elif _private(alias.name) and target != mod:
                    yield node.lineno, f"imports {alias.name} from {target}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in known and alias.asname:
                    bound[alias.asname] = alias.name
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in bound
            and _private(node.attr)
            and f"{bound[node.value.id]}.{node.attr}" not in known
        ):
            yield node.lineno, f"reads {node.value.id}.{node.attr} of {bound[node.value.id]}"


#: modules allowed to touch private attributes of other packages' objects (third-party shims)
SHIMS = ("woodctl/cia402/compat.py",)


def own_privates(tree: ast.Module) -> set[str]:
    """Private names this module defines: functions, classes, class attributes, ``self._x`` assignments."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and _private(node.name):
            out.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and _private(node.attr):
            if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                out.add(node.attr)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                if isinstance(t, ast.Name) and _private(t.id):
                    out.add(t.id)
    return out


def private_attributes(tree: ast.Module) -> Iterator[tuple[int, str]]:
    """(line, what) for every ``obj._x`` whose ``_x`` this module does not define (``obj`` not self/cls)."""
    own = own_privates(tree)
    modules = {
        a.asname or a.name.split(".")[0]
        for n in ast.walk(tree)
        if isinstance(n, (ast.Import, ast.ImportFrom))
        for a in n.names
    }  # a module's private name is P001's
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and _private(node.attr)) or node.attr in own:
            continue
        base = node.value
        if isinstance(base, ast.Name) and (base.id in ("self", "cls") or base.id in modules):
            continue
        if isinstance(base, ast.Call) and isinstance(base.func, ast.Name) and base.func.id == "super":
            continue
        yield node.lineno, f"touches {ast.unparse(base)}.{node.attr}"


def folder_sizes(files: list[Path], base: Path) -> Iterator[tuple[str, int, str, str]]:
    """A finding for every folder holding more than ``MAX_FOLDER`` modules."""
    per = Counter(p.parent.relative_to(base).as_posix() for p in files)
    for folder, n in sorted(per.items()):
        if n > MAX_FOLDER:
            yield folder + "/", 1, "F012", f"folder holds {n} modules (> {MAX_FOLDER})"


def module_name(path: Path, base: Path) -> str:
    """Dotted module name of ``path`` (``base`` is the folder that holds the package)."""
    parts = list(path.relative_to(base).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    parts = mod.split(".")
    keep = len(parts) - node.level + (1 if is_pkg else 0)
    base = ".".join(parts[:keep])
    return f"{base}.{node.module}" if node.module else base


def imports(tree: ast.Module, mod: str, is_pkg: bool, known: set[str]) -> Iterator[tuple[str, int, bool]]:
    """(imported module, line, lazy) for every import in ``tree``; ``from pkg import name`` resolves to
    ``pkg.name`` when that is a known module."""
    top_level = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        lazy = id(node) not in top_level
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, lazy
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(mod, is_pkg, node)
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (sub if sub in known else target), node.lineno, lazy


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif w not in index:
                index[w] = low[w] = counter
                counter += 1
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph.get(w, ())))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out


def check(root: Path) -> list[tuple[str, int, str, str]]:
    """Every finding under ``root`` (a package folder) as (path, line, code, message)."""
    base = root.resolve().parent
    files = sorted(p for p in root.resolve().rglob("*.py") if "__pycache__" not in p.parts)
    found: list[tuple[str, int, str, str]] = list(folder_sizes(files, base))
    trees = {p: ast.parse(p.read_text(encoding="utf-8"), filename=str(p)) for p in files}
    names = {p: module_name(p, base) for p in files}
    known = set(names.values())
    eager: dict[str, set[str]] = {m: set() for m in known}
    every: dict[str, set[str]] = {m: set() for m in known}
    for p, tree in trees.items():
        rel = p.relative_to(base).as_posix()
        src = p.read_text(encoding="utf-8")
        n_lines = len(src.splitlines())
        if n_lines > MAX_MODULE:
            found.append((rel, 1, "L600", f"module has {n_lines} lines (> {MAX_MODULE})"))
        doc = ast.get_docstring(tree, clean=False)
        if doc is not None and len(doc.strip().splitlines()) > MAX_MODULE_DOC:
            found.append(
                (rel, 1, "L020", f"module docstring has {len(doc.strip().splitlines())} lines (> {MAX_MODULE_DOC})")
            )
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION:
                    found.append(
                        (rel, node.lineno, "L100", f"function {node.name} has {length} lines (> {MAX_FUNCTION})")
                    )
        for i, text in enumerate(src.splitlines(), 1):
            m = OUTSIDE.search(text)
            if m:
                found.append((rel, i, "R001", f"points outside the repository: {m.group(0)!r} (use docs/)"))
            for d in DOCS.findall(text):
                if not (base / d).exists():
                    found.append((rel, i, "R002", f"points to {d}, which does not exist"))
        mod = names[p]
        for line, what in private_uses(tree, mod, p.name == "__init__.py", known):
            found.append((rel, line, "P001", f"{what} (a private name of another module)"))
        if rel not in SHIMS:
            for line, what in private_attributes(tree):
                found.append((rel, line, "P002", f"{what} (a private attribute defined elsewhere)"))
        for target, line, lazy in imports(tree, mod, p.name == "__init__.py", known):
            top = target.split(".")[0]
            allowed = PLACES.get(top)
            if allowed is not None and not rel.startswith(allowed):
                found.append((rel, line, "I001", f"imports {target} (only in {', '.join(allowed)})"))
            for prefix, banned in BANNED.items():
                if rel.startswith(prefix) and top in banned:
                    found.append((rel, line, "I001", f"imports {target} (never in {prefix})"))
            for prefix, apart in APART.items():
                if rel.startswith(prefix) and any(target == a or target.startswith(a + ".") for a in apart):
                    found.append((rel, line, "I002", f"imports {target} (never in {prefix}: both stand on cia402/)"))
            if target in known and target != mod and not mod.startswith(target + "."):
                every[mod].add(target)
                if not lazy:
                    eager[mod].add(target)
    eager_cycles = _cycles(eager)
    for comp in eager_cycles:
        found.append((comp[0].replace(".", "/") + ".py", 1, "C001", "import cycle: " + " <-> ".join(comp)))
    for comp in _cycles(every):
        if comp not in eager_cycles:
            found.append(
                (
                    comp[0].replace(".", "/") + ".py",
                    1,
                    "C002",
                    "import cycle through lazy imports: " + " <-> ".join(comp),
                )
            )
    return sorted(set(found), key=lambda f: (f[0], f[1], f[2], f[3]))


def main(argv: list[str] | None = None) -> int:
    """Print the findings; 1 when there is one."""
    ap = argparse.ArgumentParser(prog="tools/check_layout.py", description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1] / "woodctl"))
    ap.add_argument("--statistics", action="store_true", help="only the count per code and per file")
    ns = ap.parse_args(argv)
    found = check(Path(ns.root))
    if ns.statistics:
        for (path, code), n in sorted(Counter((f[0], f[2]) for f in found).items()):
            print(f"{n:4d}  {code}  {path}")
    else:
        for path, line, code, msg in found:
            print(f"{path}:{line}: {code} {msg}")
    counts = Counter(f[2] for f in found)
    summary = ", ".join(f"{code} {n}" for code, n in sorted(counts.items())) or "none"
    print(f"layout: {len(found)} finding(s): {summary}", file=sys.stderr if found else sys.stdout)
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
