"""Magnetometer calibration: hard and soft iron from an ellipsoid fit of a tumbling recording.

Model (:mod:`imusim.sensor.magnetometer`): a reading is ``m = S B + h + n`` with ``B`` the field
in the sensor frame. Away from disturbances ``|B| = F`` whatever the attitude, so the readings
lie on the ellipsoid

    (m - h)^T A (m - h) = F^2,        A = S^-T S^-1  (symmetric positive definite).

**Fit.** Expanding gives a quadric that is linear in its nine coefficients::

    a x^2 + b y^2 + c z^2 + 2d xy + 2e xz + 2f yz + 2g x + 2h y + 2i z = 1

i.e. ``m^T Q m + 2 v^T m = 1`` with ``Q = [[a, d, e], [d, b, f], [e, f, c]]``, ``v = [g, h, i]``
(normalising the constant to 1 is valid when the origin is not on the ellipsoid: the hard iron
is smaller than the field). Ordinary least squares (numpy ``lstsq``) on the rows
``[x^2, y^2, z^2, 2xy, 2xz, 2yz, 2x, 2y, 2z]`` gives the coefficients. Completing the square::

    h = -Q^-1 v,     (m - h)^T Q (m - h) = 1 + h^T Q h =: k,     A = F^2 Q / k.

**Soft iron.** ``A`` fixes ``S`` only up to a rotation (``S R`` gives the same ellipsoid for any
rotation ``R``, which is indistinguishable from turning the board), so the fit returns the
symmetric positive definite ``S = A^(-1/2)`` (eigendecomposition). ``F`` and the common gain of
``S`` are not separable either: give the field's intensity (default the lab's site, Odense) and
``S`` carries the gain; without it ``S`` is scaled to ``det S = 1`` and ``F`` is estimated.

**Identifiability.** The ellipsoid is determined only if the field directions in the recording
span three dimensions: ``coverage`` is the smallest eigenvalue of the mean ``u u^T`` of the
corrected unit field directions (1/3 for a uniform sphere, 0 for rotations about one axis). A
fit with coverage below :data:`MIN_COVERAGE` is reported as not identified.

Residual: ``|S^-1 (m - h)| - F`` per sample (uT), a direct check of the model (it grows with
noise, field anomalies and motor interference). The fit is made twice: the second time without
the readings whose residual exceeds :data:`OUTLIER_SIGMAS` robust standard deviations
(1.4826 x the median absolute residual), so a short disturbance does not bend the ellipsoid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: least coverage (smallest eigenvalue of mean u u^T, 1/3 for a full sphere) to call it identified
MIN_COVERAGE = 0.05
MIN_SAMPLES = 50
OUTLIER_SIGMAS = 6.0


@dataclass(frozen=True)
class MagCalibration:
    """Result of :func:`fit_ellipsoid`.

    Attributes
    ----------
    hard_iron_uT : (3,) float     offset h [uT], sensor frame
    soft_iron : (3, 3) float      symmetric S (field -> reading), dimensionless
    intensity_uT : float          F used (given) or estimated (``det S = 1``) [uT]
    intensity_given : bool
    residual_rms_uT : float       RMS of ``|S^-1 (m - h)| - F`` [uT]
    coverage : float              smallest eigenvalue of mean u u^T (0 .. 1/3)
    n_samples : int               distinct readings used
    """

    hard_iron_uT: np.ndarray
    soft_iron: np.ndarray
    intensity_uT: float
    intensity_given: bool
    residual_rms_uT: float
    coverage: float
    n_samples: int

    @property
    def identified(self) -> bool:
        """True when the recording's field directions span three dimensions."""
        return self.coverage >= MIN_COVERAGE

    def correct(self, mag_uT: np.ndarray) -> np.ndarray:
        """(N, 3) readings [uT] -> (N, 3) field ``S^-1 (m - h)`` [uT]."""
        return (np.asarray(mag_uT, dtype=np.float64) - self.hard_iron_uT) @ np.linalg.inv(self.soft_iron).T


def distinct_readings(mag_uT: np.ndarray) -> np.ndarray:
    """(K, 3) the finite rows of ``mag_uT`` without consecutive repeats (held conversions, which
    would weight slow and fast parts of a tumble unequally) and without exact zeros (the
    registers' power-on value, read before the first conversion)."""
    m = np.asarray(mag_uT, dtype=np.float64)
    m = m[np.all(np.isfinite(m), axis=1) & np.any(m != 0, axis=1)]
    if len(m) == 0:
        return m
    new = np.ones(len(m), dtype=bool)
    new[1:] = np.any(m[1:] != m[:-1], axis=1)
    return m[new]


def fit_ellipsoid(mag_uT: np.ndarray, intensity_uT: float | None = None) -> MagCalibration:
    """Fit hard and soft iron to readings taken in many attitudes (see the module docstring).

    Parameters
    ----------
    mag_uT : (N, 3) float
        Magnetometer readings, sensor frame [uT]; NaN rows (overflow) and held repeats are
        dropped.
    intensity_uT : float, optional
        The local field's intensity F [uT]; None: estimate it with ``det S = 1``.

    Returns
    -------
    MagCalibration

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_SAMPLES` distinct readings, or readings that do not lie on an
        ellipsoid (the fitted quadric is not positive definite).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal((500, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
    >>> S = np.array([[1.05, 0.02, 0.0], [0.02, 0.97, 0.01], [0.0, 0.01, 1.0]])
    >>> m = 50.0 * u @ S.T + [10.0, -5.0, 3.0]
    >>> cal = fit_ellipsoid(m, intensity_uT=50.0)
    >>> np.round(cal.hard_iron_uT, 6).tolist(), bool(np.allclose(cal.soft_iron, S))
    ([10.0, -5.0, 3.0], True)
    """
    if intensity_uT is not None and not (np.isfinite(intensity_uT) and intensity_uT > 0):
        raise ValueError(f"intensity_uT must be finite and > 0, got {intensity_uT}")
    m = distinct_readings(mag_uT)
    first = _fit(m, intensity_uT)
    b = first.correct(m)
    resid = np.abs(np.linalg.norm(b, axis=1) - first.intensity_uT)
    robust_sigma = 1.4826 * float(np.median(resid))
    inliers = resid <= OUTLIER_SIGMAS * max(robust_sigma, 1e-9)
    return first if inliers.all() else _fit(m[inliers], intensity_uT)


def _fit(m: np.ndarray, intensity_uT: float | None) -> MagCalibration:
    """One least-squares ellipsoid fit of distinct readings ``m`` (N, 3) [uT]."""
    if len(m) < MIN_SAMPLES:
        raise ValueError(
            f"{len(m)} distinct magnetometer readings; the fit needs at least "
            f"{MIN_SAMPLES} in many attitudes (a tumble)"
        )
    # centre and scale for conditioning; undone below
    c0 = m.mean(axis=0)
    s0 = float(np.sqrt(np.mean(np.sum((m - c0) ** 2, axis=1))))
    x, y, z = ((m - c0) / s0).T
    design = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    coef, *_ = np.linalg.lstsq(design, np.ones(len(m)), rcond=None)
    a, b, c, d, e, f, g, h, i = coef
    q = np.array([[a, d, e], [d, b, f], [e, f, c]])
    v = np.array([g, h, i])
    if not np.all(np.linalg.eigvalsh(q) > 0):
        raise ValueError(
            "the readings do not lie on an ellipsoid (fitted quadric not positive "
            "definite): too little rotation, or strong disturbances"
        )
    centre_n = -np.linalg.solve(q, v)
    k = 1.0 + centre_n @ q @ centre_n
    if not k > 0:
        raise ValueError("degenerate ellipsoid fit")
    q_over_k = q / k / s0**2  # (m - h)^T (Q/k) (m - h) = 1 in uT
    hard = c0 + s0 * centre_n
    w, vec = np.linalg.eigh(q_over_k)
    if intensity_uT is None:
        # A = F^2 Q/k with det(S) = 1, i.e. det(A) = 1: F^6 det(Q/k) = 1
        f_uT = float(np.prod(w) ** (-1.0 / 6.0))
    else:
        f_uT = float(intensity_uT)
    a_eig = f_uT**2 * w  # eigenvalues of A = S^-T S^-1
    soft = (vec * (1.0 / np.sqrt(a_eig))) @ vec.T
    cal = MagCalibration(hard, soft, f_uT, intensity_uT is not None, 0.0, 0.0, len(m))
    b = cal.correct(m)
    norm = np.linalg.norm(b, axis=1)
    u = b / norm[:, None]
    coverage = float(np.linalg.eigvalsh(u.T @ u / len(u))[0])
    resid = float(np.sqrt(np.mean((norm - f_uT) ** 2)))
    return MagCalibration(hard, soft, f_uT, intensity_uT is not None, resid, coverage, len(m))


__all__ = ["MIN_COVERAGE", "MagCalibration", "distinct_readings", "fit_ellipsoid"]
