"""`imu-testbench lab`: one run on the real recordings and their twins (the report, its numbers)."""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest

from imusim.lab import analyses as lab
from imusim.sensor.profile import load_profile
from helpers.cli import cli


# Every test reads the one lab run of the module fixture (about 40 s of CPU).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def report(tmp_path_factory, request):
    from imusim.core.paths import razor_data_dir

    real = razor_data_dir()
    if not all((real / f).is_file() for f in lab.REAL_RAZOR_FILES.values()):
        pytest.skip(f"real Razor recordings not found in {real}")
    out = tmp_path_factory.mktemp("lab") / "lab_report"
    rc, text = cli("lab", "--real", real, "--out", out)
    assert rc == 0, text
    return out, json.loads((out / "metrics.json").read_text())


def test_report_is_self_contained_with_all_figures(report):
    out, m = report
    html = (out / "report.html").read_text()
    for n in range(1, 9):
        assert f"Fig. {n}" in html or f"Figure {n}" in html
    imgs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    pngs = sorted(out.glob("fig*.png"))
    assert len(imgs) == len(pngs) >= 9
    for b64 in imgs:
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'src="http' not in html and "<script" not in html  # nothing fetched from elsewhere
    for fig in ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8"):
        assert m[fig]["real"] is not None and m[fig]["twin"] is not None
    # the run time is reported (metrics.json) and measured by the benchmark, never asserted
    assert m["runtime_s"] > 0.0
    # never overwritten without --force
    assert cli("lab", "--out", out)[0] == 1


def test_real_recordings_reproduce_design_facts(report):
    _, m = report
    # docs/conventions.md, "The real recordings": plateau -55.85, static drift of gyro_z +2.670 deg, yaw hold -90.31
    assert m["fig1"]["real"]["plateaus"][0]["acc_deg"] == pytest.approx(-55.85, abs=0.3)
    assert m["fig6"]["real"]["none_end_z_deg"] == pytest.approx(2.670, abs=0.01)
    assert m["fig5"]["real"]["debiased_hold_deg"] == pytest.approx(-90.31, abs=0.3)
    noise = m["fig3"]["real"]
    assert noise["pitch_mean_deg"] == pytest.approx(2.44, abs=0.05)
    assert noise["pitch_std_deg"] == pytest.approx(0.39, abs=0.03)


def test_twins_look_like_the_recordings(report):
    _, m = report
    # the twin's accelerometer shows the recorded plateau; its truth is the smaller true angle
    p = m["fig1"]["twin"]["plateaus"][0]
    assert p["acc_deg"] == pytest.approx(m["fig1"]["real"]["plateaus"][0]["acc_deg"], abs=1.0)
    prof = load_profile("razor")
    expect = lab.acc_tilt_deg_of_true(prof, p["truth_deg"], 0.0)[0]
    assert p["acc_deg"] == pytest.approx(expect, abs=0.5)
    assert abs(p["truth_deg"]) < abs(p["acc_deg"])
    assert m["fig3"]["twin"]["pitch_std_deg"] == pytest.approx(m["fig3"]["real"]["pitch_std_deg"], rel=0.1)
    assert m["fig6"]["twin"]["none_end_z_deg"] == pytest.approx(2.670, rel=0.1)


def test_lowpass_lag_and_the_lab_normalisation(report):
    _, m = report
    for kind in ("real", "twin"):
        rows = {r["name"]: r for r in m["fig4"][kind]["filters"]}
        for fc in ("10", "3"):
            ok, bad = rows[f"{fc}Hz_correct"], rows[f"{fc}Hz_lab"]
            assert bad["effective_cutoff_hz"] == pytest.approx(ok["effective_cutoff_hz"] / 4)
            # the measured lag is the filter's low-frequency group delay (within 10 ms)
            assert abs(ok["lag_ms"] - ok["group_delay_ms"]) < 10
            assert abs(bad["lag_ms"] - bad["group_delay_ms"]) < 15
            assert bad["lag_ms"] > 3 * ok["lag_ms"]


def test_kalman_question_answered_with_numbers(report):
    _, m = report
    for kind in ("real", "twin"):
        q = m["question"][kind]
        b = q["gyro_x_bias_rad_s"]
        for r in q["settings"]:
            # output depends on the ratio only (after the start transient)
            assert r["same_ratio_10x_smaller_maxdiff_deg"] < 0.2
            # plateau offset from the accelerometer = gyro bias x time constant (within 30 %,
            # the slowest setting has not fully settled on the 2 s plateau)
            assert r["lab_offset_from_acc_deg"] == pytest.approx(math.degrees(b) * r["tau_s"], rel=0.3)
            # removing the bias removes the offset where the 2 s plateau lasts > 5 tau
            if r["tau_s"] < 0.4:
                assert abs(r["debiased_plateau_deg"] - q["acc_plateau_deg"]) < 0.3
        taus = [r["tau_s"] for r in q["settings"]]
        ratios = [r["ratio_per_s"] for r in q["settings"]]
        assert np.all(np.diff(np.array(taus)[np.argsort(ratios)]) < 0)  # more ratio, less lag
    # on the twin the truth shows that the accelerometer itself is scaled by the profile
    tq = m["question"]["twin"]
    assert tq["acc_plateau_deg"] / tq["truth_plateau_deg"] > 1.1


def test_sweep_best_point_shift(report):
    _, m = report
    by = {s["label"]: s for s in m["sweep_best_point_shift"]}
    bias = by["+ gyro turn-on bias"]
    white = by["white noise only"]
    # a gyro bias makes the best filter trust the accelerometer more (faster, larger ratio)
    assert bias["best_ratio_per_s"] > 10 * white["best_ratio_per_s"]
    # scale errors of the accelerometer make it trust the gyro more (slower, smaller ratio)
    scale = by["+ acc scale and bias"]
    assert scale["best_ratio_per_s"] < white["best_ratio_per_s"] / 10
    assert by["full razor profile"]["best"]["pitch_rmse"] > 10 * white["best"]["pitch_rmse"]


def test_run_lab_as_a_library_without_the_recordings(report, tmp_path, monkeypatch):
    """run_lab without real recordings: typed results, twin numbers equal to the full run's, and
    a report that says how to point the lab at the recordings."""
    from imusim.analysis.studies.montecarlo import dumps
    from imusim.lab import report as lab_report
    from imusim.lab.results import KalmanQuestion, TiltFigure
    from imusim.lab.run import run_lab

    _, full = report
    monkeypatch.setenv("IMU_TESTBENCH_DATA", str(tmp_path / "no_data"))
    res = run_lab(tmp_path / "out")
    assert res.real_found == [] and res.real_missing == list(lab.KEYS)
    assert isinstance(res.fig1.twin, TiltFigure) and res.fig1.real is None
    assert isinstance(res.question.twin, KalmanQuestion)
    doc = json.loads(dumps(res.metrics()))
    for key in ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "question"):
        assert doc[key]["real"] is None
        assert doc[key]["twin"] == full[key]["twin"]  # the twins do not depend on the recordings
    assert doc["sweep_best_point_shift"] == full["sweep_best_point_shift"]
    rep = lab_report.build(res)
    assert "--real DIR" in rep.html and "IMU_TESTBENCH_DATA" in rep.html
    assert "<nav><h2>Contents</h2>" in rep.html
    numbers = re.findall(r"<figcaption><b>Figure (\w+)\.</b>", rep.html)
    assert (
        numbers
        == [f.number for f in rep.figures]
        == ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10a", "10b", "10c", "10d"]
    )
    assert ".png" not in "".join(re.findall(r"<figcaption>(.*?)</figcaption>", rep.html))
