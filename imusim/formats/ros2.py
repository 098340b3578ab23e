"""ROS 2 bags as recordings, through rosbags: ``sensor_msgs/msg/Imu`` is the stream, an orientation
topic the truth.

The IMU topic gives angular velocity [rad/s] and linear acceleration [m/s^2] in the message's frame,
which is taken as the sensor frame (REP 145: an IMU message reports specific force, +g on the up axis
at rest). The truth comes from one of ``geometry_msgs/msg/PoseStamped``, ``nav_msgs/msg/Odometry`` or
``sensor_msgs/msg/Imu`` (its ``orientation``, when ``orientation_covariance[0] != -1``, i.e. the
orientation is given); it must describe the same frame as the IMU's, in a world frame of its choice.
Times are the messages' header stamps (the sensor's clock), not the bag's receive times.

When a bag holds more than one candidate topic, ``imu_topic`` / ``truth_topic`` choose, and the error
lists the candidates. A ``sensor_msgs/msg/MagneticField`` topic (``/imu/mag`` in the project's own
export) is the stream's magnetometer; the truth is checked only when it is used
(:func:`read_ros2_lazy`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.boundary import read_later, reading

IMU_TYPE = "sensor_msgs/msg/Imu"
TRUTH_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", IMU_TYPE)
MAG_TYPE = "sensor_msgs/msg/MagneticField"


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
        Header stamps [s], ``acc_m_s2`` (N, 3), ``gyro_rad_s`` (N, 3), message frame; ``mag_uT``
        (N, 3) [uT] from a ``sensor_msgs/msg/MagneticField`` topic (:func:`read_ros2_lazy`).
    truth : GroundTruth or None
        ``q_world_sensor`` [w x y z] on the truth topic's own stamps.
    """
    stream, truth = read_ros2_lazy(path, imu_topic=imu_topic, truth_topic=truth_topic)
    return stream, None if truth is None else truth()


def read_ros2_lazy(
    path, *, imu_topic: str | None = None, truth_topic: str | None = None
) -> tuple[ImuStream, Callable[[], GroundTruth] | None]:
    """:func:`read_ros2` with the truth checked only when it is asked for: a function returning
    it (None when no topic carries an orientation). An orientation that is not a unit quaternion
    (a driver that leaves it at zeros without setting ``orientation_covariance[0] = -1``) then
    stops the scoring that needs it, not ``estimate`` or ``info``; a non-finite one is a missing
    truth row (NaN), as BROAD's marker losses are.

    The magnetometer: the one ``sensor_msgs/msg/MagneticField`` topic (with several, the one named
    ``IMU_TOPIC/mag``, as ``export --format ros2`` writes it, else none), [T] -> [uT], held under
    the IMU samples by header stamp (:func:`imusim.formats.hold.hold_on_samples`).
    """
    from imusim.formats.euroc import ns_to_s
    from imusim.formats.hold import hold_on_samples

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
        mag_topics = by_type.get(MAG_TYPE, [])
        mag_topic = (
            mag_topics[0] if len(mag_topics) == 1 else (f"{imu}/mag" if f"{imu}/mag" in mag_topics else None)
        )
        t_ns, acc, gyro = [], [], []
        mag_t_ns, mag_T = [], []
        truth_rows: dict[str, list] = {}
        seen: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            if conn.msgtype == MAG_TYPE and conn.topic == mag_topic:
                msg = reader.deserialize(raw, conn.msgtype)
                b = msg.magnetic_field
                mag_t_ns.append(_stamp_ns(msg))
                mag_T.append((b.x, b.y, b.z))
                continue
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
    meta = {"format": "ros2", "t_ns": t_arr, "topic": imu}
    mag_uT = None
    if mag_t_ns:
        # written as field_uT * 1e-6: dividing by the same double gives the value back (see euroc)
        mag_uT = hold_on_samples(t_arr, np.asarray(mag_t_ns, dtype=np.int64), np.asarray(mag_T, float) / 1e-6)
        meta["mag_topic"] = mag_topic
    stream = ImuStream(
        ns_to_s(t_arr),
        np.asarray(acc, float)[order],
        np.asarray(gyro, float)[order],
        source=f"{path}:{imu}",
        meta=meta,
        mag_uT=mag_uT,
    )
    if chosen is None:
        return stream, None
    return stream, read_later(path, "ROS 2 bag", lambda: _truth_of(path, chosen, truth_rows[chosen]))


def _truth_of(path, topic: str, rows: list) -> GroundTruth:
    """The truth of one orientation topic's (stamp [ns], (w, x, y, z)) rows, checked."""
    from imusim.formats.euroc import ns_to_s
    from imusim.formats.quaternions import unit_rows

    rows = sorted(rows, key=lambda r: r[0])
    tq = np.array([r[0] for r in rows], dtype=np.int64)
    q = np.array([r[1] for r in rows], dtype=np.float64)
    _check_truth_stamps(path, topic, tq)
    q_unit, k, norm = unit_rows(q)
    if k is not None:
        raise UserError(
            f"topic {topic}: the orientation at stamp {tq[k]} ns is not a unit quaternion (norm "
            f"{norm:.6g}; a driver without an orientation should set orientation_covariance[0] "
            "= -1): no truth to score against; give --truth",
            path=path,
        )
    return GroundTruth(
        ns_to_s(tq),
        q_unit,
        source=f"{path}:{topic}",
        meta={"format": "ros2", "t_ns": tq, "topic": topic},
    )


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


__all__ = ["IMU_TYPE", "MAG_TYPE", "TRUTH_TYPES", "looks_like_bag", "read_ros2", "read_ros2_lazy"]
