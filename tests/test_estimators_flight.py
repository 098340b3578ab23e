"""Why 6-axis estimators fail, shown on the simulator's flights (issue 9: understand failures with
the synthetic testbench before tuning).

On the ideal profile the only thing between the accelerometer and gravity is the flight's own
acceleration: translation (figure8) and attitude manoeuvres (attitude_steps) push a filter that
trusts every accelerometer sample (Madgwick) off by several degrees, while vqf6d, which low-passes
the accelerometer in an almost-inertial frame (tau_acc = 3 s), rejects it. With the razor profile's
gyro bias (4.3 deg/s on x, from the real static recording) and accelerometer biases, the error
floor rises for every 6-axis estimator: the accelerometer's x/y biases alone tilt gravity by about
3.7 deg.
"""

from __future__ import annotations

import numpy as np
import pytest

from imusim import estimators
from imusim.pipeline.generate import simulate_in_memory
from imusim.sim.scenario import load_scenario
from imusim.analysis.scoring.scoring import score


def _inclination(scenario: str, profile, name: str, **params) -> float:
    stream, truth = simulate_in_memory(load_scenario(scenario), profile, seed=1)
    est = estimators.get(name).run(stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, **params)
    return score(est, truth, settle_s=2.0).to_dict()["inclination_rmse_deg"]


@pytest.fixture(scope="module")
def figure8_ideal():
    return {
        name: _inclination("figure8", "ideal", name, **p)
        for name, p in [("madgwick", {"beta": 0.12}), ("vqf6d", {})]
    }


@pytest.mark.slow
def test_translation_fools_madgwick_not_vqf6d(figure8_ideal):
    # figure8 accelerates at up to 4 m/s^2: atan(4 / 9.81) = 22 deg of apparent tilt at the peaks
    assert figure8_ideal["madgwick"] > 3.0
    assert figure8_ideal["vqf6d"] < 0.5 * figure8_ideal["madgwick"]


def test_accelerometer_bias_sets_an_inclination_floor():
    """The razor profile's accelerometer turn-on biases read as a constant tilt on a level board
    that no 6-axis filter can remove; its size follows from the profile's numbers (the seed's tilt
    equations applied to what a level board reads: bias on x and y, gain * g + bias on z)."""
    from imusim.sensor.profile import load_profile

    prof = load_profile("razor")
    b = np.asarray(prof.acc.bias, dtype=float)
    gain_z = 1.0 + np.asarray(prof.acc.scale_factor, dtype=float)[2]
    a_level = np.array([b[0], b[1], gain_z * 9.81 + b[2]])
    floor_deg = np.degrees(np.arctan2(np.hypot(a_level[0], a_level[1]), a_level[2]))
    assert 4.0 < floor_deg < 5.0  # the real static file: pitch 2.44, roll -3.75 deg
    for name, params in (
        ("tilt", {}),
        ("vqf6d", {}),
        ("madgwick", {"beta": 0.12}),
        ("mahony", {}),
        ("mekf", {}),
    ):
        assert _inclination("static", prof, name, **params) == pytest.approx(floor_deg, abs=0.25)


def test_gyro_bias_beyond_the_correction_limits():
    """The Razor gyro's 0.075 rad/s (4.3 deg/s) turn-on bias exceeds what some settings can
    correct: Madgwick's gradient step turns the attitude at most beta rad/s, so with the paper's
    beta = 0.033 rad/s < |b| the attitude drifts away; vqf6d with the paper's 2 deg/s bias clip
    and rest threshold never sees rest and stops its bias estimate at the clip."""
    from imusim.sensor.profile import load_profile

    prof = load_profile("razor")
    b = np.asarray(prof.gyro.bias, dtype=float)
    assert np.linalg.norm(b) > 0.033 and np.degrees(np.abs(b).max()) > 2.0
    assert _inclination("static", prof, "madgwick", beta=0.033) > 20.0
    assert _inclination("static", prof, "madgwick", beta=0.12) < 5.0
    paper = _inclination("static", prof, "vqf6d", bias_clip_deg_s=2.0, rest_th_gyr_deg_s=2.0)
    ours = _inclination("static", prof, "vqf6d")
    assert paper > ours + 2.0
