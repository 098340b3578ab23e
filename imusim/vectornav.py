"""The VectorNav VN-100 ``$VNQMR`` sentence, read into the project's :class:`ImuStream`.

The course parser's VN-100 branch reads lines ``<t>,$VNQMR,q0,q1,q2,q3,mx,my,mz,ax,ay,az,gx,gy,gz*CS``:
``csv[2..5]`` the quaternion (VectorNav order: vector part first, scalar last), ``csv[6..8]`` the
magnetic field [Gauss], ``csv[9..11]`` acceleration [m/s^2], ``csv[12..14]`` angular rate [rad/s],
the checksum the same 8-bit XOR as the Razor's. The VN-100 body frame is x forward, y right,
z down and its attitude is body-to-NED; at rest and level its accelerometer reads -g on z.

The project's sensor frame is y forward, x right, z up, and its world frame ENU. The same axis
swap maps both pairs (and is its own inverse, determinant +1):

    M = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]:   v_sensor = M v_vnbody,  v_enu = M v_ned,

so the device's attitude becomes ``R_enu_sensor = M R_ned_vnbody M``. No VN-100 recording is known
(DESIGN.md section 4), so this reader is tested on lines the tests write.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imusim.errors import FormatError, UserError
from imusim.razor import checksum
from imusim.types import ImuStream

AXIS_SWAP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _parse_line(line: str):
    if "$VNQMR," not in line or "*" not in line:
        return None, "malformed", "not a $VNQMR sentence"
    head, _, cs = line.rpartition("*")
    dollar = head.find("$")
    if len(cs) != 2:
        return None, "malformed", "checksum must be two hex digits"
    try:
        want = int(cs, 16)
    except ValueError:
        return None, "checksum", "checksum is not hex"
    got = checksum(head[dollar + 1:].encode("ascii", errors="replace"))
    if got != want:
        return None, "checksum", f"checksum mismatch (computed {got:02X})"
    csv = line.replace("*", ",").split(",")
    if len(csv) != 16:
        return None, "malformed", f"expected 13 values after $VNQMR, got {len(csv) - 3}"
    try:
        vals = [float(x) for x in [csv[0]] + csv[2:15]]
    except ValueError:
        return None, "non_numeric", "non-numeric field"
    if not np.all(np.isfinite(vals)):
        return None, "non_numeric", "non-finite value"
    return vals, None, None


def read_vnqmr(path, *, skip_bad_lines: bool = False) -> ImuStream:
    """Read a ``$VNQMR`` log into an :class:`ImuStream` in the project's sensor frame.

    ``stream.meta['q_world_sensor_device']`` (N, 4) [w x y z] holds the device's own attitude
    estimate, converted to sensor-to-ENU; ``stream.meta['mag_gauss']`` (N, 3) the magnetic field in
    the sensor frame.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError("no such file", path=path)
    rows, bad = [], {}
    prev_t = -np.inf
    with open(path, "rb") as fh:
        for no, raw in enumerate(fh, start=1):
            try:
                line = raw.decode("ascii").rstrip("\r\n")
            except UnicodeDecodeError:
                vals, code, msg = None, "bad_bytes", "non-ASCII byte in line"
                line = raw.decode("latin-1").rstrip("\r\n")
            else:
                vals, code, msg = _parse_line(line)
            if vals is not None and vals[0] < prev_t:
                vals, code, msg = None, "time_backwards", "timestamp goes backwards"
            if vals is None:
                if not skip_bad_lines:
                    raise FormatError(msg, path=path, line=no, reason_code=code, text=line)
                bad[code] = bad.get(code, 0) + 1
                continue
            prev_t = vals[0]
            rows.append(vals)
    if not rows:
        raise UserError(f"no valid $VNQMR line (bad lines: {bad})", path=path)
    a = np.asarray(rows)
    q_xyzw = a[:, 1:5]
    mag, acc, gyro = a[:, 5:8], a[:, 8:11], a[:, 11:14]
    R_ned_body = Rotation.from_quat(q_xyzw).as_matrix()
    R_enu_sensor = AXIS_SWAP @ R_ned_body @ AXIS_SWAP
    q = Rotation.from_matrix(R_enu_sensor).as_quat(scalar_first=True)
    return ImuStream(
        t_s=a[:, 0], acc_m_s2=acc @ AXIS_SWAP.T, gyro_rad_s=gyro @ AXIS_SWAP.T, source=str(path),
        meta={"format": "vectornav_vnqmr", "bad_lines": bad, "lines": len(rows) + sum(bad.values()),
              "q_world_sensor_device": q, "mag_gauss": mag @ AXIS_SWAP.T},
    )


def format_vnqmr(t_s, q_ned_body_xyzw, mag_gauss, acc_m_s2, gyro_rad_s) -> str:
    """Format VN-100-frame values as ``$VNQMR`` lines (for tests and for feeding VN parsers)."""
    out = []
    for t, q, m, a, g in zip(t_s, q_ned_body_xyzw, mag_gauss, acc_m_s2, gyro_rad_s):
        body = "VNQMR," + ",".join(f"{v:+.6f}" for v in (*q, *m, *a, *g))
        out.append(f"{t:.6f},${body}*{checksum(body.encode()):02X}\r\n")
    return "".join(out)
