"""``imu-testbench generate``: files, their agreement with the physics, determinism, errors."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from imusim.cli import main
from imusim.formats.dataset import read_truth_csv
from imusim.pipeline.generate import generate
from imusim.sensor.profile import available_profiles, load_profile
from imusim.formats.razor import read_razor
from imusim.sim.scenario import load_scenario
from imusim.core.rotations import euler_zxy_from_quat


def _course_parse(path):
    """The course script's way of reading a Razor file (docs/conventions.md, "The Razor format")."""
    t, counts = [], []
    with open(path) as fh:
        for line in fh:
            csv = line.replace("*", ",").split(",")
            t.append(float(csv[0]))
            counts.append([int(csv[i]) for i in range(2, 8)])
    return np.array(t), np.array(counts)


@pytest.fixture(scope="module")
def pitch_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    assert main(["generate", "pitch55", "--duration", "6", "--out", str(out)]) == 0
    return out


def test_generate_writes_three_consistent_files(pitch_dataset):
    meta = json.loads((pitch_dataset / "pitch55.json").read_text())
    for name, info in meta["files"].items():
        data = (pitch_dataset / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == info["sha256"]
    t, counts = _course_parse(pitch_dataset / "pitch55.txt")
    truth = read_truth_csv(pitch_dataset / "pitch55.truth.csv")
    assert len(t) == len(truth) == meta["samples"]
    assert meta["scenario"]["name"] == "pitch55" and meta["profile"] == "ideal"
    assert meta["seed"] == 0 and meta["versions"]["mujoco"]
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert abs(rate - load_profile("ideal").rate_hz) < 0.05
    assert (pitch_dataset / "pitch55.txt").read_bytes().count(b"\r\n") == len(t)


def test_ideal_counts_are_the_rounded_truth(pitch_dataset):
    prof = load_profile("ideal")
    stream = read_razor(pitch_dataset / "pitch55.txt")
    truth = read_truth_csv(pitch_dataset / "pitch55.truth.csv")
    np.testing.assert_array_equal(stream.acc_counts, np.round(truth.acc_true_m_s2 * prof.acc.counts_per_unit))
    np.testing.assert_array_equal(
        stream.gyro_counts, np.round(truth.gyro_true_rad_s * prof.gyro.counts_per_unit)
    )
    # the truth file's Euler columns are the quaternion's, and the exact specific force gives them
    a = truth.acc_true_m_s2
    pitch = np.arctan2(a[:, 1], np.hypot(a[:, 0], a[:, 2]))
    np.testing.assert_allclose(pitch, euler_zxy_from_quat(truth.q_world_sensor)[:, 1], atol=1e-6)
    assert np.degrees(pitch.min()) < -30.0


def test_same_seed_same_bytes_and_chunking_does_not_matter(tmp_path):
    sc = load_scenario("attitude_steps").with_duration(7.0)
    profile = "razor" if "razor" in available_profiles() else "ideal"
    a = generate(sc, profile, seed=3, out_dir=tmp_path / "a")
    b = generate(sc, profile, seed=3, out_dir=tmp_path / "b", chunk_steps=1234)
    assert a["files"] == b["files"]
    if profile != "ideal":
        c = generate(sc, profile, seed=4, out_dir=tmp_path / "c")
        assert c["files"]["attitude_steps.txt"] != a["files"]["attitude_steps.txt"]


def test_existing_dataset_needs_force(tmp_path, capsys):
    args = ["generate", "static", "--duration", "0.5", "--out", str(tmp_path)]
    assert main(args) == 0
    assert main(args) == 1
    assert "--force" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0


def test_generate_errors_are_user_errors(tmp_path, capsys):
    assert main(["generate", "pitch56", "--out", str(tmp_path)]) == 1
    assert "did you mean 'pitch55'" in capsys.readouterr().err
    assert main(["generate", "static", "--duration", "-2", "--out", str(tmp_path)]) == 2  # usage
    assert "duration" in capsys.readouterr().err
    assert main(["generate", "static", "--profile", "razr", "--out", str(tmp_path)]) == 1
    assert "razr" in capsys.readouterr().err


def test_generate_runs_a_user_scenario_file(tmp_path):
    p = tmp_path / "tilt30.toml"
    p.write_text(
        'kind = "stand"\nduration_s = 3.0\n[[keyframe]]\nt_s = 0.5\n'
        "[[keyframe]]\nt_s = 2.0\nroll_deg = 30.0\n"
    )
    assert main(["generate", str(p), "--out", str(tmp_path / "o")]) == 0
    truth = read_truth_csv(tmp_path / "o" / "tilt30.truth.csv")
    roll = euler_zxy_from_quat(truth.q_world_sensor)[:, 2]
    assert abs(np.degrees(roll[-1]) - 30.0) < 0.05


def test_flight_dataset(tmp_path):
    meta = generate(load_scenario("flip").with_duration(10.0), "ideal", out_dir=tmp_path)
    truth = read_truth_csv(tmp_path / "flip.truth.csv")
    assert meta["scenario"]["controller_rate_hz"] == 500
    assert len(truth) == meta["samples"]
    up_z = 1 - 2 * (truth.q_world_sensor[:, 1] ** 2 + truth.q_world_sensor[:, 2] ** 2)
    assert up_z.min() < -0.95  # the flip is in the dataset
