"""The CSV an estimate is written as (``imu-testbench estimate -o OUT.csv``), in blocks of rows.

Header ``t_s,yaw_deg,pitch_deg,roll_deg,qw,qx,qy,qz``, one row per sample: time [s] and angles
[deg] with 6 decimals, the quaternion [w x y z] sensor-to-world with 9. An angle the estimator
does not estimate is an empty field; its quaternion then takes that angle as 0 (a free heading
is written as yaw 0). Formatted :data:`BLOCK_ROWS` rows at a time, so writing a 10 M-sample
estimate holds one block of text, not the whole file (nor a Python float per value).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

CSV_COLUMNS = ("t_s", "yaw_deg", "pitch_deg", "roll_deg", "qw", "qx", "qy", "qz")
BLOCK_ROWS = 1 << 14


def _block(estimate, lo: int, hi: int):
    """Rows [lo, hi) of the estimate: an estimate of the same type on its arrays' slices."""
    part = type(estimate)(
        t_s=np.asarray(estimate.t_s)[lo:hi],
        **{
            f"{a}_rad": None
            if getattr(estimate, f"{a}_rad") is None
            else np.asarray(getattr(estimate, f"{a}_rad"))[lo:hi]
            for a in ("yaw", "pitch", "roll")
        },
        q_world_sensor=None
        if estimate.q_world_sensor is None
        else np.asarray(estimate.q_world_sensor)[lo:hi],
    )
    return part


def iter_estimate_csv(estimate, *, block_rows: int = BLOCK_ROWS) -> Iterator[bytes]:
    """The CSV of ``estimate`` (an :class:`~imusim.estimators.registry.AttitudeEstimate`) as bytes
    blocks: the header, then ``block_rows`` rows a block."""
    return iter_estimates_csv((estimate,), block_rows=block_rows)


def iter_estimates_csv(estimates: Iterable, *, block_rows: int = BLOCK_ROWS) -> Iterator[bytes]:
    """The CSV of one estimate given as consecutive parts (AttitudeEstimates of the same
    estimator, rows in order, e.g. :func:`imusim.analysis.scoring.evaluate.iter_estimate_blocks`'s): the
    same bytes as :func:`iter_estimate_csv` of the whole, a part taken only when the rows before
    it are written (the whole estimate need never be held)."""
    yield (",".join(CSV_COLUMNS) + "\n").encode("ascii")
    row = None
    for estimate in estimates:
        if row is None:
            given = estimate.q_world_sensor is not None
            present = [given or getattr(estimate, f"{a}_rad") is not None for a in ("yaw", "pitch", "roll")]
            fmts = ["%.6f"] + ["%.6f" if p else "" for p in present] + ["%.9f"] * 4
            row = ",".join(fmts) + "\n"
        n = len(estimate.t_s)
        for lo in range(0, n, block_rows):
            part = _block(estimate, lo, min(n, lo + block_rows))
            ypr = part.ypr()
            cols = [np.asarray(part.t_s)] + [np.degrees(ypr[:, j]) for j in range(3) if present[j]]
            cols.extend(part.quaternion().T)
            table = np.column_stack(cols)
            yield "".join(row % tuple(r) for r in table.tolist()).encode("ascii")
            del part, ypr, cols, table
        del estimate  # (before the next part is made: one part at a time)
