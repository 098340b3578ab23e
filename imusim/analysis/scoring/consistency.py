"""Consistency of a Kalman-type filter: NEES against the truth, NIS from its own innovations.

A filter is *consistent* when its errors are as large as its covariance says (Y. Bar-Shalom,
X. R. Li, T. Kirubarajan, "Estimation with Applications to Tracking and Navigation", Wiley 2001,
section 5.4). Two normalised squared errors test it:

* NEES, the normalised estimation error squared ``eps[k] = e[k]^T P[k]^-1 e[k]``, with ``e`` the
  attitude error against the truth in the filter's error-state frame and ``P`` its posterior
  covariance (:class:`imusim.estimators.registry.FilterDiagnostics`). Consistent: ``eps ~ chi^2(d)``.
* NIS, the normalised innovation squared ``nu[k] = y[k]^T S[k]^-1 y[k]`` with the innovation
  ``y = z - h(x_pred)`` and its predicted covariance ``S``. It needs no truth, so it also tests a
  filter on a real recording. Consistent: ``nu ~ chi^2(m)``.

The attitude error ``e``:

* ``pitch_roll`` filters (kalman, kalman_lab, kalman2): ``[pitch_est - pitch_true, roll_est -
  roll_true]`` (wrapped), d = 2 (two independent per-axis filters).
* ``sensor`` filters (mekf): ``q_true = q (x) Exp(dtheta)``, dtheta in the sensor frame. With a
  free heading (6-axis: ``heading_free=True``) only the tilt part is tested, d = 2: the rotation
  that takes the estimated gravity direction ``v_est = R_est^T e_z`` onto the true one,
  ``dtheta_perp = angle * (v_true x v_est) / |v_true x v_est|`` (to first order the component of
  dtheta perpendicular to v_est), against ``B^T P B`` with B (3, 2) an orthonormal basis of that
  plane. Otherwise d = 3, ``dtheta = Log(q_est^-1 q_true)``.

What is reported for each statistic (:class:`ChiSquareStat`): the mean over the scored samples,
the 95 % band of that mean for a consistent filter (``chi^2(n d) / n`` quantiles 2.5 % and
97.5 %, n samples; it assumes independent samples, so for a time series whose errors are
correlated over many samples it is too narrow: read it as a necessary condition), and the hit
rate: the fraction of samples inside the per-sample 95 % band (``chi^2(d)`` quantiles), which
is 0.95 for a consistent filter whatever the correlation.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from imusim.analysis.scoring.scoring import scoring_mask, truth_for_scoring

CONFIDENCE = 0.95


@functools.lru_cache(maxsize=1024)  # scipy's ppf costs ~0.3 ms; a Q scan asks the same few
def chi2_band(dof: float, n: int = 1, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Two-sided ``confidence`` interval of the mean of n chi^2(dof) draws: ``chi^2(n dof) / n``."""
    a = 0.5 * (1.0 - confidence)
    return float(chi2.ppf(a, n * dof) / n), float(chi2.ppf(1.0 - a, n * dof) / n)


@dataclass
class ChiSquareStat:
    """A normalised squared error over the scored samples (NEES or NIS).

    Attributes
    ----------
    dof : int                    degrees of freedom per sample
    n_samples : int              samples used
    sum : float                  sum of the statistic (to pool runs)
    hits : int                   samples inside the per-sample 95 % band
    mean : float                 sum / n_samples (consistent: = dof)
    band_mean : [lo, hi]         95 % band of the mean of n_samples independent samples
    band_sample : [lo, hi]       95 % band of one sample
    hit_rate : float             hits / n_samples (consistent: 0.95)
    """

    dof: int
    n_samples: int
    sum: float
    hits: int
    mean: float
    band_mean: list
    band_sample: list
    hit_rate: float

    @property
    def mean_in_band(self) -> bool:
        return self.band_mean[0] <= self.mean <= self.band_mean[1]

    def to_dict(self) -> dict:
        return {**asdict(self), "mean_in_band": self.mean_in_band}


def chi_square_stat(values, dof: int) -> ChiSquareStat | None:
    """:class:`ChiSquareStat` of the finite ``values`` (None when there is none)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None
    lo, hi = chi2_band(dof)
    hits = int(np.count_nonzero((v >= lo) & (v <= hi)))
    return _stat(dof, len(v), float(v.sum()), hits)


def _stat(dof: int, n: int, total: float, hits: int) -> ChiSquareStat:
    return ChiSquareStat(
        dof=int(dof),
        n_samples=int(n),
        sum=total,
        hits=int(hits),
        mean=total / n,
        band_mean=list(chi2_band(dof, n)),
        band_sample=list(chi2_band(dof)),
        hit_rate=hits / n,
    )


def pool(stats: list) -> ChiSquareStat | None:
    """One :class:`ChiSquareStat` of the samples of several runs (same dof)."""
    stats = [s for s in stats if s is not None]
    if not stats:
        return None
    dofs = {s.dof for s in stats}
    if len(dofs) != 1:
        raise ValueError(f"cannot pool statistics of different dof {sorted(dofs)}")
    return _stat(
        stats[0].dof, sum(s.n_samples for s in stats), sum(s.sum for s in stats), sum(s.hits for s in stats)
    )


# ---------------------------------------------------------------------------------------------
# per-sample statistics
# ---------------------------------------------------------------------------------------------


def _quadratic_form(e: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(N,) ``e^T P^-1 e`` for (N, d) e and (N, d, d) P; NaN where not finite or singular."""
    out = np.full(len(e), np.nan)
    ok = np.all(np.isfinite(e), axis=1) & np.all(np.isfinite(P.reshape(len(P), -1)), axis=1)
    if ok.any():
        Pk = P[ok]
        det_ok = np.linalg.det(Pk) > 0
        idx = np.flatnonzero(ok)[det_ok]
        if len(idx):
            x = np.linalg.solve(P[idx], e[idx][..., None])[..., 0]
            out[idx] = np.einsum("ij,ij->i", e[idx], x)
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def tilt_error_sensor(q_est: np.ndarray, q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) tilt error in the sensor frame (module docstring) and (N, 3) ``v_est``."""
    up = np.array([0.0, 0.0, 1.0])
    v_est = Rotation.from_quat(q_est, scalar_first=True).inv().apply(up)
    v_true = Rotation.from_quat(q_true, scalar_first=True).inv().apply(up)
    cross = np.cross(v_true, v_est)
    s = np.linalg.norm(cross, axis=1)
    angle = np.arctan2(s, np.einsum("ij,ij->i", v_est, v_true))
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 0, angle / s, 1.0)  # -> 1 as the angle -> 0
    return cross * scale[:, None], v_est


def _plane_basis(v: np.ndarray) -> np.ndarray:
    """(N, 3, 2) orthonormal basis of the plane perpendicular to each unit vector v (N, 3)."""
    a = np.where((np.abs(v[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    b1 = a - np.einsum("ij,ij->i", a, v)[:, None] * v
    b1 /= np.linalg.norm(b1, axis=1)[:, None]
    b2 = np.cross(v, b1)
    return np.stack([b1, b2], axis=2)


def nees_samples(
    estimate, q_true: np.ndarray, ypr_true: np.ndarray, *, heading_free: bool = True
) -> tuple[np.ndarray, int]:
    """Per-sample NEES of the attitude, (N,) (NaN where the truth is unknown), and its dof.

    Parameters
    ----------
    estimate : AttitudeEstimate with ``diagnostics``
    q_true : (N, 4) [w x y z]; ypr_true : (N, 3) [rad] -- the truth on the estimate's times
    heading_free : bool
        For a ``sensor``-frame filter: test the tilt only (d = 2), else the whole attitude (d = 3).
    """
    d = estimate.diagnostics
    if d is None:
        raise ValueError("the estimate has no covariance diagnostics (not a Kalman-type filter)")
    P = np.asarray(d.att_cov, dtype=np.float64)
    if d.att_frame == "pitch_roll":
        ypr = estimate.ypr()
        e = _wrap(np.column_stack([ypr[:, 1] - ypr_true[:, 1], ypr[:, 2] - ypr_true[:, 2]]))
        return _quadratic_form(e, P), 2
    if d.att_frame != "sensor":
        raise ValueError(f"unknown attitude-error frame {d.att_frame!r}")
    q_est = estimate.quaternion()
    n = len(q_est)
    out = np.full(n, np.nan)
    ok = np.all(np.isfinite(q_true), axis=1)
    if not ok.any():
        return out, 2 if heading_free else 3
    if heading_free:
        e, v = tilt_error_sensor(q_est[ok], q_true[ok])
        B = _plane_basis(v)
        e2 = np.einsum("nij,ni->nj", B, e)
        P2 = np.einsum("nij,njk,nkl->nil", B.transpose(0, 2, 1), P[ok], B)
        out[ok] = _quadratic_form(e2, P2)
        return out, 2
    r_est = Rotation.from_quat(q_est[ok], scalar_first=True)
    r_true = Rotation.from_quat(q_true[ok], scalar_first=True)
    e = (r_est.inv() * r_true).as_rotvec()
    out[ok] = _quadratic_form(e, P[ok])
    return out, 3


def nis_samples(estimate) -> tuple[np.ndarray, int]:
    """Per-sample NIS (N,) (NaN where the filter made no update) and its dof."""
    d = estimate.diagnostics
    if d is None:
        raise ValueError("the estimate has no innovation diagnostics (not a Kalman-type filter)")
    y = np.asarray(d.innovation, dtype=np.float64)
    S = np.asarray(d.innovation_cov, dtype=np.float64)
    return _quadratic_form(y, S), int(d.innovation_dof)


# ---------------------------------------------------------------------------------------------
# one run
# ---------------------------------------------------------------------------------------------


@dataclass
class Consistency:
    """NEES (None without a truth) and NIS of one run; ``to_dict()`` for JSON."""

    nees: ChiSquareStat | None
    nis: ChiSquareStat | None

    def to_dict(self) -> dict:
        return {
            "nees": None if self.nees is None else self.nees.to_dict(),
            "nis": None if self.nis is None else self.nis.to_dict(),
            "confidence": CONFIDENCE,
        }


def has_diagnostics(estimate) -> bool:
    return getattr(estimate, "diagnostics", None) is not None


def consistency(
    estimate, truth=None, *, window_s=None, settle_s: float = 0.0, heading_free: bool = True, prepared=None
) -> Consistency:
    """NEES and NIS of ``estimate`` over the samples :func:`imusim.analysis.scoring.scoring.score` scores.

    Parameters
    ----------
    estimate : AttitudeEstimate with ``diagnostics``
    truth : GroundTruth or None
        None: NIS only (its samples: ``window_s`` and ``settle_s`` alone).
    window_s, settle_s : as :func:`imusim.analysis.scoring.scoring.score`
    heading_free : bool
        See :func:`nees_samples`.
    prepared : (q_true, usable, ypr_true) or None
        :func:`~imusim.analysis.scoring.scoring.truth_for_scoring` on the estimate's times, if already
        computed.
    """
    t = np.asarray(estimate.t_s, dtype=np.float64)
    nis, m_dof = nis_samples(estimate)
    nis_mask = scoring_mask(t, np.ones(len(t), bool), window_s=window_s, settle_s=settle_s)
    nis_mask[:1] = False  # the first innovation compares the start with itself
    nees_stat = None
    if truth is not None or prepared is not None:
        q_true, usable, ypr_true = prepared if prepared is not None else truth_for_scoring(truth, t)
        mask = scoring_mask(t, usable, window_s=window_s, settle_s=settle_s)
        nees, d_dof = nees_samples(estimate, q_true, ypr_true, heading_free=heading_free)
        nees_stat = chi_square_stat(nees[mask], d_dof)
    return Consistency(nees=nees_stat, nis=chi_square_stat(nis[nis_mask], m_dof))


def score_consistency(
    estimate,
    truth,
    *,
    window_s=None,
    settle_s: float = 0.0,
    truth_offset_s: float | None = 0.0,
    max_truth_gap_s: float | None = None,
) -> dict:
    """``{"consistency": Consistency.to_dict()}`` for a Kalman-type estimate, ``{}`` otherwise
    (what ``score`` adds to its result), with the truth brought onto the estimate's times as
    ``score`` does (``truth_offset_s``, ``max_truth_gap_s``). An error-state filter is tested
    on its tilt (the 6-axis filters have no heading reference)."""
    if not has_diagnostics(estimate):
        return {}
    prepared = truth_for_scoring(
        truth,
        np.asarray(estimate.t_s, dtype=np.float64),
        offset_s=truth_offset_s or 0.0,
        max_gap_s=max_truth_gap_s,
    )
    c = consistency(estimate, window_s=window_s, settle_s=settle_s, heading_free=True, prepared=prepared)
    return {"consistency": c.to_dict()}


def format_consistency(doc: dict) -> str:
    """Text lines of :meth:`Consistency.to_dict` (for ``score``)."""
    lines = []
    for key, label in (("nees", "NEES (attitude vs truth)"), ("nis", "NIS (innovations)")):
        s = doc.get(key)
        if s is None:
            continue
        lines.append(
            f"{label}: mean {s['mean']:.3g} (dof {s['dof']:g}; 95 % band of the mean "
            f"{s['band_mean'][0]:.3g}..{s['band_mean'][1]:.3g}), "
            f"{100 * s['hit_rate']:.1f} % of {s['n_samples']:.0f} samples inside the "
            f"per-sample band {s['band_sample'][0]:.3g}..{s['band_sample'][1]:.3g}"
        )
    return "\n".join(lines)


__all__ = [
    "ChiSquareStat",
    "Consistency",
    "chi2_band",
    "chi_square_stat",
    "consistency",
    "format_consistency",
    "has_diagnostics",
    "nees_samples",
    "nis_samples",
    "pool",
    "score_consistency",
    "tilt_error_sensor",
]
