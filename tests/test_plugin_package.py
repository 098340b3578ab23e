"""A plugin package, built and installed into a temporary venv, found through its entry point by
that venv's installed ``imu-testbench`` command (issue 14, "Your own estimator").

How the venv is made, and why: a venv of its own with the whole dependency set (MuJoCo, numba,
scipy, matplotlib ...) installed from pip's cache takes minutes here, far over a test's budget.
``--system-site-packages`` does not help either: a venv made from /work/main/.venv's interpreter
gets the *base* interpreter's site-packages, which hold none of the dependencies. So the temporary
venv is made ``--without-pip``, a ``.pth`` file puts the running interpreter's site-packages
(where the dependencies are) *after* its own, and pip (this interpreter's, ``--python``) installs
into it, with ``--no-deps``, a wheel of this checkout and the plugin package. The command under test
is the venv's own console script, run without PYTHONPATH, and imports imusim and the plugin from
the venv (checked). ``--ignore-installed`` keeps pip from touching the imu-testbench that the
``.pth`` makes visible (the development one).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PLUGIN_PYPROJECT = """
[build-system]
requires = ["hatchling>=1.18"]
build-backend = "hatchling.build"

[project]
name = "myplugin"
version = "0.1"

[project.entry-points."imu_testbench.estimators"]
myfilter = "myplugin:myfilter"
plainfilter = "myplugin:plain"
madgwick = "myplugin:myfilter"
broken = "myplugin:not_there"
"""

PLUGIN_CODE = '''
"""A user's filter package: the accelerometer's tilt, scaled by a gain."""
import numpy as np
from imusim.estimators.registry import AttitudeEstimate, Param, estimator


def _tilt(t_s, acc_m_s2, gain):
    a = np.asarray(acc_m_s2)
    return AttitudeEstimate(np.asarray(t_s),
                            pitch_rad=gain * np.arctan2(a[:, 1], np.hypot(a[:, 0], a[:, 2])),
                            roll_rad=gain * np.arctan2(-a[:, 0], a[:, 2]))


@estimator("myfilter", "scaled accelerometer tilt",
           params=(Param("gain", 1.0, "rad/rad", "scale of the tilt"),), outputs=("pitch", "roll"))
def myfilter(t_s, acc_m_s2, gyro_rad_s, gain=1.0):
    return _tilt(t_s, acc_m_s2, gain)


def plain(t_s, acc_m_s2, gyro_rad_s, gain=1.0):
    """The same, as a plain function."""
    return _tilt(t_s, acc_m_s2, gain)
'''


def _run(cmd, **kw):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, **kw)


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("plugvenv")
    pkg = tmp / "myplugin"
    (pkg / "myplugin").mkdir(parents=True)
    (pkg / "pyproject.toml").write_text(PLUGIN_PYPROJECT)
    (pkg / "myplugin" / "__init__.py").write_text(PLUGIN_CODE)
    env_dir = tmp / "venv"
    res = _run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)])
    assert res.returncode == 0, res.stderr
    py = env_dir / "bin" / "python"
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    Path(purelib.stdout.strip(), "_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    res = _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "--quiet",
            "--no-deps",
            "--ignore-installed",
            str(ROOT),
            str(pkg),
        ]
    )
    if res.returncode != 0 and "hatchling" in res.stderr and "satisfies" in res.stderr:
        pytest.skip(f"pip cannot get the build backend hatchling (offline?): {res.stderr[-300:]}")
    assert res.returncode == 0, res.stderr
    where = _run(
        [str(py), "-c", "import imusim, myplugin; print(imusim.__file__); print(myplugin.__file__)"], cwd=tmp
    )
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(env_dir)) for line in where.stdout.split()), where.stdout
    return env_dir


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    out = tmp_path_factory.mktemp("plugds")
    generate(load_scenario("pitch55").with_duration(3.0), "razor", seed=2, out_dir=out)
    return out / "pitch55.txt"


@pytest.mark.slow
def test_installed_command_lists_the_plugin(venv, tmp_path):
    res = _run([str(venv / "bin" / "imu-testbench"), "estimators"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    block = out[out.index("myfilter  [pitch, roll]") :]
    assert "plugin (myplugin: myplugin:myfilter)" in block.splitlines()[0]
    assert "scaled accelerometer tilt" in block
    assert "-p gain = 1.0        [rad/rad]  scale of the tilt" in block
    assert "plainfilter  [yaw, pitch, roll, quaternion]" in out
    assert "madgwick  [quaternion]\n" in out  # the built-in is still listed as such
    # the clash and the broken entry point are reported, not silently dropped or shadowing
    assert (
        "name clash: 'madgwick' is a built-in and also the plugin 'madgwick = "
        "myplugin:myfilter' of distribution 'myplugin'" in res.stderr
    )
    assert "plugin 'broken = myplugin:not_there'" in res.stderr
    assert "has no attribute 'not_there'" in res.stderr


@pytest.mark.slow
def test_installed_command_scores_with_the_plugin(venv, dataset, tmp_path):
    cli = str(venv / "bin" / "imu-testbench")
    res = _run([cli, "score", str(dataset), "-e", "myfilter", "-p", "gain=2", "--json"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["estimator"] == "myfilter"
    assert doc["params"] == {"gain": 2.0}  # coerced to the Param's float default type
    # the numbers of the same function run here on the same files
    import importlib.util

    from imusim.analysis.scoring.evaluate import evaluate
    from imusim.formats.dataset import read_truth_csv
    from imusim.formats.readers import read_imu_file

    path = tmp_path / "myplugin_here.py"
    path.write_text(PLUGIN_CODE)
    spec = importlib.util.spec_from_file_location("myplugin_here", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    here = evaluate(
        mod.plain,
        read_imu_file(dataset),
        read_truth_csv(dataset.with_name("pitch55.truth.csv")),
        params={"gain": 2.0},
    )
    assert doc["rmse_deg"] == json.loads(json.dumps(here.score.to_dict()["rmse_deg"]))

    clash = _run([cli, "score", str(dataset), "-e", "madgwick"], cwd=tmp_path)
    assert clash.returncode == 1
    assert "name clash" in clash.stderr and "-e myplugin:myfilter" in clash.stderr
    assert "Traceback" not in clash.stderr
