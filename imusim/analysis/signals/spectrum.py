"""Vibration spectrum of an IMU stream: Welch PSD per axis, rotor-harmonic labels, vibration metrics.

* PSD: :func:`scipy.signal.welch` per axis (Hann window, half overlap), on the stream's sample
  index with the mean rate ``(N - 1) / span`` (the samples are taken on the sensor's clock; the
  host timestamps only add delivery jitter). Units: (m/s^2)^2/Hz and (rad/s)^2/Hz.
* Spectrogram of the accelerometer (:func:`scipy.signal.spectrogram`) for runs longer than
  :data:`SPECTROGRAM_MIN_S`: in a flight the rotor lines move with the manoeuvre.
* Rotor harmonics: when the dataset's metadata (``NAME.json``, written by a run with rotor
  vibration) has the rotor speeds, the lines ``k f_rotor`` (k = 1 .. 2 x blades) are folded
  through the chip's rates (output register, then the host's reads:
  ``fold(f, fs) = |f - fs round(f / fs)|``) to where they land in this stream, and PSD peaks
  within two frequency bins of a folded line are labelled with it.
* Metrics: the accelerometer vibration level of ArduPilot (``VIBE``; AP_InertialSensor's
  calc_vibration_and_clipping): per axis ``sqrt(LPF_2Hz((a - LPF_5Hz(a))^2))`` with first-order
  low-passes, m/s^2 (ArduPilot: below 15 good, above 30 a problem); and clip counts, the samples
  at the full-scale counts of the profile, plus the internal samples the chip clipped (metadata).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from imusim.core.errors import UserError
from imusim.core.types import ImuStream

CHANNELS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
UNITS = {"acc": "m/s^2", "gyro": "rad/s"}
SPECTROGRAM_MIN_S = 20.0
VIBE_FLOOR_HZ = 5.0
VIBE_HZ = 2.0
_TABLES = {"acc": "accelerometer", "gyro": "gyroscope"}


@dataclass
class Peak:
    """A PSD peak: channel, frequency [Hz], amplitude of the line [unit, sine amplitude], and the
    rotor harmonic it is (``"2x (from 127.4 Hz)"``) or ``""``."""

    channel: str
    f_hz: float
    amplitude: float
    label: str = ""


ROTOR_NAMES = ("fr", "fl", "bl", "br")


@dataclass
class RotorLine:
    """A rotor harmonic: the rotor, order k, true frequency [Hz] and where it lands per triad
    (``{"acc": Hz, "gyro": Hz}``)."""

    rotor: str
    k: int
    f_hz: float
    folded_hz: dict = field(default_factory=dict)


@dataclass
class Spectrum:
    """The result of :func:`analyse`.

    Attributes
    ----------
    rate_hz : float
        Mean sample rate [Hz].
    duration_s : float
    freqs_hz : (F,) float
        Welch frequencies [Hz].
    psd : dict[str, (F,) float]
        Per channel, [unit^2/Hz] (``acc_*``: (m/s^2)^2/Hz, ``gyro_*``: (rad/s)^2/Hz).
    peaks : list of Peak
        The largest peaks per channel (at most ``n_peaks``).
    rotor_hz : (4,) float or None
        Median rotor speeds fr, fl, bl, br [Hz] from the metadata.
    rotor_lines : list of RotorLine
    vibe_m_s2 : (3,) float
        ArduPilot's vibration level per accelerometer axis, averaged over the run [m/s^2].
    vibe_max_m_s2 : (3,) float
        Its maximum over the run [m/s^2].
    clip_samples : dict[str, list[int]] or None
        Output samples at full scale per triad and axis (None when the range is unknown).
    clip_internal : dict[str, list[int]] or None
        Internal samples the chip clipped (metadata of a run with the chip path).
    spectrogram : tuple (t_s (T,), f_hz (F2,), Sxx (3, F2, T) (m/s^2)^2/Hz) or None
    n_samples : int
        Samples analysed.
    """

    rate_hz: float
    duration_s: float
    freqs_hz: np.ndarray
    psd: dict
    peaks: list
    rotor_hz: np.ndarray | None
    rotor_lines: list
    vibe_m_s2: np.ndarray
    vibe_max_m_s2: np.ndarray
    clip_samples: dict | None
    clip_internal: dict | None
    spectrogram: tuple | None = None
    n_samples: int = 0

    def as_dict(self) -> dict:
        """JSON-ready summary (no arrays of the PSD itself)."""
        return {
            "rate_hz": self.rate_hz,
            "duration_s": self.duration_s,
            "resolution_hz": float(self.freqs_hz[1] - self.freqs_hz[0]),
            "rotor_hz": None if self.rotor_hz is None else self.rotor_hz.tolist(),
            "rotor_lines": [
                {"rotor": r.rotor, "k": r.k, "f_hz": r.f_hz, "folded_hz": r.folded_hz}
                for r in self.rotor_lines
            ],
            "peaks": [
                {
                    "channel": p.channel,
                    "f_hz": p.f_hz,
                    "amplitude": p.amplitude,
                    "unit": UNITS[p.channel[:-2]],
                    "label": p.label,
                }
                for p in self.peaks
            ],
            "vibe_m_s2": dict(zip("xyz", self.vibe_m_s2.tolist())),
            "vibe_max_m_s2": dict(zip("xyz", self.vibe_max_m_s2.tolist())),
            "clip_samples": self.clip_samples,
            "clip_internal_samples": self.clip_internal,
        }


def fold(f_hz: float, fs_hz: float) -> float:
    """Where a tone at ``f_hz`` appears after sampling at ``fs_hz`` [Hz]: in [0, fs/2]."""
    return abs(f_hz - fs_hz * round(f_hz / fs_hz))


def vibe_levels(acc_m_s2: np.ndarray, rate_hz: float) -> np.ndarray:
    """(N, 3) ArduPilot vibration level per sample [m/s^2]: sqrt(LPF_2Hz((a - LPF_5Hz(a))^2)).

    First-order low-passes ``y += alpha (x - y)``, ``alpha = dt / (dt + 1 / (2 pi fc))``, as
    ArduPilot's LowPassFilter, started at the first sample.
    """
    a = np.asarray(acc_m_s2, dtype=float)
    dt = 1.0 / rate_hz

    def lpf(x, fc):
        alpha = dt / (dt + 1.0 / (2 * math.pi * fc))
        zi = (1 - alpha) * x[0]
        return signal.lfilter([alpha], [1.0, -(1 - alpha)], x, axis=0, zi=zi[None])[0]

    diff2 = (a - lpf(a, VIBE_FLOOR_HZ)) ** 2
    return np.sqrt(np.maximum(lpf(diff2, VIBE_HZ), 0.0))


def dataset_meta(path) -> dict:
    """``NAME.json`` beside ``NAME.txt`` as a dict ({} when absent or unreadable)."""
    from imusim.formats.dataset import DatasetRef

    meta = DatasetRef.beside(path).meta_path
    if not meta.is_file():
        return {}
    try:
        doc = json.loads(meta.read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def _full_scale(meta: dict):
    """{triad: (counts_min, counts_max)} of the profile the metadata names, or None."""
    from imusim.sensor.profile import load_profile

    src = meta.get("profile_path") or meta.get("profile")
    if not src:
        return None
    try:
        prof = load_profile(src)
    except UserError:
        return None
    out = {}
    for short, attr in (("acc", "acc"), ("gyro", "gyro")):
        t = getattr(prof, attr)
        if t.counts_min is not None:
            out[short] = (t.counts_min, t.counts_max)
    return out or None


def analyse(
    stream: ImuStream,
    meta: dict | None = None,
    *,
    nperseg: int | None = None,
    n_peaks: int = 6,
    spectrogram: bool | None = None,
) -> Spectrum:
    """Welch PSD, labelled peaks and vibration metrics of ``stream``.

    Parameters
    ----------
    stream : ImuStream
        At least 64 samples.
    meta : dict, optional
        The dataset's metadata (:func:`dataset_meta`), for rotor speeds, chip rates and range.
    nperseg : int, optional
        Welch segment length [samples] (default: the largest power of two <= N / 8, at least
        64: about 16 averages).
    n_peaks : int
        Peaks kept per channel.
    spectrogram : bool, optional
        Compute the accelerometer spectrogram (default: for runs of at least 20 s).
    """
    meta = meta or {}
    n = len(stream)
    if n < 64:
        raise UserError(f"{n} samples: a spectrum needs at least 64", path=stream.source or None)
    rate = stream.rate_hz
    if not rate > 0:
        raise UserError("the stream's timestamps do not advance", path=stream.source or None)
    if nperseg is None:
        nperseg = max(64, 1 << int(math.floor(math.log2(max(n // 8, 64)))))
    nperseg = min(nperseg, n)
    data = {f"acc_{a}": stream.acc_m_s2[:, i] for i, a in enumerate("xyz")}
    data.update({f"gyro_{a}": stream.gyro_rad_s[:, i] for i, a in enumerate("xyz")})
    psd = {}
    freqs = None
    for ch in CHANNELS:
        freqs, psd[ch] = signal.welch(
            data[ch], fs=rate, window="hann", nperseg=nperseg, detrend="constant", scaling="density"
        )
    df = float(freqs[1] - freqs[0])
    vib = meta.get("vibration") if isinstance(meta.get("vibration"), dict) else None
    rotor_hz, lines = None, []
    if vib and vib.get("rotor_speed_median_hz"):
        rotor_hz = np.asarray(vib["rotor_speed_median_hz"], dtype=float)
        chips = vib.get("chip", {})
        for k in range(1, 2 * int(vib.get("blades", 2)) + 1):
            for rotor, f1 in zip(ROTOR_NAMES, rotor_hz):
                folded = {}
                for short, table in _TABLES.items():
                    f = k * float(f1)
                    odr = chips.get(table, {}).get("output_data_rate_hz")
                    if odr:
                        f = fold(f, odr)
                    folded[short] = fold(f, rate)
                lines.append(RotorLine(rotor, k, k * float(f1), folded))
    peaks = []
    for ch in CHANNELS:
        p = psd[ch]
        idx, _ = signal.find_peaks(p, prominence=np.median(p) * 10)
        idx = idx[np.argsort(p[idx])[::-1][:n_peaks]]
        for i in sorted(idx):
            f = float(freqs[i])
            label = ""
            near = [ln for ln in lines if abs(ln.folded_hz[ch[:-2]] - f) <= 2 * df]
            if near:  # the nearest order; every rotor whose line of that order is this close
                k = min(near, key=lambda ln: abs(ln.folded_hz[ch[:-2]] - f)).k
                same = [ln for ln in near if ln.k == k]
                rotors = ",".join(ln.rotor for ln in same)
                f_src = np.mean([ln.f_hz for ln in same])
                label = f"{k}x {rotors} (from {f_src:.1f} Hz)"
            # a density integrates to the power: a Hann line spans +-2 bins, sine power A^2 / 2
            amp = math.sqrt(2.0 * p[max(i - 2, 0) : i + 3].sum() * df)
            peaks.append(Peak(ch, f, amp, label))
    levels = vibe_levels(stream.acc_m_s2, rate)
    fs = _full_scale(meta)
    clip = None
    if fs is not None:
        clip = {}
        for short, counts in (("acc", stream.acc_counts), ("gyro", stream.gyro_counts)):
            if short in fs and counts is not None:
                lo, hi = fs[short]
                clip[short] = ((counts <= lo) | (counts >= hi)).sum(axis=0).tolist()
    clip_int = None
    if vib and vib.get("chip"):
        clip_int = {
            short: vib["chip"][table]["clipped_internal_samples"]
            for short, table in _TABLES.items()
            if table in vib["chip"]
        }
    duration = stream.duration_s
    spec = None
    if spectrogram if spectrogram is not None else duration >= SPECTROGRAM_MIN_S:
        seg = min(n, max(64, int(round(rate))))  # 1 s windows
        f2, t2, sxx = signal.spectrogram(
            stream.acc_m_s2.T, fs=rate, window="hann", nperseg=seg, noverlap=seg // 2, scaling="density"
        )
        spec = (t2, f2, sxx)
    return Spectrum(
        rate_hz=float(rate),
        duration_s=float(duration),
        freqs_hz=freqs,
        psd=psd,
        peaks=peaks,
        rotor_hz=rotor_hz,
        rotor_lines=lines,
        vibe_m_s2=levels.mean(axis=0),
        vibe_max_m_s2=levels.max(axis=0),
        clip_samples=clip,
        clip_internal=clip_int,
        spectrogram=spec,
        n_samples=n,
    )


def analyse_recording(path, *, skip_bad_lines: bool = False, **options) -> Spectrum:
    """:func:`analyse` of any supported recording, read through the one door
    (:func:`imusim.formats.recording.read_recording`), with its dataset's metadata
    (:func:`dataset_meta`: rotor speeds, chip rates, range) where it has one; ``**options``:
    :func:`~imusim.formats.recording.read_recording`'s (``units``, ``strict``)."""
    from imusim.formats.recording import read_recording

    rec = read_recording(path, skip_bad_lines=skip_bad_lines, **options)  # the counts: clipping at full scale
    return analyse(rec.stream, dataset_meta(rec.path))


__all__ = [
    "CHANNELS",
    "Peak",
    "RotorLine",
    "Spectrum",
    "analyse",
    "analyse_recording",
    "dataset_meta",
    "fold",
    "vibe_levels",
]
