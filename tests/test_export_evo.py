"""The EuRoC export as real clients read it: evo (the trajectory tool SLAM users evaluate with)
checks the ground truth and reports its speeds; they must be the flight's, not the host clock's
jitter differentiated."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers.cli import cli


def _evo_traj() -> str:
    pytest.importorskip("evo", reason="evo is in the test extras: pip install '.[test]'")
    exe = Path(sys.executable).with_name("evo_traj")
    found = str(exe) if exe.exists() else shutil.which("evo_traj")
    if found is None:
        pytest.skip("evo_traj is not on PATH")
    return found


@pytest.mark.slow
def test_evo_full_check_passes_and_speeds_are_the_flights(tmp_path):
    evo_traj = _evo_traj()
    out = tmp_path / "out"
    assert (
        cli("generate", "figure8", "--profile", "razor", "--seed", "1", "--duration", "15", "--out", out)[0]
        == 0
    )
    assert cli("export", out / "figure8.txt", "--format", "euroc", "--out", tmp_path / "eu")[0] == 0
    gt = tmp_path / "eu" / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    proc = subprocess.run(
        [evo_traj, "euroc", str(gt), "--full_check", "--no_warnings"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    for check in ("SE(3) conform\tyes", "quaternions\tok", "timestamps\tok"):
        assert check in text, text
    v_max_evo = float(re.search(r"v_max \(m/s\)\s+([0-9.eE+-]+)", text).group(1))
    # the truth's own velocity, written by the simulator (not differentiated)
    vel = np.loadtxt(gt, delimiter=",", skiprows=1)[:, 8:11]
    v_max_truth = float(np.max(np.linalg.norm(vel, axis=1)))
    assert v_max_evo == pytest.approx(v_max_truth, rel=0.05)
