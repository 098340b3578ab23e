"""export: a EuRoC folder and a ROS 2 bag read back give the dataset's samples and truth."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim.cli import main
from imusim.formats.dataset import DatasetWriter, read_truth_csv
from imusim.formats.euroc import read_euroc_csv, read_euroc_imu
from imusim.formats.export.euroc import GROUNDTRUTH_CSV_HEADER, IMU_CSV_HEADER
from imusim.formats.razor import ACC_M_S2_PER_COUNT, GYRO_RAD_S_PER_COUNT, format_lines, read_razor
from imusim.core.types import GroundTruth, ImuStream

N = 240
RATE_HZ = 100.0
T0 = 1_700_000_000.0
PROFILE_TOML = """
name = "noisy-test"
[clock]
rate_hz = 100.0
[gyroscope]
noise_density = [1e-3, 2e-3, 3e-3]
bias_random_walk = 4e-5
[accelerometer]
noise_density = 0.02
bias_random_walk = [1e-4, 3e-4, 2e-4]
"""
MOUNT = {"imu_offset_m": [0.01, -0.02, 0.03], "imu_rotation_deg": [90.0, 0.0, 0.0]}


def _synthetic(seed: int = 1, n: int = N):
    """Razor-like samples (integer counts, host jitter) and truth rows, from a seed."""
    rng = np.random.default_rng(seed)
    t_sample = np.arange(n) / RATE_HZ
    t_host = np.round((T0 + t_sample + rng.uniform(0, 2e-3, n)) * 1e6) / 1e6
    acc_counts = rng.integers(-400, 400, (n, 3))
    gyro_counts = rng.integers(-3000, 3000, (n, 3))
    stream = ImuStream(
        t_host, acc_counts * ACC_M_S2_PER_COUNT, gyro_counts * GYRO_RAD_S_PER_COUNT, acc_counts, gyro_counts
    )
    q = Rotation.random(n, rng=rng).as_quat(scalar_first=True)
    truth = GroundTruth(
        t_host,
        q,
        gyro_true_rad_s=rng.normal(size=(n, 3)),
        acc_true_m_s2=rng.normal(size=(n, 3)),
        gyro_bias_rad_s=rng.normal(0, 1e-3, (n, 3)),
        acc_bias_m_s2=rng.normal(0, 1e-2, (n, 3)),
        t_sample_s=t_sample,
    )
    return stream, truth


def _metadata(profile: str) -> dict:
    model = {"timestep_s": 0.001, "gravity_m_s2": [0.0, 0.0, -9.81], **MOUNT}
    return {
        "scenario": {
            "name": "synthetic",
            "kind": "stand",
            "file": "synthetic.toml",
            "duration_s": N / RATE_HZ,
            "model": model,
        },
        "profile": profile,
        "seed": 5,
    }


@pytest.fixture
def dataset(tmp_path):
    """A dataset written by DatasetWriter from synthetic arrays, with a custom profile file."""
    prof = tmp_path / "noisy.toml"
    prof.write_text(PROFILE_TOML)
    stream, truth = _synthetic()
    with DatasetWriter(tmp_path / "ds", "synthetic") as w:
        w.append(stream, truth)
        w.finish(_metadata("noisy-test"))
    return tmp_path / "ds" / "synthetic.txt", prof


def _export(args):
    return main(["export", *map(str, args)])


def test_euroc_read_back_gives_the_same_samples(dataset, tmp_path):
    razor, prof = dataset
    out = tmp_path / "euroc"
    assert _export([razor, "--format", "euroc", "--out", out, "--profile", prof]) == 0

    imu_file = out / "mav0/imu0/data.csv"
    assert imu_file.read_text().splitlines()[0] == IMU_CSV_HEADER
    t_ns, gyro, acc = read_euroc_imu(imu_file)
    original = read_razor(razor)
    np.testing.assert_array_equal(gyro, original.gyro_rad_s)  # bit for bit
    np.testing.assert_array_equal(acc, original.acc_m_s2)
    np.testing.assert_array_equal(t_ns, np.round(original.t_s * 1e6).astype(np.int64) * 1000)

    gt_file = out / "mav0/state_groundtruth_estimate0/data.csv"
    assert gt_file.read_text().splitlines()[0] == GROUNDTRUTH_CSV_HEADER
    gt_t, gt = read_euroc_csv(gt_file, 16, finite=slice(3, 7))
    truth = read_truth_csv(razor.with_name("synthetic.truth.csv"))
    # the truth is stamped at the physical sampling instants, on the host's time axis
    ts_ns = np.round(truth.t_sample_s * 1e9).astype(np.int64)
    np.testing.assert_array_equal(gt_t, t_ns[0] + ts_ns - ts_ns[0])
    np.testing.assert_array_equal(gt[:, 3:7], truth.q_world_sensor)
    np.testing.assert_array_equal(gt[:, 10:13], truth.gyro_bias_rad_s)
    np.testing.assert_array_equal(gt[:, 13:16], truth.acc_bias_m_s2)
    assert np.isnan(gt[:, 0:3]).all() and np.isnan(gt[:, 7:10]).all()  # unknown, not zero

    info = json.loads((out / "export_info.json").read_text())
    assert info["imu_samples"] == N and info["truth_rows"] == N and len(info["unknown"]) == 2


def _yaml_number(text: str, key: str) -> float:
    m = re.search(rf"^\s*{key}:\s*([-+0-9.eE]+)", text, re.MULTILINE)
    assert m, f"{key} missing"
    return float(m.group(1))


def test_noise_files_carry_the_profile_in_kalibr_units(dataset, tmp_path):
    razor, prof = dataset
    out = tmp_path / "euroc"
    assert _export([razor, "--format", "euroc", "--out", out, "--profile", prof]) == 0
    expected = {
        "gyroscope_noise_density": 3e-3,
        "gyroscope_random_walk": 4e-5,
        "accelerometer_noise_density": 0.02,
        "accelerometer_random_walk": 3e-4,
    }
    for name in ("mav0/imu0/sensor.yaml", "kalibr_imu.yaml", "kalibr_imu_chain.yaml"):
        text = (out / name).read_text()
        for key, value in expected.items():
            assert _yaml_number(text, key) == pytest.approx(value, rel=1e-12), (name, key)
    sensor = (out / "mav0/imu0/sensor.yaml").read_text()
    assert _yaml_number(sensor, "rate_hz") == 100.0
    data = re.search(r"data: \[([^\]]*)\]", sensor).group(1)
    T = np.array([float(v) for v in data.split(",")]).reshape(4, 4)
    R = Rotation.from_euler("ZXY", MOUNT["imu_rotation_deg"], degrees=True).as_matrix()
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-15)
    np.testing.assert_array_equal(T[:3, 3], MOUNT["imu_offset_m"])
    assert "rostopic: /imu" in (out / "kalibr_imu.yaml").read_text()
    assert _yaml_number((out / "allan_variance_ros.yaml").read_text(), "imu_rate") == 100


def test_sample_clock_and_damaged_lines(tmp_path):
    stream, truth = _synthetic(seed=2)
    lines = format_lines(stream.t_s, stream.acc_counts, stream.gyro_counts).splitlines(True)
    lines[10] = lines[10].replace(b"*", b"0*")  # checksum no longer matches
    with DatasetWriter(tmp_path, "damaged") as w:
        w.append(stream, truth, razor_bytes=b"".join(lines))
        w.finish(_metadata("ideal"))
    out = tmp_path / "euroc"
    assert _export([tmp_path / "damaged.json", "--format", "euroc", "--out", out, "--clock", "sample"]) == 0
    t_ns, gyro, _ = read_euroc_imu(out / "mav0/imu0/data.csv")
    keep = np.arange(N) != 10
    assert len(t_ns) == N - 1
    np.testing.assert_array_equal(gyro, stream.gyro_rad_s[keep])
    expected = int(round(stream.t_s[0] * 1e6)) * 1000 + np.round(np.arange(N) / RATE_HZ * 1e9).astype(
        np.int64
    )
    np.testing.assert_array_equal(t_ns, expected[keep])
    gt_t, _ = read_euroc_csv(out / "mav0/state_groundtruth_estimate0/data.csv", 16, finite=slice(3, 7))
    assert len(gt_t) == N  # every truth row, also the one whose Razor line was damaged
    info = json.loads((out / "export_info.json").read_text())
    assert info["razor_lines_skipped"] == {"checksum": 1} and info["clock"] == "sample"
    # the ideal profile writes zero noise: what the profile says
    assert _yaml_number((out / "kalibr_imu.yaml").read_text(), "gyroscope_noise_density") == 0


def test_user_errors(dataset, tmp_path, capsys):
    razor, prof = dataset
    out = tmp_path / "euroc"
    args = [razor, "--format", "euroc", "--out", out, "--profile", prof]
    assert _export(args) == 0
    assert _export(args) == 1
    assert "use --force" in capsys.readouterr().err
    assert _export([*args, "--force"]) == 0
    # the recorded profile 'noisy-test' is not shipped: a clear error asking for --profile
    assert _export([razor, "--format", "euroc", "--out", tmp_path / "x"]) == 1
    err = capsys.readouterr().err
    assert "synthetic.json" in err and "--profile FILE" in err
    # a path that does not exist is named as such (it used to blame the missing NAME.json)
    assert _export([tmp_path / "nothing.txt", "--format", "euroc", "--out", out]) == 1
    err = capsys.readouterr().err
    assert "nothing.txt" in err and "no such file" in err
    # the .txt is there but its metadata is not
    (tmp_path / "orphan.txt").write_bytes(razor.read_bytes())
    assert _export([tmp_path / "orphan.txt", "--format", "euroc", "--out", out]) == 1
    assert "orphan.json" in capsys.readouterr().err
    assert _export([prof, "--format", "euroc", "--out", out]) == 1
    assert "NAME.txt, NAME.imu.csv or NAME.json" in capsys.readouterr().err


def test_ros2_bag_read_back_gives_the_same_messages(dataset, tmp_path, capsys):
    pytest.importorskip(
        "rosbags", reason="rosbags not installed (optional extra: pip install 'imu-testbench[ros2]')"
    )
    from imusim.formats.export.ros2 import read_bag

    razor, prof = dataset
    bag = tmp_path / "run_bag"
    assert _export([razor, "--format", "ros2", "--out", bag, "--profile", prof]) == 0
    msgs = read_bag(bag)
    assert sorted(msgs) == ["/ground_truth", "/imu"]
    original = read_razor(razor)
    truth = read_truth_csv(razor.with_name("synthetic.truth.csv"))
    t_ns = np.round(original.t_s * 1e6).astype(np.int64) * 1000
    imu = msgs["/imu"]
    assert len(imu) == N
    gyro_var = np.array([1e-3, 2e-3, 3e-3]) ** 2 * RATE_HZ
    acc_var = np.full(3, 0.02) ** 2 * RATE_HZ
    for k, (t, m) in enumerate(imu):
        assert t == t_ns[k] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert m.header.frame_id == "imu"
        w, a = m.angular_velocity, m.linear_acceleration
        assert [w.x, w.y, w.z] == original.gyro_rad_s[k].tolist()
        assert [a.x, a.y, a.z] == original.acc_m_s2[k].tolist()
    m = imu[0][1]
    np.testing.assert_allclose(m.angular_velocity_covariance.reshape(3, 3), np.diag(gyro_var), rtol=1e-15)
    np.testing.assert_allclose(m.linear_acceleration_covariance.reshape(3, 3), np.diag(acc_var), rtol=1e-15)
    assert m.orientation_covariance[0] == -1.0

    gt = msgs["/ground_truth"]
    assert len(gt) == N
    ts_ns = np.round(truth.t_sample_s * 1e9).astype(np.int64)
    gt_ns = t_ns[0] + ts_ns - ts_ns[0]  # stamped at the physical sampling instants
    for k, (t, m) in enumerate(gt):
        assert t == gt_ns[k] and m.header.frame_id == "world"
        o = m.pose.orientation
        assert [o.w, o.x, o.y, o.z] == truth.q_world_sensor[k].tolist()
        assert np.isnan([m.pose.position.x, m.pose.position.y, m.pose.position.z]).all()

    # existing bag: refused, then replaced with --force (mcap storage); a folder that is not a
    # bag is never deleted
    assert _export([razor, "--format", "ros2", "--out", bag, "--profile", prof]) == 1
    assert (
        _export([razor, "--format", "ros2", "--out", bag, "--profile", prof, "--force", "--storage", "mcap"])
        == 0
    )
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_bag_0.mcap"]
    assert len(read_bag(bag)["/imu"]) == N
    other = tmp_path / "precious"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    capsys.readouterr()
    assert _export([razor, "--format", "ros2", "--out", other, "--profile", prof, "--force"]) == 1
    assert "not a ROS 2 bag" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_generated_flight_exports_position_and_velocity(tmp_path):
    """A generated flight's truth holds the IMU's world position and velocity (MuJoCo framepos,
    framelinvel): EuRoC's p_RS_R and v_RS_R are then known, and v is the derivative of p."""
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    generate(load_scenario("hover").with_duration(3.0), "ideal", out_dir=tmp_path / "ds")
    out = tmp_path / "euroc"
    assert _export([tmp_path / "ds" / "hover.txt", "--format", "euroc", "--out", out]) == 0
    gt_t, gt = read_euroc_csv(out / "mav0/state_groundtruth_estimate0/data.csv", 16, finite=slice(3, 7))
    truth = read_truth_csv(tmp_path / "ds" / "hover.truth.csv")
    np.testing.assert_array_equal(gt[:, 0:3], truth.pos_world_m)
    np.testing.assert_array_equal(gt[:, 7:10], truth.vel_world_m_s)
    assert truth.pos_world_m[-1, 2] > 1.0  # took off
    t_s = np.asarray(truth.t_sample_s)
    v_fd = np.gradient(truth.pos_world_m[:, 2], t_s)
    assert np.max(np.abs(v_fd - truth.vel_world_m_s[:, 2])) < 0.05
    info = json.loads((out / "export_info.json").read_text())
    assert info["unknown"] == []
