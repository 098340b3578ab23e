"""No import circles among the modules of ``imusim``.

The graph has one node per module (a package is its ``__init__``) and an edge for every import
statement that can run: at module level and inside functions alike, ``from . import x`` and
``from .. import y`` resolved against the importing module's package. A function-local import
that closes a circle still ties the modules together (neither can be understood, tested or moved
without the other), so it counts. Left out, because they never make the import happen:

- imports under ``if TYPE_CHECKING:`` (never executed);
- a module naming its own enclosing package (``from imusim import __version__`` inside
  ``imusim.pipeline.generate``): Python has initialised every enclosing package before the
  module's code runs, so the package is not loaded because of it.

A circle is a strongly connected component of more than one module (or a module importing
itself); the test names each with the edges that make it.
"""

from __future__ import annotations

import ast
import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def module_files(root: Path, package: str = "imusim") -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``root / package`` (links followed:
    ``imusim/estimators`` is one)."""
    out = {}
    base = root / package
    for folder, dirs, files in os.walk(base, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        rel = Path(folder).relative_to(root)
        for f in sorted(files):
            if not f.endswith(".py"):
                continue
            parts = list(rel.parts) + ([] if f == "__init__.py" else [f[:-3]])
            out[".".join(parts)] = Path(folder) / f
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST):
    """Every Import / ImportFrom node that can execute (not under ``if TYPE_CHECKING:``)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _known(name: str, modules) -> str | None:
    """The longest prefix of ``name`` that is one of ``modules``."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        cand = ".".join(parts[:i])
        if cand in modules:
            return cand
    return None


def import_targets(module: str, path: Path, modules) -> set[str]:
    """The modules of ``modules`` that ``module`` (its file ``path``) imports."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in _imports(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            if node.level:
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([node.module] if node.module else []))
            else:
                base = node.module
            # ``from pkg import sub`` imports the submodule when there is one, else a name of pkg
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        for name in names:
            target = _known(name, modules)
            if target is None:
                continue
            if module == target or module.startswith(target + "."):
                continue  # its own enclosing package: initialised before the module runs
            out.add(target)
    return out


def module_graph(root: Path, package: str = "imusim") -> dict[str, set[str]]:
    """Module -> the set of modules it imports (see the module docstring)."""
    files = module_files(root, package)
    return {m: import_targets(m, p, files) for m, p in files.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of ``graph`` (iteratively: no recursion limit),
    each sorted; only the circles: more than one node, or a node with an edge to itself."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1 or node in graph.get(node, ()):
                    out.append(sorted(comp))
    return sorted(out)


def describe(graph: dict[str, set[str]], comp: list[str]) -> str:
    members = set(comp)
    edges = [f"{a} -> {b}" for a in comp for b in sorted(graph[a]) if b in members]
    return f"{{{', '.join(comp)}}}: " + "; ".join(edges)


def test_no_import_circles_in_imusim():
    graph = module_graph(ROOT)
    assert "imusim.sim.scenario" in graph and "imusim.estimators.madgwick" in graph
    circles = strongly_connected(graph)
    assert not circles, "import circles:\n" + "\n".join(describe(graph, c) for c in circles)


def test_the_sim_circle_stays_open():
    """The circle scenario -> replay -> simulate -> flight_plan -> scenario was closed by a
    function-local import in replay; the dispatcher lives in its own module now."""
    graph = module_graph(ROOT)
    assert "imusim.sim.simulate" not in graph["imusim.sim.replay"]
    assert graph["imusim.sim.runner"] >= {"imusim.sim.replay", "imusim.sim.simulate"}


def test_the_analysis_circle_stays_open():
    """kalman_theory -> montecarlo -> sweep -> kalman_theory was closed by function-local
    imports: the physics cache moved to the pipeline, white_noise_only beside the profile."""
    graph = module_graph(ROOT)
    theory = graph["imusim.analysis.studies.kalman_theory"]
    assert "imusim.analysis.studies.montecarlo" not in theory
    assert not any(m.startswith("imusim.analysis.studies.sweep") for m in theory)


def test_components_of_a_synthetic_graph():
    graph = {
        "a": {"b"},
        "b": {"c"},
        "c": {"a", "d"},
        "d": {"e"},
        "e": set(),
        "f": {"f"},
        "g": {"d"},
        "h": {"i"},
        "i": {"h"},
    }
    assert strongly_connected(graph) == [["a", "b", "c"], ["f"], ["h", "i"]]
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_relative_imports_resolve(tmp_path):
    pkg = tmp_path / "p"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "top.py").write_text("X = 1\n")
    (pkg / "sub" / "__init__.py").write_text("from . import leaf\n")
    (pkg / "sub" / "leaf.py").write_text("def f():\n    from ..top import X\n    from . import other\n")
    (pkg / "sub" / "other.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from p.top import X\nfrom p import top\n"
    )
    graph = module_graph(tmp_path, "p")
    assert graph["p.sub"] == {"p.sub.leaf"}
    assert graph["p.sub.leaf"] == {"p.top", "p.sub.other"}
    assert graph["p.sub.other"] == {"p.top"}  # the TYPE_CHECKING import is not an edge


@pytest.mark.parametrize(
    "where, text",
    [
        ("imusim/sim/replay.py", "\n\ndef _closes():\n    from imusim.sim.scenario import Scenario\n"),
        ("imusim/sim/health.py", "\nfrom .controller import WORK_WIDTH  # noqa\n"),
    ],
)
def test_an_injected_circle_is_found(tmp_path, where, text):
    """A copy of imusim/sim with one import added, function-local or relative: the circle is
    reported with its modules."""
    shutil.copytree(ROOT / "imusim" / "sim", tmp_path / "imusim" / "sim")
    (tmp_path / "imusim" / "__init__.py").write_text("")
    with (tmp_path / "imusim" / where.split("/", 1)[1]).open("a") as f:
        f.write(text)
    graph = module_graph(tmp_path)
    before = strongly_connected(module_graph(ROOT))
    circles = [c for c in strongly_connected(graph) if c not in before]
    assert len(circles) == 1
    assert where.replace("/", ".")[: -len(".py")] in circles[0]
