"""The rule every reader applies to a truth's quaternion rows, when the truth is used: a row that
is not finite is a missing truth row (NaN, not scored, as BROAD's optical marker losses are); a
finite row must be a unit quaternion (within :data:`UNIT_TOL`) and is normalised."""

from __future__ import annotations

import numpy as np

UNIT_TOL = 1e-3  # |norm - 1| accepted: float32 and 6-decimal quaternions are within 1e-6


def unit_rows(q: np.ndarray) -> tuple[np.ndarray, int | None, float]:
    """Normalise the quaternion rows ``q`` (N, 4) [w x y z].

    Returns
    -------
    q_unit : (N, 4) float64
        Each finite row divided by its norm; non-finite rows NaN.
    first_bad : int or None
        The first finite row that is not a unit quaternion (a reader's error names it), or None.
    norm : float
        That row's norm (nan when ``first_bad`` is None).
    """
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=1)
    finite = np.isfinite(norm)
    bad = np.flatnonzero(finite & (np.abs(norm - 1.0) > UNIT_TOL))
    out = q / np.where(finite, norm, 1.0)[:, None]
    out[~finite] = np.nan
    if len(bad):
        return out, int(bad[0]), float(norm[bad[0]])
    return out, None, float("nan")


__all__ = ["UNIT_TOL", "unit_rows"]
