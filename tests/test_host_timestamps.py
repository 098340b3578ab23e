"""The host's correlated delay (imusim/sensor/clock.py, HostDelay): the razor twin's timestamps
look like the static recording's, only the stamps move, and the effect keeps its own streams."""

from __future__ import annotations

import numpy as np
import pytest

from imusim.analysis.calibration.fit_profile import tilt_deg
from imusim.analysis.signals.timestamp_stats import timestamp_stats
from imusim.analysis.studies.twin_compare import draw_timing
from imusim.formats.razor import read_razor
from imusim.lab.analyses import PITCH_PLATEAU_S, ROLL_PLATEAUS_S
from imusim.pipeline.generate import simulate_in_memory
from imusim.sensor.error_model import SensorModel
from imusim.sensor.profile import load_profile
from imusim.sim.scenario import load_scenario

SEEDS = range(1, 9)


def _stamps(profile, seed, n):
    clock = SensorModel(profile, seed, 1e-3).clock
    k, t_rel = clock.instants(clock.phase_s + (n - 0.5) * clock.period_s)
    return clock.host_us(k, t_rel)


@pytest.fixture
def real_and_twins(real_static):
    real = read_razor(real_static).t_s
    prof = load_profile("razor")
    twins = [timestamp_stats(_stamps(prof, s, len(real)) / 1e6) for s in SEEDS]
    return timestamp_stats(real), twins


def test_twin_timestamps_match_the_static_recording(real_and_twins):
    # issue 19: residual std within 20 %, 0.2 Hz wander range within 30 % (both the mean over
    # seeds: one 58 s record holds about one wander cycle), each dt percentile within 0.3 ms
    real, twins = real_and_twins
    std = np.mean([t.residual_std_s for t in twins])
    rng = np.mean([t.wander_range_s for t in twins])
    assert std == pytest.approx(real.residual_std_s, rel=0.2)
    assert rng == pytest.approx(real.wander_range_s, rel=0.3)
    for t in twins:
        np.testing.assert_allclose(t.dt_percentiles_s, real.dt_percentiles_s, atol=3e-4)
        # the skew: median above the mean interval, as in the recording
        assert t.dt_percentiles_s[2] > t.dt_mean_s + 2e-4
    assert real.dt_percentiles_s[2] > real.dt_mean_s + 2e-4


def test_timing_off_is_the_old_model_and_far_from_the_recording(real_and_twins):
    real, _ = real_and_twins
    off = load_profile("razor").switch_off("clock.host_delay")
    stats = [timestamp_stats(_stamps(off, s, 5924) / 1e6) for s in (1, 2)]
    assert all(s.residual_std_s < 0.5 * real.residual_std_s for s in stats)
    assert all(s.wander_range_s < 0.3 * real.wander_range_s for s in stats)


def test_stamps_never_go_backwards_and_do_not_depend_on_batching():
    prof = load_profile("razor")
    clock = SensorModel(prof, 7, 1e-3).clock
    k, t_rel = clock.instants(clock.phase_s + 20000.5 * clock.period_s)
    whole = clock.host_us(k, t_rel)
    clock2 = SensorModel(prof, 7, 1e-3).clock
    k2, t2 = clock2.instants(clock2.phase_s + 20000.5 * clock2.period_s)
    cuts = [0, 1, 2, 137, 5000, 5001, 19999, len(k2)]
    parts = [clock2.host_us(k2[a:b], t2[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    np.testing.assert_array_equal(np.concatenate(parts), whole)
    gap_us = round(prof.clock.min_gap_s * 1e6)
    assert np.diff(whole).min() >= gap_us
    assert len(whole) == len(k)  # no lost lines


def test_host_delay_has_its_own_streams_and_moves_only_the_stamps():
    on = load_profile("razor")
    off = on.switch_off("clock.host_delay")
    scen = load_scenario("static")
    s_on, tr_on = simulate_in_memory(scen, on, seed=3)
    s_off, tr_off = simulate_in_memory(scen, off, seed=3)
    np.testing.assert_array_equal(s_on.acc_counts, s_off.acc_counts)
    np.testing.assert_array_equal(s_on.gyro_counts, s_off.gyro_counts)
    np.testing.assert_array_equal(tr_on.t_sample_s, tr_off.t_sample_s)  # instants stay
    assert np.abs(s_on.t_s - s_off.t_s).max() > 2e-3  # the stamps do move (wander, sawtooth)


def _window_mean(t, x, w):
    m = (t - t[0] >= w[0]) & (t - t[0] <= w[1])
    return x[m].mean(axis=0)


@pytest.mark.parametrize(
    "name,windows,axis", [("pitch55", (PITCH_PLATEAU_S,), 0), ("roll65", ROLL_PLATEAUS_S, 1)]
)
def test_tilt_twins_keep_their_plateaus(name, windows, axis):
    on = load_profile("razor")
    off = on.switch_off("clock.host_delay")
    s_on, _ = simulate_in_memory(load_scenario(name), on, seed=1)
    s_off, _ = simulate_in_memory(load_scenario(name), off, seed=1)
    for w in windows:
        a_on = tilt_deg(_window_mean(s_on.t_s, s_on.acc_counts.astype(float), w))[axis]
        a_off = tilt_deg(_window_mean(s_off.t_s, s_off.acc_counts.astype(float), w))[axis]
        # the board is still on the plateau: only a sample at a window edge can change
        assert abs(a_on - a_off) < 0.05


def test_yaw_twin_keeps_its_hold():
    on = load_profile("razor")
    off = on.switch_off("clock.host_delay")
    s_on, _ = simulate_in_memory(load_scenario("yaw90"), on, seed=1)
    s_off, _ = simulate_in_memory(load_scenario("yaw90"), off, seed=1)
    w = s_on.gyro_rad_s[:, 2] - on.gyro.bias[2]
    yaw_on = np.degrees(np.sum(w[1:] * np.diff(s_on.t_s)))
    yaw_off = np.degrees(np.sum(w[1:] * np.diff(s_off.t_s)))
    # summation by parts: sum w (dd) <= range(d) * (|w_0| + |w_N| + total variation of w)
    d = s_on.t_s - s_off.t_s
    bound = np.degrees(np.ptp(d) * (abs(w[0]) + abs(w[-1]) + np.abs(np.diff(w)).sum()))
    assert abs(yaw_on - yaw_off) <= bound
    assert abs(yaw_on - yaw_off) < 1.0  # the lab's yaw hold (-90 deg) moves by well under 1 deg


def test_draw_timing_is_what_generate_writes(tmp_path):
    from imusim.pipeline.generate import generate

    generate(load_scenario("static"), "razor", seed=1000, out_dir=tmp_path)
    t = read_razor(tmp_path / "static.txt").t_s
    st = timestamp_stats(t)
    drawn = draw_timing(load_profile("razor"), len(t), n_draws=1, first_seed=1000)
    np.testing.assert_allclose(drawn[0], [st.residual_std_s, st.wander_range_s], rtol=1e-9)


def test_new_clock_keys_are_validated_and_round_trip():
    import tomllib

    from imusim.core.errors import UserError
    from imusim.sensor.profile import profile_from_dict, profile_to_toml

    for key, bad in (
        ("wander_tau_s", 0.0),
        ("sawtooth_step_shape", -1.0),
        ("wander_sigma_s", -1e-3),
        ("sawtooth_drop_s", 1e-9),
    ):
        with pytest.raises(UserError, match=f"clock.{key}"):
            profile_from_dict({"clock": {key: bad}})
    prof = load_profile("razor")
    back = profile_from_dict(tomllib.loads(profile_to_toml(prof)))
    for key in (
        "wander_sigma_s",
        "wander_tau_s",
        "sawtooth_step_mean_s",
        "sawtooth_step_shape",
        "sawtooth_drop_s",
    ):
        assert getattr(back.clock, key) == getattr(prof.clock, key)
    assert prof.clock.wander_sigma_s > 0 and prof.clock.sawtooth_drop_s > 0


@pytest.mark.slow
def test_fit_recovers_a_known_host_delay():
    import dataclasses

    from imusim.analysis.signals.host_delay_fit import fit_host_delay
    from imusim.sensor.profile import ClockProfile, Profile

    base = load_profile("ideal")
    truth = {
        "wander_sigma_s": 4e-3,
        "wander_tau_s": 3.0,
        "sawtooth_step_mean_s": 6e-4,
        "sawtooth_step_shape": 3.0,
        "sawtooth_drop_s": 2e-3,
        "delay_spread_s": 2e-4,
    }
    clock = ClockProfile(rate_hz=101.5, **truth)
    prof: Profile = dataclasses.replace(base, clock=clock)
    t = _stamps(prof, 11, 6000) / 1e6
    fit = fit_host_delay(t)
    for key, value in truth.items():
        est, err = getattr(fit, key)
        assert 0 < err < np.inf
        # within 4 of its own standard errors (a too small error would show here)
        assert abs(est - value) < 4 * err, (key, est, err)
    # and the sawtooth, which sets the dt percentiles, is well determined by 6000 lines
    for key in ("sawtooth_step_mean_s", "sawtooth_drop_s"):
        est, err = getattr(fit, key)
        assert err < 0.05 * est and est == pytest.approx(truth[key], rel=0.1), key
