"""A user's own ``estimators.py`` (a likely name in an estimation course) in the working folder does
not break the installed tool: the project's estimators are the subpackage ``imusim.estimators``, so a
top-level module of that name, first on ``sys.path`` in a script's or notebook's folder, is the
user's and only the user's."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_own_estimators_module_in_the_working_folder(tmp_path):
    (tmp_path / "estimators.py").write_text("def get(name):\n    return 'mine: ' + name\n")
    script = (
        "import estimators, imusim as im\n"
        "assert estimators.get('x') == 'mine: x', estimators.__file__\n"
        "run = im.simulate('static', 'ideal', duration_s=1.0)\n"
        "print(im.evaluate('madgwick', run.stream, run.truth).score.n_samples)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.split()[-1]) > 90
    proc = subprocess.run(
        [sys.executable, "-m", "imusim", "estimators"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "madgwick" in proc.stdout
