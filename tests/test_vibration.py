"""Rotor vibration, the soft mount and the chip's sampling path, against physics and analytic results.

* the physics rows carry the rotor lines at k x (rotor speed from the model) within 2 %;
* a tone at the output-Nyquist image (f_out - d) of the internal rate appears at d, attenuated as
  the modelled on-chip filter (and register hold) predicts, within 1 dB;
* asymmetric clipping of a sine before the low-pass gives the analytic mean offset within 5 %;
* the soft mount's transmissibility is the second-order formula within 10 % at three frequencies;
* zero vibration settings change nothing; settings the path cannot represent are refused.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy import signal

from imusim.analysis.signals.spectrum import analyse, fold
from imusim.core.errors import UserError
from imusim.core.types import ImuStream, PhysicsChunk
from imusim.sensor.error_model import SensorModel
from imusim.sensor.profile import profile_from_dict
from imusim.sim.model import ModelSettings, SensorLayout, VibrationSettings, build_model
from imusim.sim.scenario import load_scenario
from imusim.sim.simulate import Simulation, run_all

DT_16K = 6.25e-5

_HOVER = """
kind = "flight"
duration_s = {duration}
[model]
timestep_s = {dt}
[model.vibration]
{vibration}
[[segment]]
type = "move"
until_s = 1.5
pos_m = [0, 0, 0.6]
[[segment]]
type = "hold"
until_s = {duration}
"""


def _scenario(tmp_path, vibration: str, duration: float = 3.0, dt: float = DT_16K, name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(_HOVER.format(duration=duration, dt=dt, vibration=vibration))
    return load_scenario(path)


def _peak_hz(x: np.ndarray, fs: float, f_near: float, width: float) -> float:
    """Frequency of the largest spectral line within +-width of f_near (zero-padded periodogram,
    parabolic interpolation)."""
    n = len(x)
    nfft = 16 * n
    spec = np.abs(np.fft.rfft((x - x.mean()) * signal.windows.hann(n), nfft))
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    band = np.flatnonzero(np.abs(f - f_near) <= width)
    i = band[np.argmax(spec[band])]
    a, b, c = np.log(spec[i - 1 : i + 2])
    return float(f[i] + 0.5 * (a - c) / (a - 2 * b + c) * (f[1] - f[0]))


@pytest.mark.parametrize("blades", [2, 3])
def test_rotor_lines_at_k_times_rotor_speed(tmp_path, blades):
    vib = f"imbalance_g_mm = [20, 0, 0, 0]\nblades = {blades}\nblade_pass_ratio = [0.1, 0, 0, 0]"
    chunk, _ = run_all(_scenario(tmp_path, vib))
    k = chunk.t_s >= 2.0  # airborne, settled
    w_fr = chunk.rotor_speed_rad_s[k, 0].mean() / (2 * np.pi)
    assert 50 < w_fr < 80  # hover of the APC 10x4.7 model: ~64 Hz
    acc = chunk.acc_m_s2[k]
    # static imbalance: 1x in the rotor plane; blade pass: blades x 1 along the rotor axis
    f1 = _peak_hz(acc[:, 0], 1 / DT_16K, w_fr, 0.3 * w_fr)
    fb = _peak_hz(acc[:, 2], 1 / DT_16K, blades * w_fr, 0.3 * w_fr)
    assert f1 == pytest.approx(w_fr, rel=0.02)
    assert fb == pytest.approx(blades * w_fr, rel=0.02)  # k = 2 for two blades


def _chip_profile(triad: dict, rate_hz: float) -> dict:
    return {
        "clock": {"rate_hz": rate_hz},
        "accelerometer": {"quantize": False, **triad},
        "gyroscope": {"quantize": False, **triad},
    }


def _tone_chunks(f_hz: float, amp: float, duration_s: float, dt: float, offset=0.0, chunk_rows: int = 40_000):
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt
    x = offset + amp * np.sin(2 * np.pi * f_hz * t)
    sig = np.column_stack([x, 0.2 * x, np.zeros(n)])
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    for s in range(0, n, chunk_rows):
        sl = slice(s, s + chunk_rows)
        yield PhysicsChunk(
            t[sl], sig[sl], sig[sl], np.zeros((len(t[sl]), 3)), q[sl], np.zeros((len(t[sl]), 3)), dt
        )


def _fit_amplitude(t: np.ndarray, y: np.ndarray, f_hz: float) -> float:
    a = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t), np.ones_like(t)])
    coef = np.linalg.lstsq(a, y, rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]))


@pytest.mark.parametrize(
    "chip",
    [
        {"internal_rate_hz": 1000.0, "output_data_rate_hz": 1000.0, "bandwidth_hz": 42.0},  # ITG
        {"internal_rate_hz": 3200.0, "output_data_rate_hz": 100.0, "bandwidth_hz": 50.0},  # ADXL
    ],
)
def test_image_tone_aliases_to_d_attenuated_by_the_chip_filter(chip):
    f_host, d = 101.49, 7.0
    odr = chip["output_data_rate_hz"]
    f_out = min(odr, f_host)  # the first decimation below the tone
    f_tone = f_out - d
    prof = profile_from_dict(_chip_profile({**chip, "lowpass_order": 2}, f_host))
    model = SensorModel(prof, seed=0, physics_dt_s=DT_16K, motion_band_hz=f_tone)
    parts = [model.process(c) for c in _tone_chunks(f_tone, 1.0, 12.0, DT_16K)]
    t = np.concatenate([tr.t_sample_s for _, tr in parts])
    y = np.concatenate([s.gyro_rad_s[:, 0] for s, _ in parts])
    keep = t > 2.0  # past the filter's start
    measured = _fit_amplitude(t[keep], y[keep], fold(fold(f_tone, odr), f_host))
    chip_path = model.chip["gyroscope"]
    h = abs(chip_path.frequency_response(f_tone)[0, 0])
    # the host reads the register, held since its last update: the read instants fall uniformly
    # in the hold, an average delay whose gain is sinc(f T) at the frequency the register carries
    f_reg = fold(f_tone, odr)
    hold = abs(np.sinc(f_reg / odr))
    expected = h * hold
    assert 20 * math.log10(measured / expected) == pytest.approx(0.0, abs=1.0)
    assert h < 0.6  # the filter does attenuate the image: a real test


def test_asymmetric_clipping_gives_the_analytic_mean_offset():
    # +-2 g ADXL345-like range, +1 g of gravity plus a 15 m/s^2 vibration: only the top clips
    lim = 20.1
    tri = {
        "internal_rate_hz": 3200.0,
        "output_data_rate_hz": 100.0,
        "bandwidth_hz": 50.0,
        "counts_per_unit": 512 / lim,
        "counts_min": -512,
        "counts_max": 512,
    }
    prof = profile_from_dict(_chip_profile(tri, 101.49))
    b, amp, f = 9.81, 15.0, 311.3
    model = SensorModel(prof, seed=0, physics_dt_s=DT_16K, motion_band_hz=f)
    parts = [model.process(c) for c in _tone_chunks(f, amp, 20.0, DT_16K, offset=b)]
    t = np.concatenate([tr.t_sample_s for _, tr in parts])
    y = np.concatenate([s.acc_m_s2[:, 0] for s, _ in parts])[t > 1.0]
    c = (lim - b) / amp
    offset = -(amp / math.pi) * (math.sqrt(1 - c * c) - c * math.acos(c))
    assert y.mean() - b == pytest.approx(offset, rel=0.05)
    assert model.clip_counts["accelerometer"][0] > 0
    assert model.clip_counts["accelerometer"][1] == 0  # 0.2 x the amplitude: no clipping


def test_soft_mount_transmissibility_is_the_second_order_formula():
    vib = VibrationSettings(
        mount="soft", mount_mass_kg=0.02, mount_stiffness_n_m=316.0, mount_damping_n_s_m=0.503
    )
    st = ModelSettings(timestep_s=DT_16K, gravity_m_s2=(0, 0, 0), imu_offset_m=(0, 0.03, 0.02), vibration=vib)
    m = build_model("flight", st)
    lay = SensorLayout.of(m)
    fn, zeta = vib.mount_natural_hz()[0], vib.mount_damping_ratio()[0]
    body = m.body("quad").id
    for r in (0.5, 1.5, 3.0):
        f = r * fn
        d = mujoco.MjData(m)
        d.qpos[2] = 1.0
        n = int(round(2.0 / DT_16K))
        t = np.arange(n) * DT_16K
        rows = np.empty((n, m.nsensordata))
        for i in range(n):
            s = math.sin(2 * math.pi * f * t[i])
            # a force at the centre of mass and a torque: translation and rotation of the base
            d.xfrc_applied[body] = [5 * s, 3 * s, 4 * s, 0.2 * s, 0.1 * s, 0.5 * s]
            mujoco.mj_step(m, d)
            rows[i] = d.sensordata
        k = t > 1.0
        base, imu = rows[k][:, lay["imu_base_acc"]], rows[k][:, lay["imu_acc"]]
        theory = math.sqrt((1 + (2 * zeta * r) ** 2) / ((1 - r * r) ** 2 + (2 * zeta * r) ** 2))
        for ax in range(3):
            ratio = _fit_amplitude(t[k], imu[:, ax], f) / _fit_amplitude(t[k], base[:, ax], f)
            assert ratio == pytest.approx(theory, rel=0.10), (r, ax)


def test_zero_vibration_settings_change_nothing(tmp_path):
    plain = tmp_path / "plain.toml"
    plain.write_text(
        'kind = "flight"\nduration_s = 1.0\n[[segment]]\ntype = "move"\nuntil_s = 1.0\npos_m = [0, 0, 0.5]\n'
    )
    zero = tmp_path / "zero.toml"
    zero.write_text(
        plain.read_text().replace(
            "duration_s = 1.0\n",
            "duration_s = 1.0\n[model.vibration]\nimbalance_g_mm = 0\n"
            'blade_pass_ratio = [0, 0, 0, 0]\nmount = "rigid"\n',
        )
    )
    a, b = Simulation(load_scenario(plain)), Simulation(load_scenario(zero))
    assert b.vibration is None and b.model.nbody == a.model.nbody
    rows_a = np.vstack([s for _, s in a.sensordata_blocks()])
    rows_b = np.vstack([s for _, s in b.sensordata_blocks()])
    assert np.array_equal(rows_a, rows_b)


def test_settings_the_path_cannot_represent_are_refused(tmp_path):
    from imusim.pipeline.generate import generate

    with pytest.raises(UserError, match="model.timestep_s"):  # 1 kHz cannot integrate ~200 Hz
        Simulation(_scenario(tmp_path, "blade_pass_ratio = 0.05", dt=1e-3, name="coarse"))
    sc = _scenario(tmp_path, "imbalance_g_mm = 5", duration=1.6, dt=2.5e-4, name="r4k")
    with pytest.raises(UserError, match="internal_rate_hz") as exc:  # 4 kHz is not n x 3200 Hz
        generate(sc, "razor", out_dir=tmp_path / "out")
    assert "model.timestep_s" in str(exc.value)
    with pytest.raises(UserError, match="model.vibration.blade_pass_ratio"):
        _scenario(tmp_path, "blade_pass_ratio = 1.5", name="bad")
    with pytest.raises(UserError, match="model.vibration.imbalence_g_mm"):
        _scenario(tmp_path, "imbalence_g_mm = 5", name="typo")
    stand = tmp_path / "stand.toml"
    stand.write_text(
        'kind = "stand"\nduration_s = 1\n[model.vibration]\nmount = "soft"\n[[keyframe]]\nt_s = 0\n'
    )
    with pytest.raises(UserError, match="model.vibration"):
        load_scenario(stand)


def test_spectrum_labels_a_folded_rotor_line():
    fs, n = 101.49, 4096
    t = np.arange(n) / fs
    f_rotor = 63.7
    f_acc = fold(fold(f_rotor, 100.0), fs)  # ADXL345 register at 100 Hz, then the host
    acc = np.column_stack([3.0 * np.sin(2 * np.pi * f_acc * t), np.zeros(n), np.full(n, 9.81)])
    acc += 0.01 * np.random.default_rng(0).standard_normal((n, 3))
    gyro = 0.001 * np.random.default_rng(1).standard_normal((n, 3))
    meta = {
        "vibration": {
            "rotor_speed_median_hz": [f_rotor] * 4,
            "blades": 2,
            "chip": {"accelerometer": {"output_data_rate_hz": 100.0, "clipped_internal_samples": [0, 0, 0]}},
        }
    }
    spec = analyse(ImuStream(t, acc, gyro), meta)
    top = max((p for p in spec.peaks if p.channel == "acc_x"), key=lambda p: p.amplitude)
    assert top.label.startswith("1x") and top.f_hz == pytest.approx(f_acc, abs=0.1)
    assert top.amplitude == pytest.approx(3.0, rel=0.05)
    # ArduPilot's VIBE of a sine of amplitude A: rms of (1 - H_5Hz) a, H the first-order
    # low-pass y += alpha (x - y) at the sample rate, evaluated at the tone
    alpha = (1 / fs) / (1 / fs + 1 / (2 * math.pi * 5.0))
    z1 = np.exp(-2j * np.pi * f_acc / fs)
    high = abs(1 - alpha / (1 - (1 - alpha) * z1))
    assert spec.vibe_m_s2[0] == pytest.approx(3.0 / math.sqrt(2) * high, rel=0.05)


def test_vibration_runs_do_not_depend_on_the_chunking(tmp_path):
    from imusim.pipeline.generate import simulate_in_memory

    sc = _scenario(
        tmp_path,
        "imbalance_g_mm = [30, 1, 2, 1]\nblade_pass_ratio = 0.05\n"
        'mount = "soft"\nmount_stiffness_n_m = 316\nmount_damping_n_s_m = 0.5',
        duration=1.7,
        name="chunks",
    )
    a, ta = simulate_in_memory(sc, "razor", seed=3)
    b, tb = simulate_in_memory(sc, "razor", seed=3, chunk_steps=7_001)
    assert len(a) > 100
    assert np.array_equal(a.acc_counts, b.acc_counts) and np.array_equal(a.gyro_counts, b.gyro_counts)
    assert np.array_equal(ta.rotor_speed_rad_s, tb.rotor_speed_rad_s)
