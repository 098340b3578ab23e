"""Validation before any work starts (issue 8, item 2) and numerics (item 5).

Profiles, scenarios and estimator parameters with unknown keys (the nearest valid one suggested),
wrong types, NaN or negative sigmas and impossible scenarios must give a
:class:`~imusim.core.errors.UserError` (or, for the pure estimator functions, a ``ValueError``) that
names the file and the key. Estimators must never return NaN or inf silently: for dt = 0, gaps of
seconds, saturated and zero (free-fall) samples they either give finite output or raise. The
``flip`` scenario runs through the whole chain with finite values.

A missing module, shipped profile or scenario is a failure: all of them are the project's own.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest

from imusim.core.errors import UserError
from imusim.core.paths import profiles_dir, scenarios_dir


def _module(name: str):
    return importlib.import_module(name)


def _expect_error(load, path: Path, *fragments: str):
    with pytest.raises(UserError) as ei:
        load(path)
    msg = str(ei.value)
    assert str(path) in msg, f"the error does not name the file: {msg}"
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return msg


# ----------------------------------------------------------------------------- profiles


def _profile_text() -> str:
    p = profiles_dir() / "razor.toml"
    assert p.is_file(), f"the shipped profile {p} is missing"
    return p.read_text()


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, f"{old!r} not in the shipped profile/scenario any more: update the test"
    return text.replace(old, new, 1)


PROFILE_CASES = {
    # name: (old, new, fragments of the error)
    "unknown top-level key": ("[gyroscope]", "[gyro]", ["gyro", "did you mean 'gyroscope'"]),
    "unknown key in a table": (
        "noise_density = [1.787",
        "noise_densty = [1.787",
        ["gyroscope.noise_densty", "did you mean 'noise_density'"],
    ),
    "unknown clock key": ("rate_hz = 101.49", "rate = 101.49", ["clock.rate", "rate_hz"]),
    "wrong type (string)": (
        "noise_density = [1.787180e-04, 2.014968e-04, 1.735602e-04]",
        'noise_density = "small"',
        ["gyroscope.noise_density"],
    ),
    "wrong type (bool for number)": (
        "lowpass_order = 2  # Butterworth order\n\n[gyroscope]",
        "lowpass_order = true\n\n[gyroscope]",
        ["accelerometer.lowpass_order"],
    ),
    "NaN sigma": (
        "noise_density = [1.787180e-04, 2.014968e-04, 1.735602e-04]",
        "noise_density = [nan, 2.014968e-04, 1.735602e-04]",
        ["gyroscope.noise_density"],
    ),
    "negative sigma": (
        "noise_density = [1.787180e-04, 2.014968e-04, 1.735602e-04]",
        "noise_density = [-1.787180e-04, 2.014968e-04, 1.735602e-04]",
        ["gyroscope.noise_density"],
    ),
    "infinite sigma": (
        "noise_density = [1.787180e-04, 2.014968e-04, 1.735602e-04]",
        "noise_density = [inf, 2.014968e-04, 1.735602e-04]",
        ["gyroscope.noise_density"],
    ),
    "negative rate": ("rate_hz = 101.49019416811969", "rate_hz = -100.0", ["clock.rate_hz"]),
    "zero rate": ("rate_hz = 101.49019416811969", "rate_hz = 0.0", ["clock.rate_hz"]),
    "probability > 1": ("stall_rate = 0.0027013337835556307", "stall_rate = 1.5", ["clock.stall_rate"]),
    "wrong vector length": (
        "bias_sigma = [0.0, 0.0, 0.0]  # rad/s",
        "bias_sigma = [0.0, 0.0]  # rad/s",
        ["gyroscope.bias_sigma"],
    ),
    "counts_max below counts_min": ("counts_max = 511", "counts_max = -600", ["accelerometer.counts_max"]),
}


@pytest.mark.parametrize("case", list(PROFILE_CASES))
def test_profile_validation(tmp_path, case):
    profile = _module("imusim.sensor.profile")
    old, new, fragments = PROFILE_CASES[case]
    p = tmp_path / "bad_profile.toml"
    p.write_text(_sub(_profile_text(), old, new))
    _expect_error(profile.load_profile, p, *fragments)


def test_profile_unreadable_files(tmp_path):
    profile = _module("imusim.sensor.profile")
    p = tmp_path / "syntax.toml"
    p.write_text("name = \n")
    _expect_error(profile.load_profile, p)
    p = tmp_path / "binary.toml"
    p.write_bytes(b"\xff\xfe\x00\x80")
    _expect_error(profile.load_profile, p)
    with pytest.raises(UserError, match="did you mean 'razor'"):
        profile.load_profile("razr")


def test_shipped_profiles_load():
    profile = _module("imusim.sensor.profile")
    for p in sorted(profiles_dir().glob("*.toml")):
        profile.load_profile(p)


# ----------------------------------------------------------------------------- scenarios


def _scenario_text(name: str) -> str:
    p = scenarios_dir() / f"{name}.toml"
    assert p.is_file(), f"the shipped scenario {p} is missing"
    return p.read_text()


SCENARIO_CASES = {
    # name: (scenario, old, new, fragments)
    "unknown key": (
        "hover",
        "duration_s = 30.0",
        "duraton_s = 30.0",
        ["duraton_s", "did you mean 'duration_s'"],
    ),
    "unknown segment key": (
        "hover",
        "pos_m = [0.0, 0.0, 1.5]",
        "position = [0.0, 0.0, 1.5]",
        ["segment[1].position"],
    ),
    "unknown segment type": (
        "hover",
        'type = "move"',
        'type = "mvoe"',
        ["segment[1].type", "did you mean 'move'"],
    ),
    "wrong type": ("hover", "duration_s = 30.0", 'duration_s = "long"', ["duration_s"]),
    "negative duration": ("hover", "duration_s = 30.0", "duration_s = -5.0", ["duration_s"]),
    "NaN duration": ("hover", "duration_s = 30.0", "duration_s = nan", ["duration_s"]),
    "unknown kind": ("hover", 'kind = "flight"', 'kind = "fligth"', ["kind"]),
    "flight path below the ground": (
        "hover",
        "pos_m = [0.0, 0.0, 1.5]",
        "pos_m = [0.0, 0.0, -1.0]",
        ["segment[1].pos_m", "floor"],
    ),
    "move too fast": ("hover", "pos_m = [0.0, 0.0, 1.5]", "pos_m = [0.0, 0.0, 150.0]", ["segment[1]"]),
    "segments out of order": ("hover", "until_s = 4.0", "until_s = 0.5", ["segment[1].until_s"]),
    "stand angle beyond the joint range": (
        "pitch55",
        "pitch_deg = -55.85",
        "pitch_deg = -200.0",
        ["keyframe[2].pitch_deg", "range"],
    ),
    "stand keyframe times backwards": ("pitch55", "t_s = 5.2", "t_s = 1.0", ["keyframe[2].t_s"]),
    "stand unknown keyframe key": (
        "pitch55",
        "pitch_deg = -55.85",
        "pich_deg = -55.85",
        ["keyframe[2].pich_deg", "did you mean 'pitch_deg'"],
    ),
}


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_scenario_validation(tmp_path, case):
    scenario = _module("imusim.sim.scenario")
    base, old, new, fragments = SCENARIO_CASES[case]
    p = tmp_path / "bad_scenario.toml"
    p.write_text(_sub(_scenario_text(base), old, new))
    _expect_error(scenario.load_scenario, p, *fragments)


def test_flip_too_low_is_rejected(tmp_path):
    scenario = _module("imusim.sim.scenario")
    p = tmp_path / "low_flip.toml"
    p.write_text(_sub(_scenario_text("flip"), "pos_m = [0.0, 0.0, 3.0]", "pos_m = [0.0, 0.0, 0.3]"))
    _expect_error(scenario.load_scenario, p, "floor")


def test_scenario_non_utf8_file(tmp_path):
    scenario = _module("imusim.sim.scenario")
    p = tmp_path / "binary.toml"
    p.write_bytes(b"\xff\xfe\x00\x80")
    _expect_error(scenario.load_scenario, p)


def test_shipped_scenarios_load():
    scenario = _module("imusim.sim.scenario")
    for p in scenario.list_scenarios():
        scenario.load_scenario(p)


# ----------------------------------------------------------------------------- estimator params


def _registry():
    from imusim import estimators as est

    assert est.REGISTRY, "imusim.estimators.REGISTRY is empty"
    return est.REGISTRY


def _static(n=300, rate=100.0):
    t = 1000.0 + np.arange(n) / rate
    acc = np.tile([0.3, -0.2, 9.78], (n, 1))
    gyro = np.tile([0.01, -0.02, 0.005], (n, 1))
    return t, acc, gyro


def _float_params():
    out = []
    for name, spec in sorted(_registry().items()):
        for p in spec.params:
            if isinstance(p.default, float) and not isinstance(p.default, bool):
                out.append((name, p.name))
    return out


@pytest.mark.parametrize("estimator,param", _float_params())
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_estimator_rejects_non_finite_parameters(estimator, param, bad):
    spec = _registry()[estimator]
    with pytest.raises((ValueError, UserError)) as ei:
        spec.run(*_static(), **{param: bad})
    assert param in str(ei.value)


def test_estimator_unknown_parameter_is_named():
    reg = _registry()
    spec = reg.get("madgwick") or next(iter(reg.values()))
    with pytest.raises((ValueError, UserError, KeyError), match="no_such_param"):
        spec.run(*_static(), no_such_param=1.0)


# ----------------------------------------------------------------------------- numerics


def _outputs_finite(spec, est):
    bad = []
    for out in spec.outputs:
        arr = est.q_world_sensor if out == "quaternion" else getattr(est, f"{out}_rad")
        assert arr is not None, f"{spec.name} declares '{out}' but returns None"
        if not np.all(np.isfinite(arr)):
            bad.append(out)
    return bad


def _saturated(t, acc, gyro):
    acc, gyro = acc.copy(), gyro.copy()
    k = slice(100, 150)
    acc[k] = [20.07, -20.11, 20.07]  # ADXL345 +-2 g at the rails (511 / -512 counts)
    gyro[k] = [34.9, -34.9, 34.9]  # ITG-3200 +-2000 deg/s
    return t, acc, gyro


def _dt_zero(t, acc, gyro):
    t = t.copy()
    t[50:60] = t[50]  # ten samples with the same timestamp
    t[200] = t[199]
    return t, acc, gyro


def _gap(t, acc, gyro):
    t = t.copy()
    t[150:] += 5.0  # a 5 s hole in the stream
    return t, acc, gyro


def _free_fall(t, acc, gyro):
    acc = acc.copy()
    acc[100:130] = 0.0
    return t, acc, gyro


def _first_sample_only(t, acc, gyro):
    return t[:1], acc[:1], gyro[:1]


def _two_samples_same_time(t, acc, gyro):
    return np.array([t[0], t[0]]), acc[:2], gyro[:2]


CONDITIONS = {
    "saturated": _saturated,
    "dt=0": _dt_zero,
    "gap of 5 s": _gap,
    "free fall (acc=0)": _free_fall,
    "one sample": _first_sample_only,
    "two samples, dt=0": _two_samples_same_time,
}


def _estimator_names():
    return sorted(_registry())


@pytest.mark.parametrize("estimator", _estimator_names())
@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_estimators_never_output_nan_silently(estimator, condition):
    spec = _registry()[estimator]
    t, acc, gyro = CONDITIONS[condition](*_static())
    try:
        est = spec.run(t, acc, gyro)
    except (ValueError, UserError) as exc:  # an explicit refusal is fine, silence is not
        assert str(exc), "an error without a message"
        return
    assert len(est.t_s) == len(t)
    bad = _outputs_finite(spec, est)
    assert not bad, f"{estimator} gives non-finite {bad} for {condition}"


@pytest.mark.parametrize("estimator", _estimator_names())
def test_estimators_refuse_nan_input(estimator):
    spec = _registry()[estimator]
    t, acc, gyro = _static()
    acc = acc.copy()
    acc[10, 1] = np.nan
    with pytest.raises((ValueError, UserError), match="not finite|NaN|nan"):
        spec.run(t, acc, gyro)


@pytest.fixture(scope="module")
def flip_run():
    pipeline = _module("imusim.pipeline.generate")
    scenario = _module("imusim.sim.scenario")
    return pipeline.simulate_in_memory(scenario.load_scenario("flip"), "razor", seed=1)


def test_flip_scenario_is_finite(flip_run):
    stream, truth = flip_run
    assert len(stream) > 1000
    for name in ("t_s", "acc_m_s2", "gyro_rad_s"):
        assert np.all(np.isfinite(getattr(stream, name))), name
    assert np.all(np.isfinite(truth.q_world_sensor))
    np.testing.assert_allclose(np.linalg.norm(truth.q_world_sensor, axis=1), 1.0, atol=1e-9)
    assert np.all(np.diff(stream.t_s) >= 0)
    # the flip turns 360 deg: the integrated true roll rate is one turn (the physics is exact)
    if truth.gyro_true_rad_s is not None:
        dt = np.diff(truth.t_sample_s if truth.t_sample_s is not None else truth.t_s)
        turn = np.sum(truth.gyro_true_rad_s[1:, 1] * dt)
        assert abs(abs(turn) - 2 * math.pi) < 0.3, turn


@pytest.mark.parametrize("estimator", _estimator_names())
def test_estimators_on_the_flip_are_finite(flip_run, estimator):
    stream, truth = flip_run
    spec = _registry()[estimator]
    mag = getattr(stream, "mag_uT", None)
    if getattr(spec, "uses_mag", False) and mag is None:  # 9-axis: the field seen along the true flip
        from scipy.spatial.transform import Rotation

        mag = Rotation.from_quat(truth.q_world_sensor, scalar_first=True).inv().apply([0.9, 17.0, -46.6])
    est = spec.run(
        stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, **({"mag_uT": mag} if mag is not None else {})
    )
    bad = _outputs_finite(spec, est)
    assert not bad, f"{estimator} gives non-finite {bad} on the flip"
