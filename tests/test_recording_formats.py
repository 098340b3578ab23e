"""Readers for the recordings people have: generic CSV, EuRoC folders, ROS 2 bags and PX4 ULog.

Each reader is tested on files written here by independent code (numpy writing CSVs, rosbags
writing a bag directly, a ULog packed byte by byte after the format's specification), with values
chosen in the test, and on the project's own writers read back bit for bit.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.csv_imu import format_csv
from imusim.formats.recording import FORMATS, detect_format, read_recording

RNG = np.random.default_rng(7)
N = 50


def _signals():
    t = 1.7e9 + np.arange(N) * 0.01
    acc = RNG.normal(0.0, 1.0, (N, 3)) + [0.0, 0.0, 9.81]
    gyro = RNG.normal(0.0, 0.2, (N, 3))
    q = Rotation.from_rotvec(RNG.normal(0.0, 0.3, (N, 3))).as_quat(scalar_first=True)
    return t, acc, gyro, q


# ----------------------------------------------------------------------------- CSV


def test_csv_with_units_in_the_header(tmp_path):
    t, acc, gyro, _ = _signals()
    path = tmp_path / "own.csv"
    table = np.column_stack([(t - t[0]) * 1e3, acc / 9.80665, np.degrees(gyro)])
    np.savetxt(
        path,
        table,
        delimiter=",",
        fmt="%.17g",
        header="time [ms],ax [g],ay [g],az [g],gx [deg/s],gy [deg/s],gz [deg/s]",
        comments="",
    )
    rec = read_recording(path)
    assert rec.format == "csv" and rec.truth is None
    np.testing.assert_allclose(rec.stream.t_s, t - t[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.stream.acc_m_s2, acc, rtol=1e-12)
    np.testing.assert_allclose(rec.stream.gyro_rad_s, gyro, rtol=1e-12)


def test_csv_units_by_option_and_quaternion_truth(tmp_path):
    t, acc, gyro, q = _signals()
    path = tmp_path / "own.csv"
    np.savetxt(
        path,
        np.column_stack([t, acc, gyro, q]),
        delimiter=",",
        fmt="%.17g",
        header="t,ax,ay,az,gx,gy,gz,qw,qx,qy,qz",
        comments="",
    )
    rec = read_recording(path, units={"gyro": "deg/s"})
    np.testing.assert_allclose(rec.stream.gyro_rad_s, np.radians(gyro), rtol=1e-12)
    assert isinstance(rec.truth, GroundTruth)
    np.testing.assert_allclose(rec.truth.q_world_sensor, q, atol=1e-15)


def test_project_csv_round_trip_is_bit_identical(tmp_path):
    t, acc, gyro, q = _signals()
    stream = ImuStream(t, acc, gyro)
    path = tmp_path / "x.csv"
    path.write_bytes(format_csv(stream, GroundTruth(t, q)))
    rec = read_recording(path)
    assert np.array_equal(rec.stream.t_s, t)
    assert np.array_equal(rec.stream.acc_m_s2, acc)
    assert np.array_equal(rec.stream.gyro_rad_s, gyro)
    assert np.array_equal(rec.truth.q_world_sensor, q / np.linalg.norm(q, axis=1)[:, None])


def test_csv_missing_column_names_it_and_lists_formats(tmp_path):
    path = tmp_path / "own.csv"
    path.write_text("t,ax,ay,az,gx,gy\n0,0,0,9.8,0,0\n")
    with pytest.raises(UserError) as err:
        read_recording(path)
    msg = str(err.value)
    assert "own.csv:1" in msg and "gyro z" in msg
    # a header naming only some columns is not recognised as CSV at all: the formats are listed
    path.write_text("time,foo,bar\n0,1,2\n")
    with pytest.raises(UserError) as err:
        read_recording(path)
    assert all(name in str(err.value) for name in FORMATS)


def test_csv_bad_value_names_the_line(tmp_path):
    path = tmp_path / "own.csv"
    path.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,x,9.8,0,0,0\n")
    with pytest.raises(UserError, match=r"own.csv:3: field 3 is not a number"):
        read_recording(path)
    path.write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,nan,9.8,0,0,0\n")
    with pytest.raises(UserError, match=r"own.csv:3: field 3 is not a finite number"):
        read_recording(path)


def test_unsupported_file_lists_the_formats(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello world\n")
    with pytest.raises(UserError) as err:
        detect_format(path)
    assert "supported formats" in str(err.value) and "ulog" in str(err.value)
    with pytest.raises(UserError, match="no such file"):
        read_recording(tmp_path / "nothere.txt")


# ----------------------------------------------------------------------------- EuRoC


def _write_euroc(root: Path, t_ns, gyro, acc, tg_ns, pos, q, vel):
    imu = root / "mav0" / "imu0"
    gt = root / "mav0" / "state_groundtruth_estimate0"
    imu.mkdir(parents=True)
    gt.mkdir(parents=True)
    with open(imu / "data.csv", "w") as fh:
        fh.write(
            "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
            "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
        )
        for k in range(len(t_ns)):
            fh.write(",".join([str(t_ns[k])] + [repr(float(v)) for v in (*gyro[k], *acc[k])]) + "\n")
    with open(gt / "data.csv", "w") as fh:
        fh.write(
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
            "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
            "b_w_RS_S_x, b_w_RS_S_y, b_w_RS_S_z, b_a_RS_S_x, b_a_RS_S_y, b_a_RS_S_z\n"
        )
        for k in range(len(tg_ns)):
            row = [*pos[k], *q[k], *vel[k], 0, 0, 0, 0, 0, 0]
            fh.write(",".join([str(tg_ns[k])] + [repr(float(v)) for v in row]) + "\n")


def test_euroc_folder_written_by_numpy(tmp_path):
    t, acc, gyro, q = _signals()
    t_ns = (1_403_636_579_758_555_392 + np.arange(N) * 5_000_000).astype(np.int64)
    tg_ns = t_ns[::2] + 1_000_000  # truth on another clock and rate
    pos = RNG.normal(0, 1, (len(tg_ns), 3))
    vel = RNG.normal(0, 1, (len(tg_ns), 3))
    _write_euroc(tmp_path, t_ns, gyro, acc, tg_ns, pos, q[::2], vel)
    for target in (tmp_path, tmp_path / "mav0", tmp_path / "mav0" / "imu0" / "data.csv"):
        rec = read_recording(target)
        assert rec.format == "euroc"
        assert np.array_equal(rec.stream.gyro_rad_s, gyro)
        assert np.array_equal(rec.stream.acc_m_s2, acc)
        assert rec.stream.t_s[1] - rec.stream.t_s[0] == pytest.approx(5e-3, abs=1e-6)
        assert rec.stream.t_s[0] == 1_403_636_579_758_555_392 / 1e9
        np.testing.assert_allclose(rec.truth.q_world_sensor, q[::2], atol=1e-15)
        assert np.array_equal(rec.truth.pos_world_m, pos)
        assert np.array_equal(rec.truth.vel_world_m_s, vel)


# ----------------------------------------------------------------------------- ROS 2


def _write_bag(
    path: Path, imu_rows, truth_rows, *, truth_type="geometry_msgs/msg/PoseStamped", extra_imu_topic=False
):
    rosbags = pytest.importorskip("rosbags", reason="rosbags is in the test extras")
    del rosbags
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]

    def header(t_ns, frame):
        return Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame)

    with Writer(path, version=8) as w:
        imu_topics = ["/imu"] + (["/imu2"] if extra_imu_topic else [])
        conns = {topic: w.add_connection(topic, "sensor_msgs/msg/Imu", typestore=ts) for topic in imu_topics}
        tconn = w.add_connection("/truth", truth_type, typestore=ts)
        for t_ns, a, g in imu_rows:
            msg = T["sensor_msgs/msg/Imu"](
                header=header(t_ns, "imu"),
                orientation=Quat(x=0.0, y=0.0, z=0.0, w=0.0),
                orientation_covariance=np.array([-1.0] + [0.0] * 8),
                angular_velocity=Vec(x=g[0], y=g[1], z=g[2]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=Vec(x=a[0], y=a[1], z=a[2]),
                linear_acceleration_covariance=np.zeros(9),
            )
            for conn in conns.values():
                w.write(conn, t_ns + 777, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
        for t_ns, q in truth_rows:
            quat = Quat(x=q[1], y=q[2], z=q[3], w=q[0])
            if truth_type == "geometry_msgs/msg/PoseStamped":
                msg = T[truth_type](
                    header=header(t_ns, "world"),
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0), orientation=quat
                    ),
                )
            else:
                pose = T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0), orientation=quat
                    ),
                    covariance=np.zeros(36),
                )
                twist = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=Vec(x=0.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)
                    ),
                    covariance=np.zeros(36),
                )
                msg = T[truth_type](
                    header=header(t_ns, "world"), child_frame_id="imu", pose=pose, twist=twist
                )
            w.write(tconn, t_ns + 999, ts.serialize_cdr(msg, truth_type))


@pytest.mark.parametrize("truth_type", ["geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"])
def test_ros2_bag_written_by_rosbags(tmp_path, truth_type):
    _, acc, gyro, q = _signals()
    t_ns = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.int64) * 10_000_000
    bag = tmp_path / "bag"
    _write_bag(
        bag,
        list(zip(t_ns.tolist(), acc, gyro)),
        list(zip((t_ns[::5] + 3_000_000).tolist(), q[::5])),
        truth_type=truth_type,
    )
    rec = read_recording(bag)
    assert rec.format == "ros2"
    assert np.array_equal(rec.stream.acc_m_s2, acc)
    assert np.array_equal(rec.stream.gyro_rad_s, gyro)
    assert rec.stream.t_s[0] == t_ns[0] / 1e9  # header stamps, not the bag's receive times
    np.testing.assert_allclose(rec.truth.q_world_sensor, q[::5], atol=1e-15)


def test_ros2_bag_with_two_imu_topics_asks_which(tmp_path):
    _, acc, gyro, q = _signals()
    t_ns = (1_700_000_000_000_000_000 + np.arange(5, dtype=np.int64) * 10_000_000).tolist()
    bag = tmp_path / "bag"
    _write_bag(bag, list(zip(t_ns, acc, gyro)), [(t_ns[0], q[0])], extra_imu_topic=True)
    with pytest.raises(UserError, match=r"/imu, /imu2.*--imu-topic"):
        read_recording(bag)
    assert len(read_recording(bag, imu_topic="/imu2").stream) == 5


# ----------------------------------------------------------------------------- ULog


def _ulog_bytes(t_us, gyro_frd, acc_frd, ta_us, q_ned_frd) -> bytes:
    """A ULog file packed after the format's specification (PX4 docs, "ULog File Format"):
    a 16-byte header, flag bits, format definitions, subscriptions, then data messages."""

    def msg(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), kind[0]) + payload

    out = [b"ULog\x01\x12\x35" + b"\x01" + struct.pack("<Q", int(t_us[0]))]
    out.append(msg(b"B", bytes(16) + bytes(24)))
    out.append(
        msg(b"F", b"sensor_combined:uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2;")
    )
    out.append(msg(b"F", b"vehicle_attitude:uint64_t timestamp;float[4] q;"))
    out.append(msg(b"A", struct.pack("<BH", 0, 0) + b"sensor_combined"))
    out.append(msg(b"A", struct.pack("<BH", 0, 1) + b"vehicle_attitude"))
    for k in range(len(t_us)):
        out.append(msg(b"D", struct.pack("<HQ3f3f", 0, int(t_us[k]), *gyro_frd[k], *acc_frd[k])))
    for k in range(len(ta_us)):
        out.append(msg(b"D", struct.pack("<HQ4f", 1, int(ta_us[k]), *q_ned_frd[k])))
    return b"".join(out)


def test_ulog_packed_by_hand_maps_frd_ned_to_the_sensor_frame(tmp_path):
    pytest.importorskip("pyulog", reason="pyulog is in the test extras")
    t_us = 1_000_000 + np.arange(N) * 4000
    gyro_frd = RNG.normal(0, 0.2, (N, 3)).astype(np.float32)
    acc_frd = (RNG.normal(0, 0.5, (N, 3)) + [0, 0, -9.81]).astype(np.float32)  # level: -g on down
    yaw_ned = np.radians(30.0)  # heading 30 deg east of north
    q_ned = np.tile(Rotation.from_euler("z", yaw_ned).as_quat(scalar_first=True), (5, 1))
    path = tmp_path / "log.ulg"
    path.write_bytes(_ulog_bytes(t_us, gyro_frd, acc_frd, t_us[::10], q_ned.astype(np.float32)))
    rec = read_recording(path)
    assert rec.format == "ulog"
    # sensor frame = (right, forward, up) = (FRD y, FRD x, -FRD z)
    np.testing.assert_array_equal(rec.stream.gyro_rad_s[:, 0], gyro_frd[:, 1].astype(float))
    np.testing.assert_array_equal(rec.stream.gyro_rad_s[:, 1], gyro_frd[:, 0].astype(float))
    np.testing.assert_array_equal(rec.stream.acc_m_s2[:, 2], -acc_frd[:, 2].astype(float))
    assert rec.stream.acc_m_s2[:, 2].mean() == pytest.approx(9.81, abs=0.3)
    assert np.array_equal(rec.stream.t_s, t_us * 1e-6)
    # heading 30 deg east of north, in ENU: the nose (sensor y) points at azimuth 30 deg
    nose_enu = Rotation.from_quat(rec.truth.q_world_sensor[0], scalar_first=True).apply([0, 1, 0])
    assert np.degrees(np.arctan2(nose_enu[0], nose_enu[1])) == pytest.approx(30.0, abs=1e-4)
    assert nose_enu[2] == pytest.approx(0.0, abs=1e-6)


# ----------------------------------------------------------------------------- commands


def _cli(*argv):
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from imusim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def two_datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("two")
    for name in ("pitch55", "roll65"):
        assert (
            _cli("generate", name, "--profile", "razor", "--seed", "1", "--duration", "4", "--out", root)[0]
            == 0
        )
    return root


def test_truth_of_another_dataset_is_refused_unless_asked(two_datasets):
    imu, other = two_datasets / "pitch55.txt", two_datasets / "roll65.truth.csv"
    rc, _, err = _cli("score", imu, "-e", "tilt", "--truth", other)
    assert rc == 1 and "'roll65'" in err and "'pitch55'" in err and "--any-truth" in err
    rc, out, _ = _cli("score", imu, "-e", "tilt", "--truth", other, "--any-truth", "--json")
    assert rc == 0 and '"rmse_deg"' in out
    # its own truth named explicitly is accepted
    assert _cli("score", imu, "-e", "tilt", "--truth", two_datasets / "pitch55.truth.csv")[0] == 0


def test_missing_input_says_no_such_file(tmp_path):
    rc, _, err = _cli("score", tmp_path / "nothere.txt", "-e", "tilt")
    assert rc == 1 and "no such file" in err


@pytest.mark.slow
def test_estimate_reads_a_pipe_once(two_datasets, tmp_path):
    import subprocess
    import sys

    data = (two_datasets / "pitch55.txt").read_bytes()
    out = tmp_path / "e.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "imusim", "estimate", "/dev/stdin", "-e", "tilt", "-o", out],
        input=data,
        capture_output=True,
    )
    assert proc.returncode == 0, proc.stderr
    n_lines = data.count(b"\n")
    assert len(out.read_text().splitlines()) == n_lines + 1  # header + every sample


def test_a_euroc_export_is_scored_against_its_own_truth(two_datasets, tmp_path):
    assert _cli("export", two_datasets / "pitch55.txt", "--format", "euroc", "--out", tmp_path / "eu")[0] == 0
    rc, euroc_doc, _ = _cli("score", tmp_path / "eu", "-e", "tilt", "--json")
    rc2, own_doc, _ = _cli("score", two_datasets / "pitch55.txt", "-e", "tilt", "--json")
    assert rc == 0 and rc2 == 0
    import json

    a, b = json.loads(euroc_doc), json.loads(own_doc)
    # the same samples; the export stamps the truth at the physical sampling instants, so it is
    # interpolated onto the host times: the errors differ by at most the attitude change over the
    # host's jitter (a few ms at the turn's <= 40 deg/s: well under 0.2 deg)
    assert a["extra"]["truth_alignment"]["interpolated"]
    assert abs(a["n_samples"] - b["n_samples"]) <= 2
    assert a["rmse_deg"]["pitch"] == pytest.approx(b["rmse_deg"]["pitch"], abs=0.2)


@pytest.mark.slow
def test_estimate_and_score_plots(two_datasets, tmp_path):
    imu = two_datasets / "pitch55.txt"
    png = tmp_path / "score.png"
    assert _cli("score", imu, "-e", "madgwick", "--plot", png)[0] == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc, _, err = _cli("score", imu, "-e", "madgwick", "--plot", png)
    assert rc == 1 and "exists" in err  # never overwritten without --force
    assert _cli("score", imu, "-e", "madgwick", "--plot", png, "--force")[0] == 0
    est_png = tmp_path / "est.png"
    assert _cli("estimate", imu, "-e", "kalman", "-o", tmp_path / "k.csv", "--plot", est_png)[0] == 0
    assert est_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_broad_trial_is_an_ordinary_recording():
    from imusim.core.paths import broad_data_dir

    trials = sorted(broad_data_dir().glob("*.mat")) if broad_data_dir().is_dir() else []
    if not trials:
        pytest.skip(f"no BROAD trials in {broad_data_dir()} (set IMU_TESTBENCH_DATA)")
    rec = read_recording(trials[0])
    assert rec.format == "broad" and rec.truth is not None and rec.truth.valid is not None
    assert rec.stream.mag_uT is not None and len(rec.stream) == len(rec.truth)
    # the trial read through the door equals BROAD's own reader's
    from imusim.formats.broad import read_trial

    stream, truth = read_trial(trials[0])
    assert np.array_equal(rec.stream.gyro_rad_s, stream.gyro_rad_s)
    assert np.array_equal(rec.truth.q_world_sensor, truth.q_world_sensor, equal_nan=True)
