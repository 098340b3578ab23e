"""Generic IMU CSV: a header naming the columns, one sample per row, units in the header or given.

The reader finds its columns by name (case-insensitive; ``_``, ``-``, spaces and dots are the same),
so files from loggers, spreadsheets and other simulators read without conversion scripts::

    t_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s
    time [ms],ax [g],ay [g],az [g],gx [deg/s],gy [deg/s],gz [deg/s]
    timestamp,ax,ay,az,gx,gy,gz                    (units given by option, else SI)

Recognised columns (``x`` stands for each axis):

=========  ==============================================  ================================
quantity   names                                           units (suffix ``_U`` or ``[U]``)
=========  ==============================================  ================================
time       t, time, timestamp, stamp                       s (default), ms, us, ns
acc        ax, acc_x, accel_x, a_x, accelerometer_x        m/s^2 (default), g, mg
gyro       gx, gyro_x, gyr_x, w_x, omega_x, gyroscope_x    rad/s (default), deg/s
mag        mx, mag_x, magnetometer_x, b_x                  uT (default), nT, mT, T, G, mG
truth      qw qx qy qz, q_w .., quat_w ..                  [w x y z], sensor-to-world
=========  ==============================================  ================================

A header unit wins over no unit; an explicit option (``units={"acc": "g"}``) overrides both. The
accelerometer is read as specific force (+1 g on z when level and still), the sensor frame as the
file's own frame (docs/conventions.md, "Frames and angles"). Optional quaternion columns become the
recording's ground truth on the same time base.

The writer (:func:`format_csv`) writes the first spelling above in SI units with every value as the
shortest decimal that reads back to the same double, so a stream written and read again is
bit-identical; it is the float output of ``generate --format csv``.
"""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imusim.core.errors import FormatError, UserError
from imusim.formats.boundary import read_later, reads
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.units import SI_UNIT, UNITS, unit_scale

# the unit table and the check that a unit belongs to its quantity: imusim/formats/units.py
_UNITS = UNITS
_SI_UNIT = SI_UNIT

_AXES = ("x", "y", "z")
_NAMES = {
    "time": ("t", "time", "timestamp", "stamp"),
    "acc": ("a", "acc", "accel", "accelerometer", "linear_acceleration"),
    "gyro": ("g", "gyro", "gyr", "w", "omega", "gyroscope", "angular_velocity"),
    "mag": ("m", "mag", "magnetometer", "b"),
    "quat": ("q", "quat", "quaternion", "orientation"),
}
_SUFFIX_UNITS = {  # unit words that may end a column name: acc_x_m_s2, gyro_x_deg_s, t_ns
    "time": ("s", "ms", "us", "ns"),
    "acc": ("m_s2", "g", "mg"),
    "gyro": ("rad_s", "deg_s", "dps"),
    "mag": ("ut", "nt", "mt", "t", "g", "gauss", "mg"),
}

WRITE_HEADER = "t_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s"


def _norm(name: str) -> str:
    return re.sub(r"[\s_\-.]+", "_", name.strip().lstrip("#").strip().lower()).strip("_")


def _split_unit(header_field: str) -> tuple[str, str | None]:
    """'ax [m/s^2]' -> ('ax', 'm/s^2'); 'ax (g)' -> ('ax', 'g'); 'ax' -> ('ax', None)."""
    m = re.match(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$", header_field)
    if m:
        return m.group(1), m.group(2).strip().lower().replace(" ", "") or None
    return header_field, None


@dataclass(frozen=True)
class _Column:
    quantity: str  # time, acc, gyro, mag, quat
    axis: int  # 0..2 (quat: 0..3 for w x y z), time: 0
    unit: str | None


def _classify(header_field: str) -> _Column | None:
    base, unit = _split_unit(header_field)
    name = _norm(base)
    for quantity, suffixes in _SUFFIX_UNITS.items():
        for suf in sorted(suffixes, key=len, reverse=True):
            if name.endswith("_" + suf) and unit is None:
                stem = name[: -len(suf) - 1]
                col = _classify_stem(stem, quantity)
                if col is not None:
                    return _Column(
                        col.quantity,
                        col.axis,
                        suf.replace("_", "/", 1) if quantity in ("acc", "gyro") else suf,
                    )
    return _classify_stem(name, None, unit)


def _classify_stem(name: str, quantity_hint: str | None, unit: str | None = None) -> _Column | None:
    if name in _NAMES["time"] and quantity_hint in (None, "time"):
        return _Column("time", 0, unit)
    for quantity in ("acc", "gyro", "mag"):
        if quantity_hint not in (None, quantity):
            continue
        for stem in _NAMES[quantity]:
            for i, ax in enumerate(_AXES):
                if name in (f"{stem}{ax}", f"{stem}_{ax}"):
                    return _Column(quantity, i, unit)
    if quantity_hint is None:
        for stem in _NAMES["quat"]:
            for i, comp in enumerate(("w", "x", "y", "z")):
                if name in (f"{stem}{comp}", f"{stem}_{comp}"):
                    return _Column("quat", i, unit)
    return None


def looks_like_csv(head: bytes) -> bool:
    """True when the first line is a header naming a time, an accelerometer and a gyro column."""
    first = head.lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0].decode("latin-1").strip()
    if "," not in first or "$" in first:
        return False
    kinds = {c.quantity for c in (_classify(f) for f in first.split(",")) if c is not None}
    return {"time", "acc", "gyro"} <= kinds


@reads("IMU CSV")
def read_csv_imu(
    path, text: bytes | None = None, *, units: dict[str, str] | None = None, supported: str = ""
) -> tuple[ImuStream, GroundTruth | None]:
    """Read a generic IMU CSV into a stream (and the truth, when it has quaternion columns).

    Parameters
    ----------
    path : str or Path
        The file (named in errors; read unless ``text`` is given).
    text : bytes, optional
        The file's content, already read (a pipe is read once).
    units : dict, optional
        Units overriding the header's, by quantity: ``{"time": "ms", "acc": "g", "gyro": "deg/s",
        "mag": "uT"}``.
    supported : str
        The list of supported formats, quoted in the error for a file that is not one.

    Returns
    -------
    stream : ImuStream
        ``t_s`` (N,) [s], ``acc_m_s2`` (N, 3), ``gyro_rad_s`` (N, 3), ``mag_uT`` (N, 3) when present.
    truth : GroundTruth or None
        From quaternion columns (:func:`read_csv_imu_lazy` reads it only when asked).

    Examples
    --------
    >>> import io, tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "own.csv"
    >>> _ = p.write_text("time [ms],ax [g],ay [g],az [g],gx,gy,gz\\n0,0,0,1,0,0,0\\n10,0,0,1,0,0,0.1\\n")
    >>> stream, truth = read_csv_imu(p)
    >>> stream.t_s.tolist(), float(stream.acc_m_s2[0, 2]), truth is None
    ([0.0, 0.01], 9.80665, True)
    """
    stream, truth = read_csv_imu_lazy(path, text, units=units, supported=supported)
    return stream, None if truth is None else truth()


@reads("IMU CSV")
def read_csv_imu_lazy(
    path, text: bytes | None = None, *, units: dict[str, str] | None = None, supported: str = ""
) -> tuple[ImuStream, Callable[[], GroundTruth] | None]:
    """:func:`read_csv_imu` with the quaternion columns checked only when the truth is asked for
    (a function returning it; None without them): a row whose quaternion is not finite is a
    missing truth row (NaN, not scored), one that is not a unit quaternion an error of the
    scoring that asks; ``estimate`` and ``info`` never ask, so neither stops them."""
    path = Path(path)
    data = path.read_bytes() if text is None else text
    body = data.lstrip(b"\xef\xbb\xbf")
    header_line, _, rest = body.partition(b"\n")
    header = header_line.decode("latin-1").rstrip("\r")
    fields = header.split(",")
    cols = [_classify(f) for f in fields]
    units = {k: v for k, v in (units or {}).items() if v}
    for q in units:
        if q not in _UNITS:
            raise UserError(f"unknown unit option '{q}' (one of {', '.join(_UNITS)})")
    found: dict[tuple[str, int], int] = {}
    for i, c in enumerate(cols):
        if c is not None and (c.quantity, c.axis) not in found:
            found[(c.quantity, c.axis)] = i
    missing = []
    for quantity, n in (("time", 1), ("acc", 3), ("gyro", 3)):
        for axis in range(n):
            if (quantity, axis) not in found:
                label = quantity if quantity == "time" else f"{quantity} {_AXES[axis]}"
                examples = (
                    "/".join(_NAMES[quantity][:3])
                    if quantity == "time"
                    else "/".join(f"{s}_{_AXES[axis]}" for s in _NAMES[quantity][:3])
                )
                missing.append(f"{label} (e.g. {examples})")
    if missing:
        more = f"; supported formats: {supported}" if supported else ""
        raise UserError(
            f"not an IMU CSV: no column for {', '.join(missing)} in the header {ascii(header[:120])}{more}",
            path=path,
            line=1,
        )
    n_fields = len(fields)
    # the truth's columns are checked when the truth is used, not here
    quat_cols = {i for (q, _), i in found.items() if q == "quat"}
    table = _parse_rows(path, rest, n_fields, skip_finite=quat_cols)

    used_units: dict[str, str] = {}

    def take(quantity: str, n: int) -> np.ndarray | None:
        if (quantity, 0) not in found:
            return None
        idx = [found[(quantity, a)] for a in range(n)]
        if quantity == "quat":
            return table[:, idx]
        if quantity in units:
            unit = units[quantity]
            scale = unit_scale(quantity, unit, path=path)
        else:
            # every column's own unit is checked, so a wrong one is named even beside right ones
            scales = [unit_scale(quantity, cols[i].unit, path=path, column=fields[i]) for i in idx]
            if len({cols[i].unit for i in idx}) > 1:
                raise UserError(f"the {quantity} columns have different units", path=path, line=1)
            unit, scale = cols[idx[0]].unit, scales[0]
        used_units[quantity] = unit or _SI_UNIT[quantity]
        return table[:, idx] * scale

    t_s = take("time", 1)[:, 0]
    stream = ImuStream(t_s, take("acc", 3), take("gyro", 3), source=str(path), meta={"format": "csv"})
    mag = take("mag", 3)
    if mag is not None:
        if hasattr(stream, "mag_uT"):
            stream.mag_uT = mag
        else:
            stream.meta["mag_uT"] = mag
    quat = take("quat", 4)
    truth = None if quat is None else read_later(path, "IMU CSV", lambda: _quaternion_truth(path, t_s, quat))
    stream.meta["units"] = dict(used_units)  # what the values were read in (the plausibility checks)
    _check_time(path, t_s)
    return stream, truth


def _quaternion_truth(path: Path, t_s: np.ndarray, quat: np.ndarray) -> GroundTruth:
    """The truth of the quaternion columns (N, 4), normalised; non-finite rows missing (NaN)."""
    from imusim.formats.quaternions import unit_rows

    q, k, norm = unit_rows(quat)
    if k is not None:
        raise UserError(
            f"quaternion norm {norm:.6g}, expected 1 (the truth columns qw..qz)", path=path, line=k + 2
        )
    return GroundTruth(t_s.copy(), q, source=str(path))


def _parse_rows(path: Path, rest: bytes, n_fields: int, skip_finite=frozenset()) -> np.ndarray:
    """(N, n_fields) floats; a bad row is named with its line number. Every field must be finite
    except in the columns ``skip_finite``."""
    text = rest.decode("latin-1")
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError:
        table = None
    if table is not None and (table.size == 0 or table.shape[1] == n_fields):
        if table.size == 0:
            raise UserError("no samples after the header", path=path, line=2)
        bad = ~np.isfinite(table)
        bad[:, sorted(skip_finite)] = False
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise FormatError(
                f"field {col + 1} is not a finite number",
                path=path,
                line=_data_line(text, row),
                reason_code="non-finite",
            )
        return table
    for lineno, line in enumerate(text.split("\n"), start=2):
        line = line.rstrip("\r")
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != n_fields:
            raise FormatError(
                f"{len(parts)} fields, the header has {n_fields}", path=path, line=lineno, text=line
            )
        for j, p in enumerate(parts):
            try:
                float(p)
            except ValueError:
                raise FormatError(
                    f"field {j + 1} is not a number", path=path, line=lineno, text=line
                ) from None
    raise UserError("cannot read the rows", path=path, line=2)  # pragma: no cover


def _data_line(text: str, row: int) -> int:
    """File line number of data row ``row`` (blank lines skipped, as loadtxt does)."""
    seen = -1
    for lineno, line in enumerate(text.split("\n"), start=2):
        if line.strip():
            seen += 1
            if seen == row:
                return lineno
    return 2


def _check_time(path: Path, t_s: np.ndarray) -> None:
    back = np.flatnonzero(np.diff(t_s) < 0)
    if len(back):
        raise UserError(
            f"time goes backwards ({t_s[back[0]]!r} then {t_s[back[0] + 1]!r})",
            path=path,
            line=int(back[0]) + 3,
        )


def csv_header(*, mag: bool = False, quat: bool = False) -> str:
    """The header line :func:`format_csv_rows` writes under (no line end): SI units declared by
    the column names, with ``mag_{x,y,z}_uT`` and ``qw,qx,qy,qz`` when asked."""
    return WRITE_HEADER + (",mag_x_uT,mag_y_uT,mag_z_uT" if mag else "") + (",qw,qx,qy,qz" if quat else "")


def format_csv_rows(stream: ImuStream, truth: GroundTruth | None = None, *, mag: bool | None = None) -> bytes:
    """The rows of :func:`format_csv` without the header (a chunk of a file written in chunks).

    Every value is ``repr(float)``: the shortest decimal that reads back to the same double, so
    the file reads back bit-identically. ``mag``: write the magnetometer columns (default: when
    the stream has ``mag_uT``); the columns must match :func:`csv_header`'s.

    Raises
    ------
    UserError
        A non-finite value (the CSV reader refuses them; nothing is written).
    """
    if mag is None:
        mag = stream.mag_uT is not None
    if len(stream) == 0:
        return b""
    cols = [stream.t_s, *stream.acc_m_s2.T, *stream.gyro_rad_s.T]
    if mag:
        if stream.mag_uT is None:
            raise ValueError("the stream has no mag_uT for the magnetometer columns")
        cols += list(np.asarray(stream.mag_uT).T)
    if truth is not None:
        if len(truth) != len(stream):
            raise ValueError("truth and stream differ in length")
        cols += list(truth.q_world_sensor.T)
    table = np.column_stack(cols)
    if not np.all(np.isfinite(table)):
        raise UserError("the stream has non-finite values; nothing written")
    # repr of a Python float is the shortest round-trip decimal (David Gay / Ryu rule)
    return "".join(",".join(map(repr, row)) + "\n" for row in table.tolist()).encode("ascii")


def format_csv(stream: ImuStream, truth: GroundTruth | None = None) -> bytes:
    """The stream (and optionally the truth on the same rows) as a CSV this module reads back
    bit-identically: SI units, shortest round-trip decimals, LF line ends."""
    mag = stream.mag_uT is not None
    header = csv_header(mag=mag, quat=truth is not None)
    return (header + "\n").encode("ascii") + format_csv_rows(stream, truth, mag=mag)


__all__ = [
    "WRITE_HEADER",
    "csv_header",
    "format_csv",
    "format_csv_rows",
    "looks_like_csv",
    "read_csv_imu",
    "read_csv_imu_lazy",
]
