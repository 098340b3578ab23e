"""The documentation's examples run: every ``>>>`` example of the public modules and every Python
block of docs/library.md (the tour) and the README (a failing example is a failing test, so the docs
cannot drift)."""

from __future__ import annotations

import doctest
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PUBLIC_MODULES = [
    "imusim",
    "imusim.api",
    "imusim.analysis.scoring.evaluate",
    "imusim.formats.recording",
    "imusim.formats.csv_imu",
]


@pytest.mark.slow
@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name) if t.examples]
    assert tests, f"{name} has no examples"
    for t in tests:
        runner.run(t)
    assert runner.failures == 0, f"{runner.failures} failing example(s) in {name}"


def _python_blocks(md: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", md.read_text(), flags=re.S)


_BLOCKS = [
    (page, i) for page in ("docs/library.md", "README.md") for i in range(len(_python_blocks(ROOT / page)))
]


@pytest.mark.parametrize("page, index", _BLOCKS)
def test_python_blocks_of_the_docs_run(page, index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = _python_blocks(ROOT / page)[index]
    # run as a script: a block guarded by `if __name__ == "__main__"` (a process pool) runs too
    exec(compile(code, f"{page} block {index + 1}", "exec"), {"__name__": "__main__"})
