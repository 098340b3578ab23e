"""ROS 2 bags as recordings, through rosbags: ``sensor_msgs/msg/Imu`` is the stream, an orientation
topic the truth.

The IMU topic gives angular velocity [rad/s] and linear acceleration [m/s^2] in the message's frame,
which is taken as the sensor frame (REP 145: an IMU message reports specific force, +g on the up axis
at rest). The truth comes from one of ``geometry_msgs/msg/PoseStamped``, ``nav_msgs/msg/Odometry`` or
``sensor_msgs/msg/Imu`` (its ``orientation``, when ``orientation_covariance[0] != -1``, i.e. the
orientation is given); it must describe the same frame as the IMU's, in a world frame of its choice.
Times are the messages' header stamps (the sensor's clock), not the bag's receive times.

When a bag holds more than one candidate topic, ``imu_topic`` / ``truth_topic`` choose, and the error
lists the candidates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.boundary import reading

IMU_TYPE = "sensor_msgs/msg/Imu"
TRUTH_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", IMU_TYPE)


def looks_like_bag(path) -> bool:
    p = Path(path)
    return p.is_dir() and (p / "metadata.yaml").is_file()


def _reader(path):
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise UserError(
            "reading a ROS 2 bag needs rosbags: pip install 'imu-testbench[ros2]'", path=path
        ) from None
    return AnyReader([Path(path)])


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _choose(path, kind: str, candidates: list[str], wanted: str | None, option: str) -> str | None:
    if wanted is not None:
        if wanted not in candidates:
            listing = ", ".join(candidates) or "none"
            raise UserError(f"no {kind} topic '{wanted}' (candidates: {listing})", path=path)
        return wanted
    if len(candidates) > 1:
        raise UserError(
            f"{len(candidates)} {kind} topics: {', '.join(candidates)}; choose one with {option}", path=path
        )
    return candidates[0] if candidates else None


def read_ros2(
    path, *, imu_topic: str | None = None, truth_topic: str | None = None
) -> tuple[ImuStream, GroundTruth | None]:
    """Read the IMU stream and, where the bag has one, the orientation truth.

    Parameters
    ----------
    path : str or Path
        The bag folder (with ``metadata.yaml``).
    imu_topic, truth_topic : str, optional
        Topic names; needed only where the bag has several candidates.

    Returns
    -------
    stream : ImuStream
        Header stamps [s], ``acc_m_s2`` (N, 3), ``gyro_rad_s`` (N, 3), message frame.
    truth : GroundTruth or None
        ``q_world_sensor`` [w x y z] on the truth topic's own stamps.
    """
    from imusim.formats.euroc import ns_to_s

    with reading(path, "ROS 2 bag") as where, _reader(path) as reader:
        by_type: dict[str, list[str]] = {}
        for conn in reader.connections:
            by_type.setdefault(conn.msgtype, [])
            if conn.topic not in by_type[conn.msgtype]:
                by_type[conn.msgtype].append(conn.topic)
        imu = _choose(path, "IMU (sensor_msgs/msg/Imu)", by_type.get(IMU_TYPE, []), imu_topic, "--imu-topic")
        if imu is None:
            raise UserError(
                "no sensor_msgs/msg/Imu topic in the bag (topics: "
                f"{', '.join(sorted(t for ts in by_type.values() for t in ts))})",
                path=path,
            )
        t_ns, acc, gyro = [], [], []
        truth_rows: dict[str, list] = {}
        seen: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            if conn.msgtype not in TRUTH_TYPES:
                continue
            seen[conn.topic] = seen.get(conn.topic, -1) + 1
            where.at(topic=conn.topic, message=seen[conn.topic])
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == imu:
                t_ns.append(_stamp_ns(msg))
                a, w = msg.linear_acceleration, msg.angular_velocity
                acc.append((a.x, a.y, a.z))
                gyro.append((w.x, w.y, w.z))
            q = _orientation(msg, conn.msgtype)
            if q is not None:
                truth_rows.setdefault(conn.topic, []).append((_stamp_ns(msg), q))
        where.at()
    if not t_ns:
        raise UserError(f"topic {imu} has no messages", path=path)
    truth_candidates = [
        t for t in truth_rows if not (t == imu and truth_topic is None and len(truth_rows) > 1)
    ]
    chosen = _choose(path, "orientation", truth_candidates, truth_topic, "--truth-topic")
    values = np.column_stack([np.asarray(acc, float), np.asarray(gyro, float)])
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if len(bad):
        raise UserError(f"topic {imu}, message {bad[0]}: a non-finite acceleration or rate", path=path)
    order = np.argsort(np.asarray(t_ns, dtype=np.int64), kind="stable")
    t_arr = np.asarray(t_ns, dtype=np.int64)[order]
    stream = ImuStream(
        ns_to_s(t_arr),
        np.asarray(acc, float)[order],
        np.asarray(gyro, float)[order],
        source=f"{path}:{imu}",
        meta={"format": "ros2", "t_ns": t_arr, "topic": imu},
    )
    truth = None
    if chosen is not None:
        rows = sorted(truth_rows[chosen], key=lambda r: r[0])
        tq = np.array([r[0] for r in rows], dtype=np.int64)
        q = np.array([r[1] for r in rows], dtype=np.float64)
        _check_truth_stamps(path, chosen, tq)
        norm = np.linalg.norm(q, axis=1)
        if np.any(~np.isfinite(norm)) or np.any(np.abs(norm - 1.0) > 1e-3):
            raise UserError(f"topic {chosen}: an orientation is not a unit quaternion", path=path)
        truth = GroundTruth(
            ns_to_s(tq),
            q / norm[:, None],
            source=f"{path}:{chosen}",
            meta={"format": "ros2", "t_ns": tq, "topic": chosen},
        )
    return stream, truth


def _check_truth_stamps(path, topic: str, t_ns: np.ndarray) -> None:
    """A truth is interpolated between its stamps: two orientations at one stamp are refused
    (scoring would otherwise fail inside scipy's Slerp)."""
    same = np.flatnonzero(np.diff(t_ns) == 0)
    if len(same):
        raise UserError(
            f"topic {topic}: {len(same)} repeated header stamp(s), first {int(t_ns[same[0]])} ns; "
            "a truth needs one orientation per stamp",
            path=path,
        )


def _orientation(msg, msgtype: str):
    """[w x y z] of a truth message, or None (an Imu message without orientation)."""
    if msgtype == "geometry_msgs/msg/PoseStamped":
        o = msg.pose.orientation
    elif msgtype == "nav_msgs/msg/Odometry":
        o = msg.pose.pose.orientation
    else:
        if msg.orientation_covariance[0] == -1.0:
            return None
        o = msg.orientation
    return (o.w, o.x, o.y, o.z)


__all__ = ["IMU_TYPE", "TRUTH_TYPES", "looks_like_bag", "read_ros2"]
