"""The SDU IMU lab, reproduced: its figures 1-8 on the real recordings and on their synthetic twins,
and the answer to its open question about the Kalman filter.

Pure computation (:func:`imusim.lab.run.run_lab` assembles it, :mod:`imusim.lab.report` writes
the HTML, :mod:`imusim.viz.lab_figures` draws). Every ``fig*`` function takes one :class:`Run` (a
stream, and the truth for a twin) and returns a typed result of :mod:`imusim.lab.results`: the
numbers that go to metrics.json and the series its figure draws.

The twins (:func:`twin_scenario_toml`): the stand scenarios of ``data/scenarios`` hold the angles
the recordings' *accelerometer* showed (their plateaus). The razor profile's per-axis scale errors
and biases exaggerate tilt, so the true angle that gives the recorded plateau is smaller: each
non-zero keyframe angle is mapped through the inverse of the profile's static accelerometer model
(``f = (I + S + M) R^T [0, 0, g] + b``, then the tilt equations), solved with ``brentq``; level
keyframes stay level (the fit took the static board as level). The twin's accelerometer then
shows the recorded plateau, and its truth shows the angle the board really had.

The Kalman question (:func:`kalman_question`). The lab ran its filter at (gyro_var, acc_var) =
(1, 1), (0.1, 1), (1, 0.1), (0.01, 1) and saw outputs that looked "scaled by the ratio of the
variances". The steady-state gain depends only on ``r = gyro_var T / acc_var``
(:func:`imusim.analysis.studies.sweep.steady_state`): the filter is a first-order low-pass of the accelerometer angle
fed forward by the gyro, with time constant ``tau = T (1 - K) / K``. A gyro bias ``b`` that is not
removed (the lab template's ``bias_gyro_x = 0.0``) adds ``b * tau`` to the output on every
plateau, and ``tau`` grows as ``sqrt(acc_var / gyro_var)``: the output is offset (it looks scaled)
by an amount set by the ratio. Settings with one ratio give one output (tested on the data).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from imusim.core.errors import UserError
from imusim.core.paths import REAL_RAZOR_FILES
from imusim.lab.results import (
    DriftFigure,
    DriftVariant,
    GyroYaw,
    KalmanFigure,
    KalmanQuestion,
    KalmanSetting,
    LowpassFigure,
    LowpassFilter,
    MappedKeyframe,
    Plateau,
    QuestionSetting,
    StaticNoise,
    SweepShift,
    TiltFigure,
)

KEYS = ("static", "pitch55", "roll65", "yaw90")
LAB_EST_ANGLE0 = -math.pi / 4  # the course template's start guess
LAB_EST_VAR0 = 1.0  # rad^2; the template leaves estVar blank, the kalman_lab default
# windows [s from the first sample] from docs/conventions.md, "The real recordings" (the twins share the time axis)
PITCH_PLATEAU_S = (5.2, 7.2)
ROLL_PLATEAUS_S = ((3.9, 4.45), (12.0, 12.7))
YAW_HOLD_S = (6.6, 8.7)
LOWPASS_CUTOFFS_HZ = (10.0, 3.0)


@dataclass
class Run:
    """One recording: ``kind`` 'real' or 'twin'; ``truth`` None for a real one.

    ``t`` and ``truth_ypr_deg`` are computed once (the stream and truth are not changed after the
    Run is made); ``memo`` keeps the estimator runs the figures share (:func:`_run`,
    :func:`lab_kalman_outputs`).
    """

    key: str
    kind: str
    stream: object
    truth: object | None = None
    memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @cached_property
    def t(self) -> np.ndarray:
        return self.stream.t_s - self.stream.t_s[0]

    @cached_property
    def truth_ypr_deg(self) -> np.ndarray | None:
        """True yaw, pitch, roll [deg] on the stream's times (None for a real recording)."""
        if self.truth is None:
            return None
        from imusim.analysis.scoring.scoring import truth_on_times
        from imusim.core.rotations import euler_zxy_from_quat

        q, _ = truth_on_times(self.truth, self.stream.t_s)
        return np.degrees(euler_zxy_from_quat(q))


def _frozen(v):
    """A hashable stand-in for a parameter value (lists become tuples; the type is kept, so
    1, 1.0 and True stay different keys)."""
    if isinstance(v, (list, tuple)):
        return (type(v).__name__, tuple(_frozen(x) for x in v))
    if isinstance(v, np.ndarray):
        return ("ndarray", v.dtype.str, v.shape, v.tobytes())
    return (type(v).__name__, v)


def _memo_key(name: str, params: dict) -> tuple:
    return (name, tuple(sorted((k, _frozen(v)) for k, v in params.items())))


# ---------------------------------------------------------------------------------------------
# Real recordings and twins
# ---------------------------------------------------------------------------------------------


def find_real(directory) -> dict:
    """{key: ImuStream} of the four recordings found in ``directory`` (missing ones left out)."""
    from imusim.formats.readers import read_imu_file

    d = Path(directory)
    out = {}
    for key in KEYS:
        p = d / REAL_RAZOR_FILES[key]
        if p.is_file():
            out[key] = read_imu_file(p)
    return out


def acc_tilt_deg_of_true(profile, pitch_deg: float, roll_deg: float, g_m_s2: float = 9.81):
    """Accelerometer (pitch, roll) [deg] the profile's static model shows at a true attitude."""
    from imusim.estimators.tilt import tilt_from_acc
    from imusim.core.rotations import rotation_from_euler_zxy

    f = rotation_from_euler_zxy([0.0, pitch_deg, roll_deg], degrees=True).inv().apply([0.0, 0.0, g_m_s2])
    f = profile.acc.gain_matrix @ f + profile.acc.bias
    p, r = tilt_from_acc(f)
    return math.degrees(float(p)), math.degrees(float(r))


def true_angle_for_acc(profile, axis: str, acc_deg: float) -> float:
    """The true pitch (or roll) [deg] at which the profile's accelerometer shows ``acc_deg``.

    Raises :class:`UserError` naming the profile when no true angle in [-89, 89] deg gives it
    (biases or scale errors too large for the stand's tilt to reach the recorded plateau).
    """
    from scipy.optimize import brentq

    j = 0 if axis == "pitch" else 1

    def f(x):
        args = (x, 0.0) if axis == "pitch" else (0.0, x)
        return acc_tilt_deg_of_true(profile, *args)[j] - acc_deg

    lo, hi = f(-89.0), f(89.0)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo * hi > 0:
        raise UserError(
            f"its accelerometer shows {axis} {acc_deg:g} deg at no true {axis} "
            "between -89 and 89 deg (static model with its biases and scale "
            "factors): no twin of that plateau",
            path=profile.path or profile.name,
            key="accelerometer",
        )
    return float(brentq(f, -89.0, 89.0, xtol=1e-9))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def twin_scenario_name(profile_name: str, key: str) -> str:
    """Scenario name of the twin of recording ``key`` for a profile: ``razor_pitch55_twin``
    (characters other than letters, digits, ``_`` and ``-`` in the profile's name become ``_``)."""
    return f"{re.sub(r'[^A-Za-z0-9_-]+', '_', profile_name)}_{key}_twin"


def _twin_description(key: str, profile_name: str, mapped: list[MappedKeyframe]) -> str:
    """One line for ``imu-testbench scenarios``: whose twin, and what its accelerometer reads."""
    head = f"twin of the {key} recording for --profile {profile_name}"
    if not mapped:
        return f"{head}: the motion of {key} (level and yaw keyframes need no mapping)"
    pairs = {}
    for m in mapped:
        pairs.setdefault((m.axis, m.acc_deg), m.true_deg)
    axis = "/".join(sorted({a for a, _ in pairs}))
    acc = ", ".join(f"{a:+.2f}" for _, a in pairs)
    true = ", ".join(f"{t:+.2f}" for t in pairs.values())
    plural = "s" if len(pairs) > 1 else ""
    return (
        f"{head}: its accelerometer reads the recording's {axis} plateau{plural} {acc} deg "
        f"(true {true} deg; timing of {key})"
    )


def twin_scenario_toml(key: str, profile) -> tuple[str, list[MappedKeyframe]]:
    """TOML text of the twin of recording ``key`` (the stand scenario ``data/scenarios/KEY.toml``)
    for ``profile``, its non-zero pitch and roll keyframes mapped to true angles
    (:func:`true_angle_for_acc`, rounded to 1e-4 deg); the description and the header say so.

    Returns the text and the mapped keyframe angles. The shipped ``razor_KEY_twin.toml`` files are
    this text for the razor profile (``imu-testbench twins``; tests/test_twin_scenarios.py checks).
    """
    from imusim.core.paths import profiles_dir
    from imusim.sim.scenario import resolve

    src = resolve(key)
    doc = tomllib.loads(src.read_text())
    mapped = []
    for kf in doc.get("keyframe", []):
        for axis in ("pitch", "roll"):
            name = f"{axis}_deg"
            if name in kf and kf[name] != 0.0:
                true = true_angle_for_acc(profile, axis, float(kf[name]))
                mapped.append(
                    MappedKeyframe(t_s=kf["t_s"], axis=axis, acc_deg=float(kf[name]), true_deg=true)
                )
                kf[name] = round(true, 4)
    doc["description"] = _twin_description(key, profile.name, mapped)
    name = twin_scenario_name(profile.name, key)
    # a shipped profile is named by its place in the checkout, a user's by its file name only
    # (the text must not depend on where the files are)
    path = Path(profile.path).resolve() if profile.path is not None else None
    shipped = path is not None and path == (profiles_dir() / path.name).resolve()
    prof_ref = f"data/profiles/{path.name}" if shipped else (path.name if path else profile.name)
    prof_arg = profile.name if shipped else (path.name if path else "FILE")
    lines = [
        f"# {name}: twin of the {key} recording ({REAL_RAZOR_FILES[key]}) for the sensor "
        f"profile '{profile.name}'.",
        f"# Generated from data/scenarios/{src.name} and {prof_ref} by",
        f"#   imu-testbench twins --profile {prof_arg} --out DIR",
        (
            "# (do not edit: tests/test_twin_scenarios.py checks the shipped ones)."
            if shipped
            else "# (run it again after changing the profile)."
        ),
        f"# {src.name} is the nominal motion: its true angles are the plateaus the recording's",
        "# accelerometer showed. Here each non-zero pitch or roll keyframe is the true angle at which",
        "# the profile's static accelerometer model (f = (I + S + M) R^T [0, 0, g] + b, then the tilt",
        "# equations) shows that plateau; level keyframes stay level (the fit took the "
        "static board as level).",
    ]
    seen = set()
    for m in mapped:
        if (m.axis, m.acc_deg) not in seen:
            seen.add((m.axis, m.acc_deg))
            lines.append(
                f"#   {m.axis} {m.acc_deg:+.2f} deg read by the accelerometer <- true {m.true_deg:+.4f} deg"
            )
    if not mapped:
        lines.append("#   nothing to map: the same keyframes as the nominal scenario.")
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in doc.items() if isinstance(v, list) and v and isinstance(v[0], dict)}
    for k, v in doc.items():
        if k not in tables and k not in arrays:
            lines.append(f"{k} = {_toml_value(v)}")
    for tname, tab in tables.items():
        lines += ["", f"[{tname}]"] + [f"{k} = {_toml_value(v)}" for k, v in tab.items()]
    for aname, items in arrays.items():
        for it in items:
            lines += ["", f"[[{aname}]]"] + [f"{k} = {_toml_value(v)}" for k, v in it.items()]
    return "\n".join(lines) + "\n", mapped


def write_twin_scenarios(profile, out_dir, *, force: bool = False) -> list[Path]:
    """Write the four twin scenarios of ``profile`` (:func:`twin_scenario_toml`) to
    ``out_dir/NAME.toml`` (NAME from :func:`twin_scenario_name`); nothing is written when one
    exists and ``force`` is not set. Returns the paths, in :data:`KEYS` order."""
    from imusim.core.atomic import check_replaceable, write_bytes_atomic

    out_dir = Path(out_dir)
    texts = {
        out_dir / f"{twin_scenario_name(profile.name, k)}.toml": twin_scenario_toml(k, profile)[0]
        for k in KEYS
    }
    for path in texts:
        check_replaceable(path, force=force)
    for path, text in texts.items():
        write_bytes_atomic(path, text.encode(), force=force)
    return list(texts)


def twin_scenarios(profile, out_dir) -> tuple[dict, dict]:
    """The twin scenario of each recording for ``profile``: the shipped ``data/scenarios`` file
    where it is this profile's twin (the same text as :func:`twin_scenario_toml`: the razor
    profile), else one written to ``out_dir/KEY.toml`` (a user's profile, or a razor.toml changed
    since the shipped twins were written). Returns ({key: Path}, {key: mapped keyframes})."""
    from imusim.core.atomic import write_bytes_atomic
    from imusim.core.paths import scenarios_dir

    paths, mapping = {}, {}
    for key in KEYS:
        text, mapping[key] = twin_scenario_toml(key, profile)
        shipped = scenarios_dir() / f"{twin_scenario_name(profile.name, key)}.toml"
        if shipped.is_file() and shipped.read_text(encoding="utf-8") == text:
            paths[key] = shipped
        else:
            paths[key] = write_bytes_atomic(Path(out_dir) / f"{key}.toml", text.encode(), force=True)
    return paths, mapping


def scenario_label(path: Path) -> str:
    """A twin scenario's name for the report: the stem of a shipped one (``razor_pitch55_twin``),
    else ``twins/FILE`` (written beside the datasets)."""
    from imusim.core.paths import scenarios_dir

    path = Path(path)
    if path.resolve().parent == scenarios_dir().resolve():
        return path.stem
    return f"twins/{path.name}"


def make_twins(
    profile_name: str, seed: int, out_dir, *, force: bool = False, progress=None
) -> tuple[dict, dict, dict]:
    """Generate the four twins' datasets into ``out_dir`` from their scenarios
    (:func:`twin_scenarios`: the shipped ones for the razor profile) and read them back:
    ({key: (ImuStream, GroundTruth)}, {key: mapped keyframes}, {key: scenario Path})."""
    from imusim.formats.dataset import dataset_paths, read_truth_csv
    from imusim.pipeline.generate import generate
    from imusim.sensor.profile import load_profile
    from imusim.formats.readers import read_imu_file
    from imusim.sim.scenario import load_scenario

    profile = load_profile(profile_name)
    out_dir = Path(out_dir)
    scenarios, mapping = twin_scenarios(profile, out_dir)
    twins = {}
    for key in KEYS:
        generate(load_scenario(scenarios[key]), profile, seed=seed, out_dir=out_dir, name=key, force=force)
        files = dataset_paths(out_dir, key)
        twins[key] = (read_imu_file(files["razor"]), read_truth_csv(files["truth"]))
        if progress is not None:
            progress(key)
    return twins, mapping, scenarios


# ---------------------------------------------------------------------------------------------
# The eight figures
# ---------------------------------------------------------------------------------------------


def _run(name: str, run: Run, **params):
    """Estimator ``name`` on the run's stream, computed once per (name, params) and Run."""
    key = ("run",) + _memo_key(name, params)
    if key not in run.memo:
        from imusim.analysis.scoring.evaluate import run_estimator

        run.memo[key] = run_estimator(name, run.stream, params)
    return run.memo[key]


def _gyro_bias_removed(stream, bias_rad_s):
    """The stream's samples with a constant gyro bias [rad/s] subtracted (a new ImuStream)."""
    from imusim.core.types import ImuStream

    return ImuStream(
        stream.t_s, stream.acc_m_s2, stream.gyro_rad_s - np.asarray(bias_rad_s), source=stream.source
    )


def _window_mean(t, x, window) -> float:
    m = (t >= window[0]) & (t <= window[1])
    return float(np.mean(x[m])) if m.any() else math.nan


def _truth_axis(run: Run, j: int):
    ypr = run.truth_ypr_deg
    return None if ypr is None else ypr[:, j]


def fig_tilt(run: Run, axis: str) -> TiltFigure:
    """Figures 1 (pitch) and 2 (roll): the accelerometer angle, with the truth on a twin."""
    est = _run("tilt", run)
    acc = np.degrees(est.pitch_rad if axis == "pitch" else est.roll_rad)
    truth = _truth_axis(run, 1 if axis == "pitch" else 2)
    windows = (PITCH_PLATEAU_S,) if axis == "pitch" else ROLL_PLATEAUS_S
    plateaus = []
    for w in windows:
        p = Plateau(window_s=list(w), acc_deg=_window_mean(run.t, acc, w))
        if truth is not None:
            p.truth_deg = _window_mean(run.t, truth, w)
            p.acc_over_truth = p.acc_deg / p.truth_deg
        plateaus.append(p)
    return TiltFigure(plateaus=plateaus, axis=axis, t_s=run.t, acc_deg=acc, truth_deg=truth)


def fig_static_noise(run: Run) -> StaticNoise:
    """Figure 3: the accelerometer angles at rest: mean, std (the noise), truth."""
    est = _run("tilt", run)
    p, r = np.degrees(est.pitch_rad), np.degrees(est.roll_rad)
    tp, tr = _truth_axis(run, 1), _truth_axis(run, 2)
    return StaticNoise(
        pitch_mean_deg=float(p.mean()),
        pitch_std_deg=float(p.std()),
        roll_mean_deg=float(r.mean()),
        roll_std_deg=float(r.std()),
        truth_pitch_deg=None if tp is None else float(np.mean(tp)),
        truth_roll_deg=None if tr is None else float(np.mean(tr)),
        t_s=run.t,
        pitch_series_deg=p,
        roll_series_deg=r,
        truth_pitch_series_deg=tp,
    )


def fig_lowpass(run: Run) -> LowpassFigure:
    """Figure 4: Butterworth low-pass of the accelerometer at 10 and 3 Hz, the correct
    normalisation and the lab's (4x too low), with the lag measured by cross-correlation
    against the truth (twin) or the unfiltered accelerometer angle (real)."""
    from imusim.analysis.scoring.scoring import estimate_lag_s

    raw = np.degrees(_run("tilt", run).pitch_rad)
    truth = _truth_axis(run, 1)
    ref = truth if truth is not None else raw
    rows = []
    for fc in LOWPASS_CUTOFFS_HZ:
        for lab in (False, True):
            est = _run("lowpass", run, order=2, cutoff_hz=fc, lab_normalisation=lab)
            y = np.degrees(est.pitch_rad)
            lag = estimate_lag_s(run.stream.t_s, y, ref)
            rows.append(
                LowpassFilter(
                    name=f"{fc:g}Hz_{'lab' if lab else 'correct'}",
                    cutoff_hz=fc,
                    lab_normalisation=lab,
                    effective_cutoff_hz=est.info["effective_cutoff_hz"],
                    group_delay_ms=1e3 * est.info["delay_s"],
                    lag_ms=1e3 * lag,
                    lag_reference="truth" if truth is not None else "unfiltered accelerometer",
                    rmse_vs_truth_deg=None if truth is None else _rms(y - truth),
                    pitch_deg=y,
                )
            )
    return LowpassFigure(filters=rows, t_s=run.t, raw_deg=raw, truth_deg=truth)


def _static_bias(static_run: Run | None):
    return None if static_run is None else np.mean(static_run.stream.gyro_rad_s, axis=0)


def fig_gyro_yaw(run: Run, static_run: Run | None) -> GyroYaw:
    """Figure 5: yaw from the integrated gyro_z (rectangle rule), raw and with the static bias
    (the mean rate of the static recording of the same kind) removed."""
    raw = np.degrees(_run("gyro", run).yaw_rad)
    truth = _truth_axis(run, 0)
    out = GyroYaw(
        hold_window_s=list(YAW_HOLD_S),
        raw_hold_deg=_window_mean(run.t, raw, YAW_HOLD_S),
        raw_end_deg=float(raw[-1]),
        t_s=run.t,
        raw_deg=raw,
        truth_deg=truth,
    )
    b = _static_bias(static_run)
    if b is not None:
        fixed = np.degrees(_run("gyro", run, bias="constant", bias_rad_s=b.tolist()).yaw_rad)
        out.debiased_deg = fixed
        out.static_bias_z_rad_s = float(b[2])
        out.debiased_hold_deg = _window_mean(run.t, fixed, YAW_HOLD_S)
        out.debiased_end_deg = float(fixed[-1])
    if truth is not None:
        out.truth_hold_deg = _window_mean(run.t, truth, YAW_HOLD_S)
    return out


def fig_drift(run: Run, remove_bias: bool) -> DriftFigure:
    """Figures 6 (no bias removed) and 7 (bias removed: the recording's own mean rate, and the
    lab's linear model fitted over the whole recording): integrated gyro on the static file."""
    span = [0.0, float(run.t[-1])]
    variants = (
        {"none": {}}
        if not remove_bias
        else {
            "mean": {"bias": "segment", "bias_segment_s": span},
            "linear": {"bias": "linear", "bias_segment_s": span},
        }
    )
    out = []
    for name, kw in variants.items():
        est = _run("gyro", run, **kw)
        d = np.degrees(np.column_stack([est.pitch_rad, est.roll_rad, est.yaw_rad]))  # x, y, z
        out.append(
            DriftVariant(
                name=name,
                end_deg=tuple(float(v) for v in d[-1]),
                maxabs_deg=tuple(float(np.max(np.abs(d[:, i]))) for i in range(3)),
                angles_deg=d,
            )
        )
    bias = None if remove_bias else np.mean(run.stream.gyro_rad_s, axis=0).tolist()
    return DriftFigure(variants=out, bias_rad_s=bias, t_s=run.t)


def lab_kalman_outputs(run: Run, *, bias_rad_s=None, settings=None) -> dict:
    """The lab's code (``kalman_lab``, start -pi/4) at each setting, the gyro bias left in (the
    template's ``bias_gyro_x = 0.0``) unless ``bias_rad_s`` is given.

    Computed once per (bias, settings) and Run (figure 8 and the question share it); each call
    returns a new dict of the same arrays.
    """
    key = ("lab_kalman",) + _memo_key("kalman_lab", {"bias_rad_s": bias_rad_s, "settings": settings})
    if key not in run.memo:
        run.memo[key] = _lab_kalman_outputs(run, bias_rad_s, settings)
    return dict(run.memo[key])


def _lab_kalman_outputs(run: Run, bias_rad_s, settings) -> dict:
    from imusim.analysis.scoring.evaluate import run_estimator
    from imusim.analysis.studies.sweep import LAB_SETTINGS

    s = run.stream if bias_rad_s is None else _gyro_bias_removed(run.stream, bias_rad_s)
    out = {}
    for q, r in settings or LAB_SETTINGS:
        est = run_estimator(
            "kalman_lab",
            s,
            {"gyro_var": q, "acc_var": r, "est_angle0": LAB_EST_ANGLE0, "est_var0": LAB_EST_VAR0},
        )
        out[(q, r)] = np.degrees(est.pitch_rad)
    return out


def fig_kalman(run: Run) -> KalmanFigure:
    """Figure 8: the lab's Kalman code at its four settings on the pitch recording."""
    from imusim.analysis.studies.sweep import steady_state

    acc = np.degrees(_run("tilt", run).pitch_rad)
    gyro = np.degrees(_run("gyro", run).pitch_rad)
    outs = lab_kalman_outputs(run)
    truth = _truth_axis(run, 1)
    dt = float(np.median(np.diff(run.stream.t_s)))
    rows = []
    for (q, r), y in outs.items():
        ss = steady_state(q, r, dt)
        rows.append(
            KalmanSetting(
                gyro_var=q,
                acc_var=r,
                K=float(ss["K"]),
                tau_s=float(ss["tau_s"]),
                plateau_deg=_window_mean(run.t, y, PITCH_PLATEAU_S),
                rmse_vs_truth_deg=None if truth is None else _rms(y - truth),
                pitch_deg=y,
            )
        )
    return KalmanFigure(
        settings=rows,
        acc_plateau_deg=_window_mean(run.t, acc, PITCH_PLATEAU_S),
        t_s=run.t,
        acc_deg=acc,
        gyro_deg=gyro,
        truth_deg=truth,
    )


# ---------------------------------------------------------------------------------------------
# The open question
# ---------------------------------------------------------------------------------------------


def _accumulated_variant(t_s, gyro, z, q, r, x0, P0):
    """The lab's recursion if ``gyroVarAcc += gyroVar * T`` is added to ``predVar`` and never
    reset (a possible reading of the template's housekeeping variable)."""
    n = len(t_s)
    x, P, acc = x0, P0, 0.0
    out = np.empty(n)
    for k in range(n):
        T = t_s[k] - t_s[k - 1] if k else 0.0
        acc += q * T
        x_pred = x + gyro[k] * T
        p_pred = P + acc
        K = p_pred / (p_pred + r)
        x = x_pred + K * (z[k] - x_pred)
        P = p_pred * (1.0 - K)
        out[k] = x
    return out


def kalman_question(pitch_run: Run, static_run: Run | None) -> KalmanQuestion:
    """Numbers (and series for the figure) answering why the lab's Kalman output looked "scaled
    by the ratio of the variances", on the pitch recording (real or twin).

    For each lab setting: the steady-state gain and time constant, the plateau offset from the
    accelerometer angle measured and predicted (``b * tau``, ``b`` the static recording's gyro_x
    bias), the output with the bias removed, the correct filter (``kalman``: started on the first
    accelerometer angle with P0 = acc_var), the RMSE against the truth (twin), and the output of
    the same ratio at 10x smaller variances (identical after the start).
    """
    from imusim.estimators.tilt import tilt_from_acc

    from imusim.analysis.scoring.evaluate import run_estimator
    from imusim.analysis.studies.sweep import LAB_SETTINGS, steady_state

    s = pitch_run.stream
    t = pitch_run.t
    acc = np.degrees(tilt_from_acc(s.acc_m_s2)[0])
    truth = _truth_axis(pitch_run, 1)
    b = _static_bias(static_run)
    bx = float(b[0]) if b is not None else float(np.mean(s.gyro_rad_s[t < 1.5, 0]))
    bias_source = "static recording" if b is not None else "first 1.5 s (still) of this recording"
    dt = float(np.median(np.diff(s.t_s)))
    lab = lab_kalman_outputs(pitch_run)
    lab_nobias = lab_kalman_outputs(pitch_run, bias_rad_s=[bx, 0.0, 0.0])
    s_nobias = _gyro_bias_removed(s, [bx, 0.0, 0.0])
    acc_plateau = _window_mean(t, acc, PITCH_PLATEAU_S)
    truth_plateau = None if truth is None else _window_mean(t, truth, PITCH_PLATEAU_S)
    rows = []
    for q, r in LAB_SETTINGS:
        ss = steady_state(q, r, dt)
        tau = float(ss["tau_s"])
        y_lab = lab[(q, r)]
        y_fix = lab_nobias[(q, r)]
        y_ok = np.degrees(run_estimator("kalman", s_nobias, {"gyro_var": q, "acc_var": r}).pitch_rad)
        y_small = np.degrees(
            run_estimator(
                "kalman_lab",
                s,
                {
                    "gyro_var": q / 10,
                    "acc_var": r / 10,
                    "est_angle0": LAB_EST_ANGLE0,
                    "est_var0": LAB_EST_VAR0,
                },
            ).pitch_rad
        )
        y_start = np.degrees(
            run_estimator(
                "kalman_lab",
                s,
                {"gyro_var": q, "acc_var": r, "est_angle0": math.radians(acc[0]), "est_var0": LAB_EST_VAR0},
            ).pitch_rad
        )
        y_accum = np.degrees(
            _accumulated_variant(
                s.t_s, s.gyro_rad_s[:, 0], np.radians(acc), q, r, LAB_EST_ANGLE0, LAB_EST_VAR0
            )
        )
        after = t > 2.0  # after the start transient
        lab_plateau = _window_mean(t, y_lab, PITCH_PLATEAU_S)
        row = QuestionSetting(
            gyro_var=q,
            acc_var=r,
            ratio_per_s=q / r,
            K=float(ss["K"]),
            tau_s=tau,
            cutoff_hz=float(ss["cutoff_hz"]),
            lab_plateau_deg=lab_plateau,
            lab_offset_from_acc_deg=lab_plateau - acc_plateau,
            predicted_offset_b_tau_deg=math.degrees(bx * tau),
            lab_plateau_over_acc=lab_plateau / acc_plateau,
            debiased_plateau_deg=_window_mean(t, y_fix, PITCH_PLATEAU_S),
            correct_plateau_deg=_window_mean(t, y_ok, PITCH_PLATEAU_S),
            start_error_deg=float(y_lab[0] - acc[0]),
            start_settle_s=_settle_time(t, y_lab - y_start, tol_deg=0.1),
            same_ratio_10x_smaller_maxdiff_deg=float(np.max(np.abs(y_small - y_lab)[after])),
            accumulated_gyroVarAcc_maxdiff_from_acc_deg=float(np.max(np.abs(y_accum - acc)[t > 5.0])),
            lab_deg=y_lab,
            lab_nobias_deg=y_fix,
            correct_deg=y_ok,
            same_ratio_deg=y_small,
        )
        if truth is not None:
            row.lab_rmse_vs_truth_deg = _rms(y_lab - truth)
            row.debiased_rmse_vs_truth_deg = _rms(y_fix - truth)
            row.correct_rmse_vs_truth_deg = _rms(y_ok - truth)
        rows.append(row)
    return KalmanQuestion(
        gyro_x_bias_rad_s=bx,
        bias_source=bias_source,
        dt_s=dt,
        acc_plateau_deg=acc_plateau,
        truth_plateau_deg=truth_plateau,
        settings=rows,
        acc_rmse_vs_truth_deg=None if truth is None else _rms(acc - truth),
        t_s=t,
        acc_deg=acc,
        truth_deg=truth,
    )


def _rms(x) -> float:
    """sqrt(mean(x^2)); NaN if any element is (unlike :func:`imusim.analysis.scoring.scoring.rms`, which skips
    non-finite elements)."""
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _settle_time(t, diff, tol_deg: float) -> float:
    """First time after which |diff| stays below ``tol_deg`` [s]."""
    bad = np.flatnonzero(np.abs(diff) > tol_deg)
    return 0.0 if len(bad) == 0 else float(t[min(bad[-1] + 1, len(t) - 1)])


# ---------------------------------------------------------------------------------------------
# How bias and scale errors move the sweep's best point
# ---------------------------------------------------------------------------------------------

SWEEP_GRID = ("gyro_var=1e-9:1e1:31:log", "acc_var=1e-6:1e2:29:log")
SWEEP_VARIANTS = (
    ("white noise only", ()),
    ("+ gyro turn-on bias", ("gyroscope.bias",)),
    ("+ acc scale and bias", ("accelerometer.scale_factor", "accelerometer.bias")),
    ("full razor profile", None),
)


def best_point_shift(
    profile_name: str, seed: int, twin_scenario, metric: str = "pitch_rmse"
) -> list[SweepShift]:
    """Sweep the Kalman variances on the pitch twin under profile variants (white noise only,
    + gyro bias, + accelerometer scale/bias, the full profile): the best point of each, the
    theory, and the grids (for the figures)."""
    from imusim import estimators

    from imusim.pipeline.memory import simulate
    from imusim.sensor.profile import load_profile
    from imusim.analysis.studies.sweep import (
        SweepResult,
        parse_grid,
        steady_state,
        sweep_stream,
        theoretical_optimum,
    )

    prof = load_profile(profile_name)
    axes = [parse_grid(g) for g in SWEEP_GRID]
    spec = estimators.get("kalman")
    out = []
    for label, keep in SWEEP_VARIANTS:
        p = prof if keep is None else prof.white_noise_only(keep)
        stream, truth = simulate(twin_scenario, p, seed=seed, format="razor", cache_physics=True)
        vals = sweep_stream(spec, stream, truth, axes, metric=metric)
        res = SweepResult("kalman", axes, metric, vals, fixed={})
        best = res.best()
        th = theoretical_optimum(p, "pitch")
        dt = float(np.median(np.diff(stream.t_s)))
        ss = steady_state(best["gyro_var"], best["acc_var"], dt)
        run = Run("pitch55", "twin", stream, truth)
        t_rel = run.t
        acc = np.degrees(_run("tilt", run).pitch_rad)
        true_pitch = _truth_axis(run, 1)
        peak = float(np.max(np.abs(truth.gyro_true_rad_s[:, 0])))
        out.append(
            SweepShift(
                label=label,
                profile=p.name,
                result=res,
                theory=th,
                gyro_bias_x_rad_s=float(p.gyro.bias[0]),
                acc_plateau_error_deg=_window_mean(t_rel, acc - true_pitch, PITCH_PLATEAU_S),
                peak_rate_deg_s=math.degrees(peak),
                rect_rule_error_deg=math.degrees(peak * dt / 2.0),
                best={k: v for k, v in best.items() if k != "index"},
                best_ratio_per_s=best["gyro_var"] / best["acc_var"],
                best_ratio_over_theory=(best["gyro_var"] / best["acc_var"]) / th["ratio_per_s"],
                best_tau_s=float(ss["tau_s"]),
                theory_tau_s=th["tau_s"],
            )
        )
    return out
