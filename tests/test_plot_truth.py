"""``imu-testbench plot-truth``: the true attitude of a dataset or a scenario as a PNG."""

from __future__ import annotations

import io

import numpy as np
import pytest
from helpers.cli import cli

from imusim.viz.plots import DPI


def _image(path):
    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(path.read_bytes()), format="png")


@pytest.mark.slow
def test_plot_truth_of_a_dataset_and_of_its_scenario(tmp_path):
    rc, _ = cli("generate", "pitch55", "--profile", "ideal", "--seed", "1", "--out", tmp_path)
    assert rc == 0
    rc, text = cli("plot-truth", tmp_path / "pitch55.txt", "--out", tmp_path / "d.png")
    assert rc == 0 and "d.png" in text
    img = _image(tmp_path / "d.png")
    assert img.shape[:2] == (6 * DPI, 9 * DPI)  # the 9 x 6 in figure
    rc, _ = cli("plot-truth", "pitch55", "--out", tmp_path / "s.png", "--window", "4", "8")
    assert rc == 0
    assert not np.array_equal(_image(tmp_path / "s.png"), img)  # the zoom draws something else
    # never overwritten without --force
    assert cli("plot-truth", "pitch55", "--out", tmp_path / "s.png")[0] == 1
    assert cli("plot-truth", "pitch55", "--out", tmp_path / "s.png", "--force")[0] == 0


def test_plot_truth_errors_are_clean(tmp_path):
    assert cli("plot-truth", "no_such_scenario", "--out", tmp_path / "x.png")[0] == 1
    assert cli("plot-truth", tmp_path / "missing.txt", "--out", tmp_path / "x.png")[0] == 1
    assert cli("plot-truth", "pitch55", "--out", tmp_path / "x.jpg")[0] == 2
    assert cli("plot-truth", "pitch55", "--out", tmp_path / "x.png", "--window", "5", "2")[0] == 2
    assert not list(tmp_path.iterdir())
