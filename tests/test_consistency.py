"""Consistency (NEES, NIS) of the Kalman-type filters with Q and R from the profile's theory,
the chi-squared bands, and the theory's units."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from imusim import estimators
from imusim.analysis.scoring import consistency as cs
from imusim.analysis.studies import kalman_theory as kt
from imusim.analysis.studies.sweep import theoretical_optimum
from imusim.pipeline.memory import simulate
from imusim.sensor.profile import load_profile

RUNS = 16
DURATION_S = 25.0
SETTLE_S = 2.0


@pytest.fixture(scope="module")
def white_rw_profile():
    """razor's white noise (and integer counts) plus a gyro bias random walk, nothing else."""
    prof = load_profile("razor").white_noise_only()
    return replace(prof, name="razor-white+rw", gyro=replace(prof.gyro, bias_random_walk=np.full(3, 2e-4)))


@pytest.fixture(scope="module")
def still_runs(white_rw_profile):
    """RUNS seeds of the static stand scenario (25 s) with that profile."""
    return [
        simulate(
            "static", white_rw_profile, seed=seed, duration_s=DURATION_S, format="razor", cache_physics=True
        )
        for seed in range(RUNS)
    ]


def test_chi2_band_is_the_quantiles():
    lo, hi = cs.chi2_band(2)
    assert lo == pytest.approx(chi2.ppf(0.025, 2)) and hi == pytest.approx(chi2.ppf(0.975, 2))
    lo, hi = cs.chi2_band(3, 100)
    assert lo == pytest.approx(chi2.ppf(0.025, 300) / 100)
    # a sample of chi2(3) draws: 95 % inside the per-sample band, mean near 3
    x = np.random.default_rng(0).chisquare(3, 200_000)
    st = cs.chi_square_stat(x, 3)
    assert st.hit_rate == pytest.approx(0.95, abs=0.003) and st.mean == pytest.approx(3, rel=0.01)
    pooled = cs.pool([cs.chi_square_stat(x[:1000], 3), cs.chi_square_stat(x[1000:], 3)])
    assert pooled.n_samples == len(x) and pooled.mean == pytest.approx(st.mean)


def test_theory_matches_the_1d_filter_theory_and_the_profile(white_rw_profile):
    prof = white_rw_profile
    th2 = kt.recommend(prof, "kalman2")
    p = theoretical_optimum(prof, "pitch")
    r = theoretical_optimum(prof, "roll")
    assert th2.params["gyro_var"] == pytest.approx(0.5 * (p["gyro_var_rad2_s"] + r["gyro_var_rad2_s"]))
    assert th2.params["acc_var"] == pytest.approx(0.5 * (p["acc_var_rad2"] + r["acc_var_rad2"]))
    assert th2.params["bias_var"] == pytest.approx(2e-4**2)  # K^2, nominal counts per unit
    thm = kt.recommend(prof, "mekf")
    assert thm.params["P0_att"] == thm.params["acc_var"]
    assert thm.params["gyro_var"] == pytest.approx(
        np.mean(prof.gyro.noise_density**2) + (1 / 823.6268305005584) ** 2 / 12 / prof.rate_hz, rel=1e-3
    )
    with pytest.raises(ValueError):
        kt.recommend(prof, "madgwick")


@pytest.mark.parametrize("name", ["kalman2", "mekf"])
def test_theory_q_and_r_give_a_consistent_filter(name, white_rw_profile, still_runs):
    """The 95 % NEES band holds >= 90 % of the samples over 16 runs (0.95 when consistent), and
    the mean NEES is near its dof (2: pitch and roll, or the MEKF's tilt)."""
    th = kt.recommend(white_rw_profile, name)
    per_run = []
    for stream, truth in still_runs:
        est = estimators.get(name).run(stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, **th.params)
        per_run.append(cs.consistency(est, truth, settle_s=SETTLE_S))
    nees = cs.pool([c.nees for c in per_run])
    nis = cs.pool([c.nis for c in per_run])
    assert nees.dof == 2 and nees.n_samples > RUNS * 2000
    assert nees.hit_rate >= 0.90
    assert nees.mean == pytest.approx(2.0, rel=0.15)
    assert nis.dof == 2 and nis.mean == pytest.approx(2.0, rel=0.15)
    # a filter that trusts the accelerometer 30x too much is not consistent
    bad = {**th.params, "acc_var": th.params["acc_var"] / 30}
    stream, truth = still_runs[0]
    est = estimators.get(name).run(stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, **bad)
    c = cs.consistency(est, truth, settle_s=SETTLE_S)
    assert c.nis.mean > 10 and c.nis.hit_rate < 0.5 and not c.nis.mean_in_band


def test_kalman_diagnostics_follow_the_kernel():
    """The 1-D filter's innovation variance S = P_pred + R and posterior P equal filterpy's."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(4)
    n, dt = 300, 0.01
    t = np.arange(n) * dt
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 0.05, (n, 3))
    gyro = rng.normal(0, 0.02, (n, 3))
    q, r = 1e-3, 1e-4
    est = estimators.get("kalman").run(t, acc, gyro, gyro_var=q, acc_var=r)
    from imusim.estimators.tilt import tilt_from_acc

    z, _ = tilt_from_acc(acc)
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x[:] = z[0]
    kf.P[:] = r
    kf.F[:] = 1.0
    kf.H[:] = 1.0
    kf.R[:] = r
    from imusim.estimators._util import time_steps_s

    steps = time_steps_s(t)  # the estimators' steps (the first is 0)
    for k in range(n):
        kf.B = np.array([[steps[k]]])
        kf.Q[:] = q * steps[k]
        kf.predict(u=gyro[k, 0])
        kf.update(z[k])
        assert est.diagnostics.innovation[k, 0] == pytest.approx(float(kf.y[0, 0]), abs=1e-12)
        assert est.diagnostics.innovation_cov[k, 0, 0] == pytest.approx(float(kf.S[0, 0]), rel=1e-9)
        assert est.diagnostics.att_cov[k, 0, 0] == pytest.approx(float(kf.P[0, 0]), rel=1e-9)


def test_tilt_error_is_the_perpendicular_part_of_the_error_state():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    q_est = Rotation.random(50, random_state=6)
    dtheta = rng.normal(0, 1e-3, (50, 3))
    q_true = q_est * Rotation.from_rotvec(dtheta)  # q_true = q (x) Exp(dtheta)
    e, v = cs.tilt_error_sensor(q_est.as_quat(scalar_first=True), q_true.as_quat(scalar_first=True))
    perp = dtheta - np.einsum("ij,ij->i", dtheta, v)[:, None] * v
    np.testing.assert_allclose(e, perp, atol=3e-6)  # equal to first order: |dtheta|^2 ~ 3e-6


def test_why_inflate_q_table_has_one_row_per_error_source():
    """With one error source at a time on white noise: the turn-on bias (which the white-noise
    theory's P0_bias = 0 says is absent) needs far more Q than white noise alone, and every row
    needs at least as much Q as white noise does."""
    rows = kt.inflation_table(
        load_profile("razor"), estimator="mekf", runs=1, factors=np.logspace(0, 6, 4), vibration=()
    )
    assert [r.source for r in rows] == ["white noise", *kt.ERROR_SOURCES]
    by = {r.source: r for r in rows}
    assert by["turn-on bias"].nees_at_theory > 100 * by["white noise"].nees_at_theory
    for r in rows:
        assert r.dof == 2 and r.nees_at_theory >= 0.9 * by["white noise"].nees_at_theory
        assert r.q_factor >= 1.0
    table = kt.format_inflation(rows)
    assert table.count("\n") == 2 + len(kt.ERROR_SOURCES) and "| turn-on bias |" in table


def _steady_state_tilt_var(theory: dict, rate_hz: float) -> float:
    """Posterior tilt variance [rad^2] the theory's filter settles to on one axis: the scalar
    Riccati recursion of a random walk with Q = gyro_var dt and a measurement of variance R."""
    q, r = theory["gyro_var"] / rate_hz, theory["acc_var"]
    p = r
    for _ in range(20000):
        m = p + q
        p = m * r / (m + r)
    return p


@pytest.mark.slow
def test_why_inflate_q_vibration_rows_follow_the_accelerometer_physics():
    """The vibration rows: rotor vibration on and off on the same flight and seed, white noise
    through the chip's sampling path. What each row must show follows from what the chip passes
    to the accelerometer (measured from the streams, on minus off: the noise cancels):

    * balanced props: the chip passes more vibration variance than the white noise has (the
      rotor lines aliased by the 100 Hz register), but at 35-39 Hz, where the theory's filter
      (gain ~ sqrt(Q/R) ~ 3e-3 per sample) passes almost nothing, and the mean tilt it adds
      is tiny against the filter's own tilt variance P_ss: the NEES moves by well under the
      dof's tenth, and so the consistent Q hardly moves;
    * chipped prop: the normalised accelerometer rectifies the vibration into a mean tilt d.
      The filter follows the accelerometer's mean (the gyro has no bias), and after an update
      its tilt variance is below R = acc_var, so at every Q the NEES is at least about
      d^2 / acc_var: when that is far above the dof no Q factor can make the filter consistent,
      and with the theory's Q (P_ss << R) the NEES exceeds d^2 / acc_var.
    """
    prof = load_profile("razor")
    rows = kt.inflation_table(
        prof,
        estimator="mekf",
        runs=1,
        sources=(),
        factors=np.logspace(0, 8, 9),
        vibration_duration_s=8.0,
        vibration_settle_s=5.0,
    )
    assert [r.source for r in rows] == [kt.NO_VIBRATION, *(n for n, _ in kt.VIBRATION_CASES)]
    ref, balanced, chipped = rows
    assert ref.reference == balanced.reference == chipped.reference == kt.NO_VIBRATION
    assert "hover_vibration flight without vibration" in ref.scenario
    assert "hover_bad_prop" in chipped.scenario and "16 kHz" in chipped.scenario
    assert ref.acc_vibration_var_ratio is None and ref.r_factor is not None

    vp = kt.vibration_profile(prof)
    theory = kt.recommend(vp, "mekf").params
    p_ss = _steady_state_tilt_var(theory, vp.rate_hz)
    # the chip passes the rotor lines: more than the white noise's variance on the accelerometer
    assert balanced.acc_vibration_var_ratio > 1.0
    assert np.radians(balanced.acc_tilt_offset_deg) ** 2 / p_ss < 0.05
    assert abs(balanced.nees_at_theory - ref.nees_at_theory) < 0.1 * ref.dof

    d2_over_r = np.radians(chipped.acc_tilt_offset_deg) ** 2 / theory["acc_var"]
    assert d2_over_r > 10 * chipped.dof
    assert chipped.nees_at_theory > d2_over_r
    assert chipped.q_factor == np.inf and chipped.nees_at_factor > chipped.dof
    table = kt.format_inflation(rows)
    assert table.count("\n") == 1 + len(rows) and "| rotor vibration, chipped prop |" in table


def test_score_reports_nees_and_nis(white_rw_profile, tmp_path):
    """score --json has a 'consistency' entry for a Kalman-type estimator only; the text too."""
    import json

    from helpers.cli import cli
    from imusim.sensor.profile import profile_to_toml

    prof_path = tmp_path / "white_rw.toml"
    prof_path.write_text(profile_to_toml(white_rw_profile))
    assert cli("generate", "static", "--profile", prof_path, "--duration", 10, "--out", tmp_path)[0] == 0
    data = tmp_path / "static.txt"
    th = kt.recommend(white_rw_profile, "mekf").params
    params = [x for k, v in th.items() for x in ("-p", f"{k}={v!r}")]
    rc, text = cli("score", data, "-e", "mekf", *params, "--settle", 2, "--json")
    doc = json.loads(text)
    assert rc == 0 and doc["consistency"]["nees"]["dof"] == 2
    assert 0.8 < doc["consistency"]["nees"]["hit_rate"] <= 1.0
    assert doc["consistency"]["nis"]["n_samples"] == doc["n_samples"]
    rc, text = cli("score", data, "-e", "mekf", "--settle", 2)
    assert rc == 0 and "NEES (attitude vs truth)" in text and "NIS (innovations)" in text
    rc, text = cli("score", data, "-e", "madgwick", "--json")
    assert rc == 0 and "consistency" not in json.loads(text)
