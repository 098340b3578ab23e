"""The architecture, checked: the import contracts of pyproject.toml hold (and do bite when broken), and
only the command layer talks to the terminal.

The contracts (``[tool.importlinter]`` in pyproject.toml) say that the stage packages depend one way,
cli -> lab -> viz -> analysis -> pipeline -> formats -> sensor | sim -> core, and that ``estimators``
imports nothing of ``imusim``. They are checked by import-linter, the well-kept tool for this.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI_DIR = ROOT / "imusim" / "cli"

pytest.importorskip("importlinter", reason="import-linter is in the test extras: pip install '.[test]'")


def _lint_imports(project: Path) -> subprocess.CompletedProcess:
    """Run import-linter on the tree at ``project`` (its pyproject.toml, its packages)."""
    env = dict(os.environ, PYTHONPATH=str(project))
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(no_cache=True))"
    return subprocess.run(
        [sys.executable, "-c", code], cwd=project, env=env, capture_output=True, text=True, timeout=300
    )


def test_import_contracts_are_kept():
    proc = _lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout


def _copy_tree(tmp_path: Path) -> Path:
    project = tmp_path / "project"
    project.mkdir()
    shutil.copy(ROOT / "pyproject.toml", project)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "_resources")
    # the link imusim/estimators -> ../estimators is copied as a folder: the package as installed
    shutil.copytree(ROOT / "imusim", project / "imusim", ignore=ignore)
    return project


@pytest.mark.parametrize(
    "module, line, contract",
    [
        # the core may not reach up into the command line
        ("imusim/core/types.py", "import imusim.cli", "imusim stages point one way"),
        # the sensor model and the physics are independent siblings
        ("imusim/sensor/error_model.py", "import imusim.sim.model", "imusim stages point one way"),
        # the scoring is what the studies build on, never the other way round
        (
            "imusim/analysis/scoring/scoring.py",
            "import imusim.analysis.studies.montecarlo",
            "analysis roles point one way",
        ),
        # a signal statistic does not reach into the profile fitting
        (
            "imusim/analysis/signals/allan.py",
            "import imusim.analysis.calibration.fit_profile",
            "analysis roles point one way",
        ),
        # estimators stay pure
        ("imusim/estimators/tilt.py", "import imusim.core.types", "estimators are pure algorithms"),
    ],
)
def test_breaking_a_contract_fails(tmp_path, module, line, contract):
    project = _copy_tree(tmp_path)
    target = project / module
    target.write_text(target.read_text() + f"\n{line}  # injected by the test\n")
    proc = _lint_imports(project)
    assert proc.returncode != 0, proc.stdout
    broken = proc.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, proc.stdout


def _library_modules():
    for path in sorted((ROOT / "imusim").rglob("*.py")):
        if CLI_DIR in path.parents or "_resources" in path.parts:
            continue
        yield path


def _terminal_uses(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [
                f"line {node.lineno}: import {a.name}"
                for a in node.names
                if a.name.split(".")[0] == "argparse"
            ]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "argparse":
            found.append(f"line {node.lineno}: from argparse import ...")
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id == "print":
                found.append(f"line {node.lineno}: print()")
            elif (
                isinstance(f, ast.Attribute)
                and f.attr in ("write", "writelines")
                and isinstance(f.value, ast.Attribute)
                and f.value.attr in ("stdout", "stderr")
                and isinstance(f.value.value, ast.Name)
                and f.value.value.id == "sys"
            ):
                found.append(f"line {node.lineno}: sys.{f.value.attr}.{f.attr}()")
    return found


def test_only_the_command_layer_parses_arguments_or_prints():
    offenders = {}
    for path in _library_modules():
        uses = _terminal_uses(ast.parse(path.read_text(), filename=str(path)))
        if uses:
            offenders[str(path.relative_to(ROOT))] = uses
    assert not offenders, offenders


def test_the_terminal_check_detects_what_it_looks_for():
    source = "import argparse\nimport sys\nprint('x')\nsys.stderr.write('y')\n"
    assert len(_terminal_uses(ast.parse(source))) == 3


def test_building_the_command_line_imports_no_numerical_stack():
    """Every command builds the parser of every command, so a command module's top-level
    imports are every command's start-up: scipy, numba and MuJoCo (about a second) come only
    with the command that runs (its ``run``), not with the parser."""
    code = (
        "import sys; from imusim.cli import build_parser; build_parser(); "
        "print(' '.join(m for m in ('scipy', 'numba', 'mujoco') if m in sys.modules))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "", f"building the parser imported {res.stdout.strip()}"


def _top_level_estimators_imports(tree: ast.AST) -> list[str]:
    """Imports of the top-level name ``estimators`` (not ``imusim.estimators``)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] == "estimators"]
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.split(".")[0] == "estimators"
        ):
            found.append(node.module)
        elif isinstance(node, ast.Call) and node.args and _is_importer(node.func):
            # a module name handed to an importer: import_module("estimators.x"),
            # f"estimators.{x}", the benchmarks' require_module("estimators"), ...
            arg = node.args[0]
            head = arg.values[0] if isinstance(arg, ast.JoinedStr) and arg.values else arg
            if (
                isinstance(head, ast.Constant)
                and isinstance(head.value, str)
                and _MODULE_NAME.fullmatch(head.value)
                and not head.value.endswith(".py")
            ):
                found.append(head.value)
    return found


_MODULE_NAME = re.compile(r"estimators(\.\w*)*")


def _is_importer(func: ast.AST) -> bool:
    """import_module, find_spec, __import__, and helpers named like them (``*_module``)."""
    name = getattr(func, "attr", getattr(func, "id", "")) or ""
    return name.endswith("module") or name in ("find_spec", "__import__")


def test_the_estimators_are_imported_as_imusim_estimators_only():
    """The estimators are one package, ``imusim.estimators`` (the top-level folder is linked into
    it). Imported as top-level ``estimators`` from the repository's root, their compiled kernels
    are cached by numba under the module names ``estimators.*``; an installed tool then loads
    that cache and imports ``estimators._quat_kernels``, which a user's own ``estimators.py`` in
    the working folder shadows (tests/test_name_clash.py failed so)."""
    offenders = {}
    for folder in ("imusim", "tests", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "estimators" in path.relative_to(ROOT).parts[:2] and folder == "imusim":
                continue  # the package itself (relative imports)
            uses = _top_level_estimators_imports(ast.parse(path.read_text(), filename=str(path)))
            if uses:
                offenders[str(path.relative_to(ROOT))] = uses
    assert not offenders, offenders
    assert _top_level_estimators_imports(
        ast.parse(
            "import estimators.tilt\nfrom estimators "
            "import x\nimportlib.import_module(f'estimators.{n}')\nrequire_module('estimators')\n"
            "open('estimators.py')\n"
        )
    ) == ["estimators.tilt", "estimators", "estimators.", "estimators"]
