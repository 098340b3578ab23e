"""The shipped twin scenarios (data/scenarios/razor_*_twin.toml): written by `imu-testbench twins`
from the nominal scenarios and the razor profile, and, generated with --profile razor, their
accelerometer reads the real recordings' plateaus within the noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.cli import cli

from imusim.estimators.tilt import tilt_from_acc
from imusim.core.paths import scenarios_dir
from imusim.formats.readers import read_imu_file
from imusim.lab import analyses as lab
from imusim.sensor.profile import load_profile
from imusim.sim.scenario import load_scenario

REGENERATE = "imu-testbench twins --profile razor --out data/scenarios --force"


def test_shipped_twins_are_the_generated_ones():
    prof = load_profile("razor")
    for key in lab.KEYS:
        path = scenarios_dir() / f"{lab.twin_scenario_name('razor', key)}.toml"
        assert path.is_file(), f"{path} is missing: write it with `{REGENERATE}`"
        text, _ = lab.twin_scenario_toml(key, prof)
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.name} is not the twin of {key}.toml for data/profiles/razor.toml (one of them "
            f"changed since it was written): regenerate it with `{REGENERATE}`"
        )
        sc = load_scenario(path.stem)  # the name resolves, and the file is a valid scenario
        assert sc.duration_s == load_scenario(key).duration_s
        assert f"twin of the {key} recording for --profile razor" in sc.description


def test_twin_keyframes_are_the_true_angles_of_the_recorded_plateaus():
    prof = load_profile("razor")
    for key in ("pitch55", "roll65"):
        nominal, twin = load_scenario(key), load_scenario(f"razor_{key}_twin")
        np.testing.assert_array_equal(twin.key_t_s, nominal.key_t_s)
        np.testing.assert_array_equal(twin.key_ypr_rad[:, 0], nominal.key_ypr_rad[:, 0])
        j = 1 if key == "pitch55" else 2
        for acc_rad, true_rad in zip(nominal.key_ypr_rad[:, j], twin.key_ypr_rad[:, j]):
            if acc_rad == 0.0:
                assert true_rad == 0.0  # level stays level
                continue
            true_deg = math.degrees(true_rad)
            shown = lab.acc_tilt_deg_of_true(prof, *((true_deg, 0.0) if j == 1 else (0.0, true_deg)))[j - 1]
            # the profile's static model reads the recorded angle (to the 1e-4 deg rounding)
            assert shown == pytest.approx(math.degrees(acc_rad), abs=1e-3)
            assert abs(true_deg) < abs(math.degrees(acc_rad))  # the razor exaggerates tilt
    for key in ("static", "yaw90"):
        nominal, twin = load_scenario(key), load_scenario(f"razor_{key}_twin")
        np.testing.assert_array_equal(twin.key_ypr_rad, nominal.key_ypr_rad)


def test_the_lab_uses_the_shipped_twins_for_razor_and_writes_others(tmp_path):
    paths, mapping = lab.twin_scenarios(load_profile("razor"), tmp_path / "a")
    assert {k: p.parent for k, p in paths.items()} == {k: scenarios_dir() for k in lab.KEYS}
    assert not (tmp_path / "a").exists()
    assert mapping["pitch55"][0].acc_deg == -55.85
    # a razor profile whose accelerometer scale changed is not the shipped twins' profile
    other = load_profile("razor").switch_off("accelerometer.scale_factor")
    paths, mapping = lab.twin_scenarios(other, tmp_path / "b")
    assert paths["pitch55"] == tmp_path / "b" / "pitch55.toml"
    assert paths["roll65"] == tmp_path / "b" / "roll65.toml"
    # no tilt keyframe to map: the shipped static and yaw90 twins are this profile's too
    assert paths["static"].parent == paths["yaw90"].parent == scenarios_dir()
    text = paths["pitch55"].read_text()
    assert text != (scenarios_dir() / "razor_pitch55_twin.toml").read_text()
    m = mapping["pitch55"][0]
    assert m.true_deg != pytest.approx(-44.2314, abs=0.1)
    assert lab.acc_tilt_deg_of_true(other, m.true_deg, 0.0)[0] == pytest.approx(-55.85, abs=1e-6)


def test_twins_command_writes_a_users_profile_twins_and_never_overwrites(tmp_path):
    from imusim.sensor.profile import profile_to_toml

    mine = tmp_path / "mine.toml"
    prof = load_profile("razor").switch_off("accelerometer.scale_factor")
    mine.write_text(profile_to_toml(prof).replace('name = "razor"', 'name = "mine"'))
    out = tmp_path / "out"
    rc, text = cli("twins", "--profile", mine, "--out", out)
    assert rc == 0, text
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"mine_{k}_twin.toml" for k in lab.KEYS)
    sc = load_scenario(out / "mine_pitch55_twin.toml")
    assert "for --profile mine" in sc.description
    assert "twins --profile mine.toml" in (out / "mine_pitch55_twin.toml").read_text()
    before = (out / "mine_static_twin.toml").read_bytes()
    assert cli("twins", "--profile", mine, "--out", out)[0] == 1
    assert (out / "mine_static_twin.toml").read_bytes() == before


def _plateaus_deg(stream, axis: str, windows) -> list[tuple[float, float, int]]:
    """(mean, sample std, count) of the accelerometer's pitch or roll [deg] in each window [s
    from the first sample]."""
    pitch, roll = tilt_from_acc(stream.acc_m_s2)
    angle = np.degrees(pitch if axis == "pitch" else roll)
    t = stream.t_s - stream.t_s[0]
    out = []
    for w in windows:
        x = angle[(t >= w[0]) & (t <= w[1])]
        out.append((float(x.mean()), float(x.std(ddof=1)), len(x)))
    return out


def _generated(tmp_path, scenario: str, seed: int):
    rc, text = cli("generate", scenario, "--profile", "razor", "--seed", seed, "--out", tmp_path)
    assert rc == 0, text
    return read_imu_file(tmp_path / f"{scenario}.txt")


@pytest.mark.parametrize(
    "key, axis, windows",
    [
        ("pitch55", "pitch", (lab.PITCH_PLATEAU_S,)),
        ("roll65", "roll", lab.ROLL_PLATEAUS_S),
    ],
)
def test_generated_twin_reads_the_recorded_plateau_within_the_noise(tmp_path, key, axis, windows):
    from imusim.core.paths import REAL_RAZOR_FILES, razor_data_dir

    real_path = razor_data_dir() / REAL_RAZOR_FILES[key]
    if not real_path.is_file():
        pytest.skip(f"real Razor recording {real_path} not found")
    real = _plateaus_deg(read_imu_file(real_path), axis, windows)
    twin = _plateaus_deg(_generated(tmp_path, f"razor_{key}_twin", seed=3), axis, windows)
    nominal = _plateaus_deg(_generated(tmp_path, key, seed=3), axis, windows)
    prof = load_profile("razor")
    sc = load_scenario(key)
    j = 1 if axis == "pitch" else 2
    for w, (m_r, s_r, n_r), (m_t, s_t, n_t), (m_n, s_n, n_n) in zip(windows, real, twin, nominal):
        # 3 standard deviations of the difference of two plateau means
        tol = 3.0 * math.sqrt(s_r**2 / n_r + s_t**2 / n_t)
        assert abs(m_t - m_r) < tol, (key, w, m_t, m_r, tol)
        # the nominal scenario (true angle = the recorded plateau) reads what the profile's
        # static model predicts at that true angle, far from the recording
        true = math.degrees(sc.key_ypr_rad[np.flatnonzero(sc.key_t_s == w[0])[0], j])
        expect = lab.acc_tilt_deg_of_true(prof, *((true, 0.0) if j == 1 else (0.0, true)))[j - 1]
        assert abs(m_n - expect) < 3.0 * s_n / math.sqrt(n_n), (key, w, m_n, expect)
        assert abs(m_n - m_r) > 20 * tol


def test_a_profile_that_cannot_show_the_plateau_is_refused(tmp_path):
    from dataclasses import replace

    from imusim.core.errors import UserError
    from imusim.sensor.profile import profile_to_toml

    prof = load_profile("razor")
    # a 30 m/s^2 y bias: the accelerometer's pitch stays above +70 deg at any true pitch
    bad = replace(prof, acc=replace(prof.acc, bias=np.array([0.5, 30.0, -2.2])))
    with pytest.raises(UserError, match="no true pitch between -89 and 89 deg"):
        lab.true_angle_for_acc(bad, "pitch", -55.85)
    path = tmp_path / "bad.toml"
    path.write_text(profile_to_toml(bad))
    rc, _ = cli("twins", "--profile", path, "--out", tmp_path / "out")
    assert rc == 1 and not (tmp_path / "out").exists()  # nothing half written
