"""Statistical and tilt twins: the razor profile on the simulated stand against the real files.

The shipped ``razor`` profile is fit-profile's output on these recordings; these tests check that
the error model, run on the physics, reproduces the recordings' statistics.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from helpers.error_model import pitch_hold_chunk

from imusim.analysis.calibration.fit_profile import implied_true_pitch_deg, tilt_deg
from imusim.sensor.profile import load_profile
from imusim.formats.razor import read_razor
from imusim.sensor.error_model import SensorModel


def course_gyro_angle_deg(stream, axis: int, t_rel_end_s: float) -> float:
    """The course's rectangle-rule integral of one gyro axis, no bias removed, to t_rel_end_s."""
    t = stream.t_s - stream.t_s[0]
    keep = t <= t_rel_end_s + 1e-9
    dt = np.diff(t[keep], prepend=t[0])
    return math.degrees(float(np.sum(stream.gyro_rad_s[keep, axis] * dt)))


@pytest.fixture(scope="module")
def static_twin():
    """The `static` stand scenario (58.4 s of MuJoCo physics) through the razor profile."""
    from imusim.sim.scenario import load_scenario
    from imusim.sim.simulate import Simulation
    from imusim.core.types import ImuStream

    sim = Simulation(load_scenario("static"))
    model = SensorModel(load_profile("razor"), seed=2015, physics_dt_s=sim.dt_s)
    parts = [model.process(c)[0] for c in sim.chunks()]
    cat = lambda f: np.concatenate([getattr(p, f) for p in parts])  # noqa: E731
    return ImuStream(
        cat("t_s"),
        cat("acc_m_s2"),
        cat("gyro_rad_s"),
        cat("acc_counts"),
        cat("gyro_counts"),
        "synthetic:static",
    )


def test_static_twin_statistics(static_twin, real_static):
    real = read_razor(real_static)
    sim = static_twin
    rc, sc = (np.column_stack([s.acc_counts, s.gyro_counts]).astype(float) for s in (real, sim))
    # each channel: mean within 0.5 count, std within 10 %
    np.testing.assert_array_less(np.abs(sc.mean(axis=0) - rc.mean(axis=0)), 0.5)
    np.testing.assert_array_less(np.abs(sc.std(axis=0) / rc.std(axis=0) - 1), 0.10)
    # timing: mean rate within 0.1 Hz, dt std within 30 %, never backwards
    assert abs(sim.rate_hz - real.rate_hz) < 0.1
    d_sim, d_real = np.diff(sim.t_s), np.diff(real.t_s)
    assert abs(d_sim.std() / d_real.std() - 1) < 0.30
    assert d_sim.min() > 0
    assert abs(np.median(d_sim) - np.median(d_real)) < 1.5e-3


def test_static_twin_gyro_z_drift(static_twin, real_static):
    real = read_razor(real_static)
    real_deg = course_gyro_angle_deg(real, 2, 58.36)
    assert real_deg == pytest.approx(
        2.670, abs=0.01
    )  # the fact in docs/conventions.md, "The real recordings"
    sim_deg = course_gyro_angle_deg(static_twin, 2, 58.36)
    assert sim_deg == pytest.approx(real_deg, rel=0.10)


def _stand_pitch_plateau_deg(prof, true_pitch_deg: float, tmp_path) -> float:
    from imusim.sim.scenario import load_scenario, resolve
    from imusim.sim.simulate import Simulation

    text = resolve("pitch55").read_text()
    text, n = re.subn(r"pitch_deg = -55\.85", f"pitch_deg = {true_pitch_deg:.4f}", text)
    assert n == 2, "pitch55.toml no longer has the -55.85 plateau keyframes"
    path = tmp_path / "pitch_true.toml"
    path.write_text(text)
    sim = Simulation(load_scenario(path))
    model = SensorModel(prof, seed=55, physics_dt_s=sim.dt_s)
    parts = [model.process(c) for c in sim.chunks()]
    counts = np.concatenate([p[0].acc_counts for p in parts])
    t_sample = np.concatenate([p[1].t_sample_s for p in parts])
    plateau = (t_sample >= 5.2) & (t_sample <= 7.2)
    return tilt_deg(counts[plateau].mean(axis=0))[0]


def test_tilt_twin_pitch_plateau(real_pitch, tmp_path):
    """A board held at the true pitch the fitted scale implies reads the real -55.85 deg."""
    prof = load_profile("razor")
    real = read_razor(real_pitch)
    t = real.t_s - real.t_s[0]
    plateau = (t >= 5.2) & (t <= 7.2)
    real_pitch_deg = tilt_deg(real.acc_counts[plateau].mean(axis=0))[0]
    assert real_pitch_deg == pytest.approx(-55.85, abs=0.01)

    g = 9.81
    k = prof.acc.counts_per_unit * (1 + prof.acc.scale_factor) * g
    bias_counts = prof.acc.bias * prof.acc.counts_per_unit
    true_deg = implied_true_pitch_deg(real_pitch_deg, k, bias_counts)
    assert -52.0 < true_deg < -38.0  # well short of the accelerometer's -55.85
    s, _ = SensorModel(prof, 1, 1e-3).process(pitch_hold_chunk(2.0, math.radians(true_deg)))
    sim_deg = tilt_deg(s.acc_counts.mean(axis=0))[0]
    assert sim_deg == pytest.approx(-55.85, abs=1.5)
    # and on the stand: pitch55 with its plateau at the true pitch instead of the recorded one
    sim_stand_deg = _stand_pitch_plateau_deg(prof, true_deg, tmp_path)
    assert sim_stand_deg == pytest.approx(-55.85, abs=1.5)
    # the exaggeration comes from the unequal axes: y reads more counts per g than z
    assert k[1] / k[2] > 1.05
