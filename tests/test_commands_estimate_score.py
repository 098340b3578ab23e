"""`estimators`, `estimate` and `score`: the command line on real and synthetic files.

Reference values come from physics (the tilt equations applied to the exact specific force), from
the Razor format (1 count = 4 mg quantisation) and from docs/conventions.md; nothing is typed in from a run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim import estimators
from imusim.formats.dataset import read_truth_csv
from imusim.formats.razor import ACC_M_S2_PER_COUNT
from imusim.core.types import ImuStream
from helpers.cli import cli

G = 9.81  # the simulation's gravity (models/, ModelSettings default)


@pytest.fixture(scope="module")
def ideal_pitch(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ideal")
    assert cli("generate", "pitch55", "--profile", "ideal", "--out", out)[0] == 0
    return out / "pitch55.txt"


def test_estimators_lists_every_registered_estimator_with_units():
    rc, text = cli("estimators", "--json")
    assert rc == 0
    items = json.loads(text)
    assert [e["name"] for e in items] == sorted(estimators.REGISTRY)
    kal = next(e for e in items if e["name"] == "kalman")
    units = {p["name"]: p["unit"] for p in kal["params"]}
    assert units["gyro_var"] == "rad^2/s" and units["acc_var"] == "rad^2"
    rc, text = cli("estimators", "kalman")
    assert rc == 0 and "gyro_var" in text and "rad^2/s" in text
    assert cli("estimators", "kalmn")[0] == 1  # unknown name: a user error, not a traceback


def test_estimate_csv_matches_the_tilt_equations_and_its_quaternion(real_pitch, tmp_path):
    out = tmp_path / "est.csv"
    assert cli("estimate", real_pitch, "-e", "tilt", "-o", out)[0] == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["t_s", "yaw_deg", "pitch_deg", "roll_deg", "qw", "qx", "qy", "qz"]
    tab = np.genfromtxt(out, delimiter=",", skip_header=1)
    assert np.all(np.isnan(tab[:, 1]))  # tilt has no yaw: an empty field, not a number
    # the seed's equations on the raw counts (only the direction matters, so counts suffice)
    raw = np.array(
        [
            [int(v) for v in ln.replace("*", ",").split(",")[2:5]]
            for ln in real_pitch.read_text().splitlines()
        ],
        dtype=float,
    )
    pitch = np.degrees(np.arctan2(raw[:, 1], np.hypot(raw[:, 0], raw[:, 2])))
    roll = np.degrees(np.arctan2(-raw[:, 0], raw[:, 2]))
    assert np.max(np.abs(tab[:, 2] - pitch)) < 1e-6 and np.max(np.abs(tab[:, 3] - roll)) < 1e-6
    # the quaternion is Rz(0) Rx(pitch) Ry(roll) (intrinsic Z-X-Y, docs/conventions.md, "Frames and angles")
    q = Rotation.from_euler("ZXY", np.column_stack([0 * pitch, pitch, roll]), degrees=True)
    dots = np.abs(np.sum(q.as_quat(scalar_first=True) * tab[:, 4:8], axis=1))
    assert np.all(dots > 1 - 1e-9)
    # never overwrite without --force
    assert cli("estimate", real_pitch, "-e", "tilt", "-o", out)[0] == 1
    assert cli("estimate", real_pitch, "-e", "tilt", "-o", out, "--force")[0] == 0


def test_estimate_rejects_unknown_parameters(real_pitch):
    assert cli("estimate", real_pitch, "-e", "kalman", "-p", "gyro_vr=1")[0] == 1
    assert cli("estimate", real_pitch, "-e", "kalman", "-p", "acc_var=-1")[0] == 1


def test_ideal_stand_tilt_at_the_quantisation_limit_and_exact_on_true_force(ideal_pitch):
    """Ideal profile: the only error left in the file is rounding to 1 count = 4 mg."""
    rc, text = cli("score", ideal_pitch, "-e", "tilt", "--json")
    assert rc == 0
    doc = json.loads(text)
    for key in ("rmse_deg", "max_abs_deg", "inclination_rmse_deg", "lag_ms"):
        assert key in doc
    # rounding error of one axis is at most half a count: atan(0.5 LSB / g) bounds each angle's
    # error near level; 0.15 deg is the limit the issue states for the integer counts
    half_lsb_deg = math.degrees(math.atan(0.5 * ACC_M_S2_PER_COUNT / G))
    for a in ("pitch", "roll"):
        assert doc["rmse_deg"][a] < 0.15
        assert doc["rmse_deg"][a] < 1.5 * half_lsb_deg
    # the same scoring on the truth file's exact specific force: the tilt equations are exact
    from imusim.analysis.scoring.evaluate import evaluate

    truth = read_truth_csv(ideal_pitch.with_name("pitch55.truth.csv"))
    exact = ImuStream(truth.t_s, truth.acc_true_m_s2, truth.gyro_true_rad_s)
    sc = evaluate("tilt", exact, truth).score
    assert sc.rmse_deg["pitch"] < 1e-6 and sc.rmse_deg["roll"] < 1e-6
    assert sc.inclination_rmse_deg < 1e-6


def test_score_window_settle_and_errors(ideal_pitch, tmp_path):
    rc, text = cli("score", ideal_pitch, "-e", "gyro", "--window", "5.2:7.2", "--json", "--heading")
    assert rc == 0
    doc = json.loads(text)
    rate = 101.5  # the profile's nominal rate
    assert abs(doc["n_samples"] - 2.0 * rate) <= 2
    assert doc["window_s"] == [5.2, 7.2]
    # yaw is held at 0 by the stand: the gyro's yaw error is zero to the gyro's count (asked
    # for: a 6-axis estimator's heading is left out unless --heading)
    assert doc["rmse_deg"]["yaw"] < 0.01
    rc, text = cli("score", ideal_pitch, "-e", "gyro", "--window", "5.2:7.2", "--json")
    assert rc == 0 and json.loads(text)["rmse_deg"]["yaw"] is None
    assert cli("score", ideal_pitch, "-e", "tilt", "--window", "7:5")[0] == 2  # usage error
    lone = tmp_path / "lone.txt"
    lone.write_bytes(ideal_pitch.read_bytes())
    assert cli("score", lone, "-e", "tilt")[0] == 1  # no truth beside it
    assert cli("score", lone, "-e", "tilt", "--truth", ideal_pitch.with_name("pitch55.truth.csv"))[0] == 0


def test_score_takes_any_file_of_the_dataset(ideal_pitch):
    """NAME.truth.csv and NAME.json name the dataset NAME (its samples NAME.txt); the truth of
    NAME.truth.csv is not looked for as NAME.truth.truth.csv."""
    rc, text = cli("score", ideal_pitch, "-e", "tilt", "--json")
    assert rc == 0
    for other in ("pitch55.truth.csv", "pitch55.json"):
        rc2, text2 = cli("score", ideal_pitch.with_name(other), "-e", "tilt", "--json")
        assert rc2 == 0 and text2 == text


def test_score_on_a_synthetic_rotation_built_with_scipy(tmp_path):
    """A file and truth written by hand: pitch sinusoid, the gyro rate about x, exact counts."""
    from imusim.formats.dataset import DatasetWriter
    from imusim.formats.razor import GYRO_RAD_S_PER_COUNT
    from imusim.core.types import GroundTruth

    fs, n = 100.0, 2000
    t = 1.0e9 + np.arange(n) / fs
    ang = 0.5 * np.sin(2 * np.pi * 0.2 * (t - t[0]))
    rate = 0.5 * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * (t - t[0]))
    rot = Rotation.from_euler("ZXY", np.column_stack([0 * ang, ang, 0 * ang]))
    f = rot.inv().apply([0, 0, G])
    acc_c = np.round(f / ACC_M_S2_PER_COUNT).astype(np.int64)
    gyro_c = np.round(np.column_stack([rate, 0 * rate, 0 * rate]) / GYRO_RAD_S_PER_COUNT).astype(np.int64)
    stream = ImuStream(t, acc_c * ACC_M_S2_PER_COUNT, gyro_c * GYRO_RAD_S_PER_COUNT, acc_c, gyro_c)
    truth = GroundTruth(t, rot.as_quat(scalar_first=True))
    with DatasetWriter(tmp_path, "sine") as w:
        w.append(stream, truth)
        w.finish({"scenario": "hand-made", "profile": "none"})
    rc, text = cli("score", tmp_path / "sine.txt", "-e", "tilt", "--json")
    doc = json.loads(text)
    assert rc == 0 and doc["rmse_deg"]["pitch"] < 0.15
    assert abs(doc["lag_ms"]) < 1.0  # tilt has no delay


def test_razor_pitch55_kalman_beats_tilt_and_gyro(tmp_path):
    """Razor profile (noise, biases, scale errors, jitter): the 1-D Kalman filter at the
    variances the profile implies beats raw accelerometer tilt and pure gyro integration."""
    from imusim.sensor.profile import load_profile
    from imusim.analysis.studies.sweep import theoretical_optimum

    assert cli("generate", "pitch55", "--profile", "razor", "--out", tmp_path)[0] == 0
    data = tmp_path / "pitch55.txt"
    th = theoretical_optimum(load_profile("razor"), "pitch")

    def pitch_rmse(*est):
        rc, text = cli("score", data, "-e", *est, "--json")
        assert rc == 0
        return json.loads(text)["rmse_deg"]["pitch"]

    kal = pitch_rmse(
        "kalman", "-p", f"gyro_var={th['gyro_var_rad2_s']!r}", "-p", f"acc_var={th['acc_var_rad2']!r}"
    )
    tilt, gyro = pitch_rmse("tilt"), pitch_rmse("gyro")
    assert kal < tilt and kal < gyro
