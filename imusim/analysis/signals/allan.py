"""Overlapping Allan deviation of a rate signal (IEEE Std 952 / 1554 style).

For samples ``y[k]`` at interval ``tau0`` and the integrated signal ``theta[k] = tau0 * sum(y[:k])``
(``theta[0] = 0``), the overlapping Allan variance at ``tau = m * tau0`` is::

    AVAR(tau) = sum_k (theta[k + 2m] - 2 theta[k + m] + theta[k])^2 / (2 tau^2 (N - 2m + 1))

(the sum runs over the N - 2m + 1 overlapping windows of the N + 1 integrated values). White noise
of density N gives ``ADEV(tau) = N / sqrt(tau)`` (slope -1/2, ``N`` at tau = 1 s); a rate random
walk of density K gives ``K * sqrt(tau / 3)`` (slope +1/2); quantisation of step q at rate fs adds
``sqrt(3) q / (fs tau)``-ish at short tau.

Noise parameters (:func:`fit_noise`)
------------------------------------
The three slopes of a gyro or accelerometer's Allan variance (IEEE Std 952-1997, Annex C; N. El-
Sheimy, H. Hou, X. Niu, "Analysis and modeling of inertial sensors using Allan variance", IEEE
Trans. Instrum. Meas. 57(1), 2008)::

    AVAR(tau) = N^2 / tau  +  (2 ln 2 / pi) B^2  +  K^2 tau / 3
                 slope -1/2       slope 0            slope +1/2   (in ADEV)

``N`` the white-noise density [u/sqrt(Hz)] (the profile's ``noise_density``, Kalibr's
``*_noise_density``), ``B`` the bias instability [u] (flicker floor: ADEV = 0.664 B), ``K`` the
rate random walk [u/sqrt(s)] (the profile's ``bias_random_walk``, Kalibr's ``*_random_walk``
[u/s/sqrt(Hz)]: the same number). The integer counts of a rate sensor add independent rounding
errors of variance ``LSB^2 / 12`` per sample: white, so they are part of the fitted N
(``N^2 = N_sensor^2 + LSB^2 / (12 fs)``), as in a per-sample standard deviation.

The fit: weighted least squares of the three non-negative coefficients of the AVAR model on the
cluster times (scipy's ``nnls``), each AVAR point weighted by its uncertainty
``sigma(AVAR) = 2 AVAR_model / sqrt(2 (N / m - 1))`` (IEEE 952's ``sigma(ADEV) / ADEV =
1 / sqrt(2 (K - 1))`` for K = N / m clusters, a conservative count for the overlapping
estimator), iterated with the model's AVAR in the weights (weights from the data would favour
points that came out low). The uncertainties are the least-squares ones (the covariance of the
coefficients), with the points of one octave counted as one independent point (the AVAR at
neighbouring cluster times is strongly correlated): approximate, not a rigorous interval.
A coefficient the data do not support (fitted as 0) is reported as 0 with the 1-sigma upper
bound in its uncertainty.

The white line ``N^2 / tau`` holds only above the noise's correlation time. A sensor whose noise
is low-passed before it is sampled (the ADXL345's ends near ODR / 2; a profile's
``noise_bandwidth_hz``) lies below that line at the first cluster times and reaches it within a
few samples; the fit's most precise points would read that bend as a bias instability, which
then takes the place of the random walk at long tau (K 25-30 % low on 2 simulated hours). So the
fit starts at ``min_tau_samples`` sample periods (10: 0.1 s at 100 Hz, where a first-order
corner at ODR / 2 leaves < 1 % of AVAR), in the spirit of IEEE 952 reading N off the -1/2 line
at 1 s. ``N`` is then the density at low frequency, the one a filter's Q and R need: for the
first-order noise of a profile ``N sqrt((1 + a) / (1 - a))`` (``a = exp(-2 pi f dt)``), above
the per-sample ``N`` of its ``noise_density``
(:func:`imusim.sensor.profile.low_frequency_noise_density`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

FLICKER_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)  # ADEV floor / B = 0.664


def octave_taus(n_samples: int, tau0_s: float, per_octave: int = 4) -> np.ndarray:
    """Cluster times tau = m * tau0 [s], m log-spaced from 1 to (N - 1) / 2, unique integers."""
    if n_samples < 3:
        return np.zeros(0)
    m_max = (n_samples - 1) // 2
    m = np.unique(
        np.round(np.logspace(0, np.log2(m_max), int(np.log2(m_max) * per_octave) + 1, base=2.0)).astype(
            np.int64
        )
    )
    return m[(m >= 1) & (m <= m_max)] * tau0_s


@nb.njit(cache=True, parallel=True)
def _adev_kernel(theta, m, tau0):
    """(T, C) overlapping ADEV of the integrated series theta (C, N + 1) (one contiguous row per
    channel) at cluster sizes m (T,): one pass per tau without temporaries, taus in parallel."""
    n = theta.shape[1] - 1
    C = theta.shape[0]
    out = np.empty((len(m), C))
    for i in nb.prange(len(m)):
        mi = m[i]
        cnt = n + 1 - 2 * mi
        tau = mi * tau0
        for c in range(C):
            th = theta[c]
            acc = 0.0
            for k in range(cnt):
                d = th[k + 2 * mi] - 2.0 * th[k + mi] + th[k]
                acc += d * d
            out[i, c] = np.sqrt(acc / (2.0 * tau * tau * cnt))
    return out


def allan_deviation(y, rate_hz: float, taus_s=None) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation.

    Parameters
    ----------
    y : (N,) or (N, C) float
        Rate samples (e.g. gyro rad/s, accelerometer m/s^2) at a constant rate.
    rate_hz : float
        Sample rate [Hz]; tau0 = 1 / rate_hz.
    taus_s : array_like, optional
        Cluster times [s]; each is rounded to a whole number of samples m >= 1 (duplicates and
        m > (N - 1) / 2 are dropped). Default: :func:`octave_taus`.

    Returns
    -------
    taus_s : (T,) float
        The cluster times used [s] (m * tau0).
    adev : (T,) or (T, C) float
        Allan deviation, in the unit of ``y``.
    """
    y = np.asarray(y, dtype=np.float64)
    one_d = y.ndim == 1
    if one_d:
        y = y[:, None]
    if y.ndim != 2:
        raise ValueError(f"y must be (N,) or (N, C), got shape {y.shape}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    n = len(y)
    tau0 = 1.0 / rate_hz
    if taus_s is None:
        taus_s = octave_taus(n, tau0)
    m = np.unique(np.round(np.asarray(taus_s, dtype=float) / tau0).astype(np.int64))
    m = m[(m >= 1) & (2 * m <= n)]
    # integrate around the mean: same differences, much smaller rounding in the cumulative sum
    theta = np.zeros((n + 1, y.shape[1]))
    np.cumsum((y - y.mean(axis=0)) * tau0, axis=0, out=theta[1:])
    adev = _adev_kernel(np.ascontiguousarray(theta.T), m.astype(np.int64), tau0)
    taus = m * tau0
    return taus, (adev[:, 0] if one_d else adev)


def white_noise_density(y, rate_hz: float, tau_s: float = 1.0) -> np.ndarray:
    """Read the white-noise density off the Allan deviation: ``ADEV(tau) * sqrt(tau)``.

    Parameters
    ----------
    y : (N,) or (N, C) float
        Rate samples in unit [u].
    rate_hz : float
        Sample rate [Hz].
    tau_s : float
        Cluster time [s]; at 1 s the Allan deviation of white noise equals its density.

    Returns
    -------
    float or (C,) float
        Density [u/sqrt(Hz)] (valid where white noise dominates at ``tau_s``).
    """
    taus, adev = allan_deviation(y, rate_hz, [tau_s])
    if len(taus) == 0:
        raise ValueError("series too short for this tau")
    return adev[0] * np.sqrt(taus[0])


@dataclass(frozen=True)
class NoiseFit:
    """The three noise parameters of one axis, each with its 1-sigma uncertainty.

    Attributes
    ----------
    white_density, white_density_sigma : float        N [u/sqrt(Hz)]
    bias_instability, bias_instability_sigma : float  B [u]
    random_walk, random_walk_sigma : float            K [u/sqrt(s)]
    """

    white_density: float
    white_density_sigma: float
    bias_instability: float
    bias_instability_sigma: float
    random_walk: float
    random_walk_sigma: float

    def adev_lines(self, taus_s) -> dict:
        """ADEV of each fitted term and of their sum on ``taus_s`` [s]: the -1/2, 0, +1/2 lines."""
        t = np.asarray(taus_s, dtype=np.float64)
        white = self.white_density / np.sqrt(t)
        flat = np.full_like(t, FLICKER_FLOOR * self.bias_instability)
        walk = self.random_walk * np.sqrt(t / 3.0)
        return {
            "white": white,
            "bias_instability": flat,
            "random_walk": walk,
            "model": np.sqrt(white**2 + flat**2 + walk**2),
        }


def adev_relative_sigma(n_samples: int, taus_s, rate_hz: float) -> np.ndarray:
    """(T,) relative 1-sigma uncertainty of ADEV at each tau: ``1 / sqrt(2 (N / m - 1))``."""
    m = np.round(np.asarray(taus_s, dtype=np.float64) * rate_hz)
    k = np.maximum(n_samples / m - 1.0, 1.0)
    return 1.0 / np.sqrt(2.0 * k)


def fit_noise(
    taus_s,
    adev,
    n_samples: int,
    rate_hz: float,
    *,
    per_octave: float = 4.0,
    iterations: int = 5,
    min_tau_samples: float = 10.0,
) -> NoiseFit:
    """Fit N, B and K to one axis's Allan deviation (module docstring).

    Parameters
    ----------
    taus_s : (T,) [s]; adev : (T,) [u]
        From :func:`allan_deviation` (T >= 3).
    n_samples : int
        Samples of the series (for the uncertainty of each point).
    rate_hz : float
        Its sample rate [Hz].
    per_octave : float
        Cluster times per octave of ``taus_s``: the points of one octave are counted as one
        independent point in the uncertainties (their covariance is scaled by it).
    min_tau_samples : float
        The shortest cluster time fitted, in sample periods (module docstring); fewer than 3
        points above it: the 3 shortest cluster times are used.
    """
    from scipy.optimize import nnls

    t = np.asarray(taus_s, dtype=np.float64)
    avar = np.asarray(adev, dtype=np.float64) ** 2
    ok = np.isfinite(avar) & (t > 0)
    t, avar = t[ok], avar[ok]
    if len(t) < 3:
        raise ValueError("need the Allan deviation at 3 or more cluster times")
    above = t >= min_tau_samples / rate_hz * (1.0 - 1e-9)
    if np.count_nonzero(above) >= 3:
        t, avar = t[above], avar[above]
    else:
        t, avar = t[:3], avar[:3]
    A = np.column_stack([1.0 / t, np.full_like(t, FLICKER_FLOOR**2), t / 3.0])
    rel = 2.0 * adev_relative_sigma(n_samples, t, rate_hz)  # of AVAR: twice that of ADEV
    model = avar.copy()
    coef = np.zeros(3)
    for _ in range(iterations):
        w = 1.0 / (rel * np.maximum(model, 1e-300))
        coef, _ = nnls(A * w[:, None], avar * w)
        model = A @ coef
        if not np.all(model > 0):
            model = avar.copy()
    w = 1.0 / (rel * np.maximum(model, 1e-300))
    Aw = A * w[:, None]
    cov = np.linalg.pinv(Aw.T @ Aw) * max(float(per_octave), 1.0)
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))

    def root(c, s):
        # x = sqrt(c): sigma_x = sigma_c / (2 x); at c = 0 the 1-sigma upper bound sqrt(sigma_c)
        if c > 0:
            x = math.sqrt(c)
            return x, min(s / (2.0 * x), math.sqrt(s)) if s > 0 else 0.0
        return 0.0, math.sqrt(s)

    n, n_s = root(coef[0], sig[0])
    b, b_s = root(coef[1], sig[1])
    k, k_s = root(coef[2], sig[2])
    return NoiseFit(
        white_density=n,
        white_density_sigma=n_s,
        bias_instability=b,
        bias_instability_sigma=b_s,
        random_walk=k,
        random_walk_sigma=k_s,
    )


AXES = ("x", "y", "z")


@dataclass(frozen=True)
class AllanResult:
    """Allan deviation and noise fits of a recording's six channels.

    Attributes
    ----------
    source : str
    rate_hz : float          (N - 1) / span of the timestamps [Hz]
    n_samples : int
    duration_s : float
    taus_s : (T,) [s]
    gyro_adev_rad_s : (T, 3) [rad/s];  acc_adev_m_s2 : (T, 3) [m/s^2]
    gyro_fit, acc_fit : tuple of 3 NoiseFit (x, y, z)
    """

    source: str
    rate_hz: float
    n_samples: int
    duration_s: float
    taus_s: np.ndarray
    gyro_adev_rad_s: np.ndarray
    acc_adev_m_s2: np.ndarray
    gyro_fit: tuple
    acc_fit: tuple

    def to_dict(self) -> dict:
        def fits(fs, unit):
            return {
                ax: {
                    "white_density": f.white_density,
                    "white_density_sigma": f.white_density_sigma,
                    "bias_instability": f.bias_instability,
                    "bias_instability_sigma": f.bias_instability_sigma,
                    "random_walk": f.random_walk,
                    "random_walk_sigma": f.random_walk_sigma,
                }
                for ax, f in zip(AXES, fs)
            } | {
                "units": {
                    "white_density": f"{unit}/sqrt(Hz)",
                    "bias_instability": unit,
                    "random_walk": f"{unit}/sqrt(s)",
                }
            }

        return {
            "source": self.source,
            "rate_hz": self.rate_hz,
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "taus_s": self.taus_s,
            "gyro_adev_rad_s": self.gyro_adev_rad_s,
            "acc_adev_m_s2": self.acc_adev_m_s2,
            "gyroscope": fits(self.gyro_fit, "rad/s"),
            "accelerometer": fits(self.acc_fit, "m/s^2"),
        }


def allan_of_recording(path, *, skip_bad_lines: bool = False, per_octave: int = 4, **options) -> AllanResult:
    """:func:`allan_of_stream` of any supported recording, read through the one door
    (:func:`imusim.formats.recording.read_recording`, ``**options`` its ``units``, ``strict``).

    Raises
    ------
    UserError
        An unreadable recording, or one too short for an Allan deviation (naming the file).
    """
    from imusim.core.errors import UserError
    from imusim.formats.recording import read_recording

    stream = read_recording(path, skip_bad_lines=skip_bad_lines, keep_counts=False, **options).stream
    try:
        return allan_of_stream(stream, per_octave=per_octave)
    except ValueError as exc:
        raise UserError(str(exc), path=path) from None


def allan_of_stream(stream, *, per_octave: int = 4) -> AllanResult:
    """:class:`AllanResult` of an :class:`~imusim.core.types.ImuStream` (a still recording).

    The rate is ``(N - 1) / span`` of its timestamps (the samples are taken as evenly spaced:
    host-timestamp jitter does not move the sensor's own clock).

    Raises
    ------
    ValueError
        Fewer than 16 samples, or a span that is not positive.
    """
    t = np.asarray(stream.t_s, dtype=np.float64)
    n = len(t)
    if n < 16:
        raise ValueError(f"an Allan deviation needs a longer recording ({n} samples)")
    span = float(t[-1] - t[0])
    if not span > 0:
        raise ValueError("the timestamps do not advance")
    rate = (n - 1) / span
    taus, adev = allan_deviation(
        np.column_stack([stream.gyro_rad_s, stream.acc_m_s2]), rate, octave_taus(n, 1.0 / rate, per_octave)
    )
    g, a = adev[:, :3], adev[:, 3:]
    gf = tuple(fit_noise(taus, g[:, i], n, rate, per_octave=per_octave) for i in range(3))
    af = tuple(fit_noise(taus, a[:, i], n, rate, per_octave=per_octave) for i in range(3))
    return AllanResult(
        source=str(getattr(stream, "source", "")),
        rate_hz=rate,
        n_samples=n,
        duration_s=span,
        taus_s=taus,
        gyro_adev_rad_s=g,
        acc_adev_m_s2=a,
        gyro_fit=gf,
        acc_fit=af,
    )


def _num(x: float) -> str:
    return repr(float(x)) if x == 0 or 1e-3 <= abs(x) < 1e4 else f"{x:.6e}"


def kalibr_imu_yaml(result: AllanResult, rostopic: str = "/imu0") -> str:
    """Kalibr's ``imu.yaml`` from the fits: continuous-time densities in Kalibr's units.

    ``*_noise_density`` is N [u/sqrt(Hz)], ``*_random_walk`` is K [u/s/sqrt(Hz)] = [u/sqrt(s)]
    (the same number as the profile's ``bias_random_walk``); the value is the largest axis (as
    :func:`imusim.formats.export.euroc.kalibr_noise`). Kalibr multiplies its discrete noise by
    sqrt(rate) itself: do not convert.
    """
    from imusim.formats.export.euroc import kalibr_noise
    from types import SimpleNamespace

    def tri(fits):
        return SimpleNamespace(
            noise_density=[f.white_density for f in fits], bias_random_walk=[f.random_walk for f in fits]
        )

    prof = SimpleNamespace(gyro=tri(result.gyro_fit), acc=tri(result.acc_fit))
    units = {
        "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
        "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
        "gyroscope_noise_density": "rad/s/sqrt(Hz)",
        "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
    }
    sig = {
        "accelerometer_noise_density": ("acc_fit", "white_density_sigma"),
        "accelerometer_random_walk": ("acc_fit", "random_walk_sigma"),
        "gyroscope_noise_density": ("gyro_fit", "white_density_sigma"),
        "gyroscope_random_walk": ("gyro_fit", "random_walk_sigma"),
    }
    noise = kalibr_noise(prof)
    lines = [
        f"# Kalibr IMU noise model from the Allan deviation of {result.source}",
        f"# ({result.n_samples} samples, {result.duration_s:.1f} s, {result.rate_hz:.4f} Hz);"
        " continuous-time densities, the largest of x, y, z.",
        f"rostopic: {rostopic}",
        f"update_rate: {_num(result.rate_hz)}  # Hz",
    ]
    for key in (
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
    ):
        value, axes = noise[key]
        attr, s_attr = sig[key]
        sigmas = [getattr(f, s_attr) for f in getattr(result, attr)]
        lines.append(
            f"{key}: {_num(value)}  # [{units[key]}]; x, y, z = "
            + ", ".join(f"{_num(a)} +- {_num(s)}" for a, s in zip(axes, sigmas))
        )
    return "\n".join(lines) + "\n"


def profile_fragment(result: AllanResult) -> str:
    """The fits as the ``[accelerometer]`` / ``[gyroscope]`` keys of a profile TOML file.

    ``noise_density`` and ``bias_random_walk`` are written; the bias instability is a comment
    (the profile's ``bias_instability`` is a Gauss-Markov sigma with a correlation time, not the
    flicker floor B the Allan deviation gives).
    """

    def axes(vals):
        return "[" + ", ".join(_num(v) for v in vals) + "]"

    out = [
        f"# Noise parameters from the Allan deviation of {result.source} "
        f"({result.duration_s:.1f} s at {result.rate_hz:.4f} Hz); paste into a profile."
    ]
    for table, fits, u in (
        ("accelerometer", result.acc_fit, "m/s^2"),
        ("gyroscope", result.gyro_fit, "rad/s"),
    ):
        out += ["", f"[{table}]"]
        out.append(
            f"noise_density = {axes([f.white_density for f in fits])}  # {u}/sqrt(Hz); "
            "+- " + ", ".join(_num(f.white_density_sigma) for f in fits)
        )
        out.append(
            f"bias_random_walk = {axes([f.random_walk for f in fits])}  # {u}/sqrt(s); "
            "+- " + ", ".join(_num(f.random_walk_sigma) for f in fits)
        )
        out.append(
            f"# bias instability (flicker floor B, ADEV = 0.664 B) = "
            f"{axes([f.bias_instability for f in fits])} {u}; +- "
            + ", ".join(_num(f.bias_instability_sigma) for f in fits)
        )
    return "\n".join(out) + "\n"


def format_fits(result: AllanResult) -> str:
    """Plain-text table of the six fits (for the ``allan`` command)."""
    lines = [
        f"{result.source}: {result.n_samples} samples, {result.duration_s:.1f} s, "
        f"{result.rate_hz:.4f} Hz; Allan deviation fits (1-sigma)",
        f"{'channel':8s} {'noise density N':>26s} {'bias instability B':>24s} {'random walk K':>24s}",
    ]
    for name, fits, u in (("gyro", result.gyro_fit, "rad/s"), ("acc", result.acc_fit, "m/s^2")):
        for ax, f in zip(AXES, fits):
            lines.append(
                f"{name + '_' + ax:8s} {f.white_density:11.4g} +- "
                f"{f.white_density_sigma:<9.2g}  {f.bias_instability:9.3g} +- "
                f"{f.bias_instability_sigma:<9.2g}  {f.random_walk:9.3g} +- "
                f"{f.random_walk_sigma:<9.2g}"
            )
        lines.append(
            f"{'':8s} {'[' + u + '/sqrt(Hz)]':>26s} {'[' + u + ']':>24s} {'[' + u + '/sqrt(s)]':>24s}"
        )
    return "\n".join(lines)


__all__ = [
    "AllanResult",
    "format_fits",
    "NoiseFit",
    "adev_relative_sigma",
    "allan_deviation",
    "allan_of_recording",
    "allan_of_stream",
    "fit_noise",
    "kalibr_imu_yaml",
    "octave_taus",
    "profile_fragment",
    "white_noise_density",
]
