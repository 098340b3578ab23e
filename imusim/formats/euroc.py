"""EuRoC / ASL folders as recordings: ``imu0/data.csv`` is the stream, ``state_groundtruth_estimate0``
the truth.

The layout (the EuRoC MAV dataset's, also written by ``imu-testbench export --format euroc``)::

    DIR/mav0/imu0/data.csv                        #timestamp [ns], w_RS_S_x..z [rad/s], a_RS_S_x..z [m/s^2]
    DIR/mav0/state_groundtruth_estimate0/data.csv #timestamp, p_RS_R_x..z [m], q_RS_w,x,y,z, v_RS_R ..., b_w ..., b_a ...
    DIR/mav0/mag0/data.csv                        #timestamp [ns], B_S_x..z [T] (optional; not EuRoC's own)

``DIR`` may be the folder holding ``mav0``, ``mav0`` itself, or the ``imu0/data.csv`` file. S is the
IMU frame and R the world frame; ``q_RS`` turns S into R, so it is the recording's
``q_world_sensor``. Timestamps are integer nanoseconds; they become seconds by a correctly rounded
division, so a value written from a double of microsecond resolution reads back to the same double.
The truth keeps its own time stamps (it may run on another clock or rate); scoring interpolates it
onto the samples.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.boundary import read_later, reads

IMU_CSV = Path("imu0") / "data.csv"
GT_CSV = Path("state_groundtruth_estimate0") / "data.csv"
MAG_CSV = Path("mag0") / "data.csv"


def ns_to_s(t_ns: np.ndarray) -> np.ndarray:
    """(N,) int64 nanoseconds -> (N,) float64 seconds, each correctly rounded (int / int)."""
    return np.array([n / 1_000_000_000 for n in np.asarray(t_ns, dtype=np.int64).tolist()], dtype=np.float64)


_INT64 = (-(2**63), 2**63 - 1)


@reads("EuRoC file")
def read_euroc_csv(path, ncols: int, *, finite: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
    """Read a EuRoC CSV (a ``#timestamp`` header, then integer ns and ``ncols`` numbers a row).

    ``finite``: the value columns that must be finite (all by default; a ground truth's position
    and velocity may be NaN, unknown).

    Returns
    -------
    t_ns : (N,) int64
    values : (N, ncols) float64
    """
    path = Path(path)
    t_ns, vals = [], []
    with open(path, encoding="ascii", errors="replace") as fh:
        if not fh.readline().startswith("#timestamp"):
            raise UserError("not a EuRoC file (header must start with #timestamp)", path=path, line=1)
        for lineno, line in enumerate(fh, start=2):
            if not line.strip():
                continue
            fields = line.split(",")
            if len(fields) < ncols + 1:
                raise UserError(f"{len(fields)} fields, expected {ncols + 1}", path=path, line=lineno)
            try:
                t_ns.append(int(fields[0]))
                row = [float(v) for v in fields[1 : ncols + 1]]
            except ValueError:
                raise UserError("a field is not a number", path=path, line=lineno) from None
            if not _INT64[0] <= t_ns[-1] <= _INT64[1]:
                raise UserError(
                    f"timestamp {fields[0].strip()} ns is beyond the int64 range (+-9.2e18 ns)",
                    path=path,
                    line=lineno,
                )
            if not all(np.isfinite(row[finite])):
                raise UserError("a field is not finite", path=path, line=lineno)
            vals.append(row)
    if not t_ns:
        raise UserError("no samples after the header", path=path, line=2)
    t = np.array(t_ns, dtype=np.int64)
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        raise UserError("timestamps go backwards", path=path, line=int(back[0]) + 3)
    return t, np.array(vals, dtype=np.float64).reshape(-1, ncols)


def read_euroc_imu(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a EuRoC ``imu0/data.csv``: (t_ns (N,) int64, gyro (N, 3) rad/s, acc (N, 3) m/s^2)."""
    t_ns, v = read_euroc_csv(path, 6)
    return t_ns, v[:, :3], v[:, 3:]


def read_euroc_mag(path) -> tuple[np.ndarray, np.ndarray]:
    """Read ``mav0/mag0/data.csv``: (t_ns (N,) int64, field (N, 3) [T], sensor frame)."""
    return read_euroc_csv(path, 3)


def euroc_root(path) -> Path | None:
    """The ``mav0``-like folder holding ``imu0/data.csv`` for ``path``, or None."""
    p = Path(path)
    if p.is_file() and p.name == "data.csv" and p.parent.name == "imu0":
        return p.parent.parent
    for cand in (p, p / "mav0"):
        if (cand / IMU_CSV).is_file():
            return cand
    return None


@reads("EuRoC folder")
def read_euroc(path) -> tuple[ImuStream, GroundTruth | None]:
    """Read a EuRoC / ASL folder.

    Returns
    -------
    stream : ImuStream
        Host sample times [s], specific force [m/s^2] and rate [rad/s] in the IMU frame S; with
        ``mav0/mag0/data.csv``, ``mag_uT`` (N, 3) [uT] (:func:`read_euroc_lazy`).
    truth : GroundTruth or None
        ``q_world_sensor`` = ``q_RS`` [w x y z], ``pos_world_m`` = ``p_RS_R``, ``vel_world_m_s`` =
        ``v_RS_R``, on the truth's own times; None without ``state_groundtruth_estimate0``.
    """
    stream, truth = read_euroc_lazy(path)
    return stream, None if truth is None else truth()


@reads("EuRoC folder")
def read_euroc_lazy(path) -> tuple[ImuStream, Callable[[], GroundTruth] | None]:
    """:func:`read_euroc` with the truth left unread: a function reading and checking it when
    called (scoring), None without ``state_groundtruth_estimate0``; a command that never uses the
    truth (``estimate``, ``info``) is not stopped by a damaged one.

    The magnetometer (``mav0/mag0/data.csv``, [T], the layout ``export --format euroc`` writes)
    is held under the IMU samples (:func:`imusim.formats.hold.hold_on_samples`): the export's
    rows, stamped at the samples, read back exactly; a reading the export left out (an overflow)
    reads as the one before it.
    """
    from imusim.formats.hold import hold_on_samples

    root = euroc_root(path)
    if root is None:
        raise UserError(f"no {IMU_CSV} below it: not a EuRoC folder", path=path)
    t_ns, gyro, acc = read_euroc_imu(root / IMU_CSV)
    mag_uT = None
    if (root / MAG_CSV).is_file():
        tm_ns, field_T = read_euroc_mag(root / MAG_CSV)
        # the export wrote field_uT * 1e-6: dividing by the same double gives the value back to
        # the last bit for 97 % of readings (multiplying by 1e6 for 71 %), else within one ulp
        mag_uT = hold_on_samples(t_ns, tm_ns, field_T / 1e-6)
    stream = ImuStream(
        ns_to_s(t_ns),
        acc,
        gyro,
        source=str(root / IMU_CSV),
        meta={"format": "euroc", "t_ns": t_ns},
        mag_uT=mag_uT,
    )
    gt_path = root / GT_CSV
    if not gt_path.is_file():
        return stream, None
    return stream, read_later(gt_path, "EuRoC file", lambda: _read_euroc_truth(gt_path))


def _read_euroc_truth(gt_path: Path) -> GroundTruth:
    tg_ns, v = read_euroc_csv(gt_path, 10, finite=slice(3, 7))  # the quaternion
    same = np.flatnonzero(np.diff(tg_ns) == 0)
    if len(same):  # (scoring interpolates between the truth's stamps: they must differ)
        raise UserError(
            f"timestamp {int(tg_ns[same[0]])} repeats; a truth needs one pose per timestamp",
            path=gt_path,
            line=int(same[0]) + 3,
        )
    q = v[:, 3:7]
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
    if len(bad):
        raise UserError(f"quaternion norm {norm[bad[0]]:.6g}, expected 1", path=gt_path, line=int(bad[0]) + 2)
    return GroundTruth(
        ns_to_s(tg_ns),
        q / norm[:, None],
        source=str(gt_path),
        meta={"format": "euroc", "t_ns": tg_ns},
        pos_world_m=v[:, 0:3],
        vel_world_m_s=v[:, 7:10],
    )


__all__ = [
    "GT_CSV",
    "IMU_CSV",
    "MAG_CSV",
    "euroc_root",
    "ns_to_s",
    "read_euroc",
    "read_euroc_csv",
    "read_euroc_imu",
    "read_euroc_lazy",
    "read_euroc_mag",
]
