"""Overlapping Allan deviation: slopes of white noise and random walk, and the error model's
white-noise density read back at tau = 1 s."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.error_model import still_chunk

from imusim.analysis.signals.allan import allan_deviation, octave_taus, white_noise_density
from imusim.sensor.profile import load_profile, low_frequency_noise_density
from imusim.sensor.error_model import SensorModel


def test_white_noise_slope_and_value():
    rng = np.random.default_rng(0)
    fs, density = 100.0, 0.01
    y = density * np.sqrt(fs) * rng.standard_normal(200_000)
    taus, adev = allan_deviation(y, fs, [0.1, 1.0, 10.0])
    np.testing.assert_allclose(adev[:2], density / np.sqrt(taus[:2]), rtol=0.05)
    assert adev[2] == pytest.approx(density / np.sqrt(taus[2]), rel=0.15)  # 200 clusters only


def test_rate_random_walk_slope():
    rng = np.random.default_rng(1)
    fs, k = 100.0, 1e-3
    y = np.cumsum(k / np.sqrt(fs) * rng.standard_normal(400_000))
    taus, adev = allan_deviation(y, fs, [10.0, 100.0])
    slope = np.diff(np.log(adev)) / np.diff(np.log(taus))
    assert slope[0] == pytest.approx(0.5, abs=0.1)
    assert adev[0] == pytest.approx(k * np.sqrt(taus[0] / 3), rel=0.2)


def test_shapes_and_taus():
    y = np.zeros((1000, 3))
    taus, adev = allan_deviation(y, 10.0)
    assert adev.shape == (len(taus), 3) and np.all(adev == 0)
    assert taus[0] == pytest.approx(0.1) and taus[-1] <= 1000 / 2 / 10.0
    assert len(octave_taus(2, 0.1)) == 0
    with pytest.raises(ValueError):
        allan_deviation(np.zeros((2, 2, 2)), 1.0)


@pytest.mark.slow
def test_one_simulated_hour_of_a_still_gyro_gives_the_density():
    prof = load_profile("razor").switch_off("gyroscope.quantize")
    model = SensorModel(prof, seed=3600, physics_dt_s=1e-3)
    gyro = []
    for minute in range(60):  # one hour of 1 kHz physics, a minute per chunk
        s, _ = model.process(still_chunk(60.0, t0_s=60.0 * minute))
        gyro.append(s.gyro_rad_s)
    gyro = np.concatenate(gyro)
    assert len(gyro) == pytest.approx(3600 * prof.rate_hz, abs=2)
    n_1s = white_noise_density(gyro, prof.rate_hz, 1.0)
    np.testing.assert_allclose(n_1s, prof.gyro_noise_density_rad_s_rthz, rtol=0.05)


# ---------------------------------------------------------------------------------------------
# noise parameters, Kalibr's imu.yaml and the command


def _white_rw_profile():
    """razor's white noise and integer counts plus a bias random walk on both triads."""
    from dataclasses import replace

    prof = load_profile("razor").white_noise_only()
    return replace(
        prof,
        gyro=replace(prof.gyro, bias_random_walk=np.full(3, 3e-5)),
        acc=replace(prof.acc, bias_random_walk=np.full(3, 3e-4)),
    )


@pytest.mark.slow
def test_two_simulated_hours_round_trip_the_noise_parameters():
    """The error model alone on a still board (no physics): 2 h at the razor's rate. The fitted
    N is within 5 % of the profile's low-frequency density (the integer counts add ~2 %; the
    accelerometer's noise is first-order at its fitted bandwidth), K within 20 %."""
    from helpers.error_model import still_stream

    from imusim.analysis.signals.allan import allan_of_stream

    prof = _white_rw_profile()
    dt = 0.005  # no internal low-pass in this profile: a coarse physics step is exact
    stream = still_stream(SensorModel(prof, seed=7200, physics_dt_s=dt), minutes=120, dt_s=dt)
    assert stream.t_s[-1] - stream.t_s[0] == pytest.approx(7200.0, abs=1.0)
    r = allan_of_stream(stream)
    for fits, tri in ((r.gyro_fit, prof.gyro), (r.acc_fit, prof.acc)):
        np.testing.assert_allclose(
            [f.white_density for f in fits], low_frequency_noise_density(tri, prof.rate_hz), rtol=0.05
        )
        np.testing.assert_allclose([f.random_walk for f in fits], tri.bias_random_walk, rtol=0.20)
        assert all(f.white_density_sigma < 0.01 * f.white_density for f in fits)


def test_fit_recovers_each_slope_of_a_synthetic_deviation():
    """ADEV built from the model itself: the fit returns its N, B and K."""
    from imusim.analysis.signals.allan import fit_noise, octave_taus

    fs, n = 100.0, 10_000_000
    taus = octave_taus(n, 1 / fs)
    N, B, K = 2e-4, 1e-5, 3e-6
    adev = np.sqrt(N**2 / taus + (0.664 * B) ** 2 + K**2 * taus / 3)
    f = fit_noise(taus, adev, n, fs)
    assert f.white_density == pytest.approx(N, rel=1e-3)
    assert f.bias_instability == pytest.approx(B, rel=0.01)
    assert f.random_walk == pytest.approx(K, rel=0.01)


@pytest.mark.slow
def test_real_static_recording_gives_the_densities_fit_profile_found(real_static, tmp_path):
    """The Allan white-noise densities of the 58 s static recording against what fit-profile
    wrote into data/profiles/razor.toml (1-sigma ~1 %): its per-sample noise for the gyro, and for
    the accelerometer, whose noise fit-profile found first-order at ~47 Hz, that noise's
    low-frequency density (the per-sample value is 3-7 % below what the -1/2 line reads)."""
    import json

    from helpers.cli import cli

    rc, text = cli("allan", real_static, "--out", tmp_path)
    assert rc == 0 and "gyro_x" in text
    doc = json.loads((tmp_path / "allan.json").read_text())
    prof = load_profile("razor")
    g = [doc["gyroscope"][a]["white_density"] for a in "xyz"]
    a = [doc["accelerometer"][a]["white_density"] for a in "xyz"]
    np.testing.assert_allclose(g, low_frequency_noise_density(prof.gyro, prof.rate_hz), rtol=0.05)
    np.testing.assert_allclose(a, low_frequency_noise_density(prof.acc, prof.rate_hz), rtol=0.05)
    kal = {}  # Kalibr's flat "key: value  # comment" lines
    for line in (tmp_path / "imu.yaml").read_text().splitlines():
        key, sep, rest = line.partition(":")
        if sep and not key.startswith("#") and key != "rostopic":
            kal[key] = float(rest.split("#")[0])
    assert kal["gyroscope_noise_density"] == pytest.approx(max(g))
    assert kal["accelerometer_noise_density"] == pytest.approx(max(a))
    assert kal["update_rate"] == pytest.approx(prof.rate_hz, rel=1e-6)
    frag = (tmp_path / "noise.toml").read_text()
    import tomllib

    t = tomllib.loads(frag)
    assert t["gyroscope"]["noise_density"] == pytest.approx(g)
    assert (tmp_path / "allan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli("allan", real_static, "--out", tmp_path)[0] == 1  # exists: needs --force
