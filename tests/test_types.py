"""The types, checked: mypy over the files that ``[tool.mypy]`` in pyproject.toml lists (the public
API and ``imusim/core``), so an annotation that the code contradicts fails the suite."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mypy", reason="mypy is in the test extras: pip install '.[test]'")


def _mypy(*args: str, cache_dir: Path) -> subprocess.CompletedProcess:
    # A cache of the run's own: two xdist workers or two checkouts never share one.
    cmd = [sys.executable, "-m", "mypy", "--cache-dir", str(cache_dir), *args]
    # MYPYPATH: imusim is read from this checkout, never from another installed copy.
    env = dict(os.environ, MYPYPATH=str(ROOT))
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_mypy_is_clean(tmp_path):
    proc = _mypy(cache_dir=tmp_path / "cache")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # The files from the config were the ones checked (10 of them when this test was written).
    assert "Success: no issues found in" in proc.stdout, proc.stdout


@pytest.mark.slow
def test_mypy_bites(tmp_path):
    bad = tmp_path / "bad.py"
    # Both errors only under the project's config: an unannotated function is checked
    # (check_untyped_defs), and the ImuStream fields' types are known from imusim.core.
    bad.write_text(
        "from imusim.core.types import ImuStream\n"
        "def f():\n"
        "    x: int = 'a'\n"
        "def g(s: ImuStream) -> str:\n"
        "    return s.t_s\n"
    )
    proc = _mypy("--config-file", str(ROOT / "pyproject.toml"), str(bad), cache_dir=tmp_path / "cache")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "bad.py:3: error" in proc.stdout and "bad.py:5: error" in proc.stdout, proc.stdout


def test_sweep_takes_a_plain_function():
    """The bug mypy found in imusim/api.py: ``sweep`` used a plain function as if it were an
    EstimatorSpec (``.name``). Pitch from an exact accelerometer (no translation) is exact, so
    the best scale of it is 1 with zero pitch error."""
    from helpers.estimators_synth import single_axis
    from scipy.spatial.transform import Rotation

    import imusim as im

    t_s = np.arange(0.0, 10.0, 0.01)
    acc_m_s2, gyro_rad_s, pitch_rad = single_axis(t_s, "pitch", amp_rad=0.5)
    q_world_sensor = Rotation.from_euler("ZXY", np.column_stack([0 * t_s, pitch_rad, 0 * t_s])).as_quat(
        scalar_first=True
    )
    stream = im.ImuStream(t_s, acc_m_s2, gyro_rad_s, source="synthetic:pitch")
    truth = im.GroundTruth(t_s, q_world_sensor)

    def acc_tilt(t_s, acc_m_s2, gyro_rad_s, scale=1.0):
        ax, ay, az = acc_m_s2.T
        pitch = scale * np.arctan2(ay, np.hypot(ax, az))
        return im.AttitudeEstimate(t_s, pitch_rad=pitch, roll_rad=np.arctan2(-ax, az))

    best = im.sweep(acc_tilt, stream, truth, "scale=0.5:1.5:3:lin", metric="pitch_rmse").best()
    assert best["scale"] == 1.0
    assert best["pitch_rmse"] < 1e-9
