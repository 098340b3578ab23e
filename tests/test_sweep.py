"""Variance sweeps and the 1-D Kalman filter's theory: grid parsing, steady state, scale
invariance, the theoretical optimum's units, and a sweep's best point against the theory."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from imusim import estimators
from imusim.analysis.studies import sweep as sw
from imusim.core.errors import UserError
from imusim.analysis.studies.montecarlo import Twin, simulate
from imusim.sensor.profile import load_profile
from helpers.cli import cli, write_white_profile


@pytest.fixture(scope="module")
def white_profile(tmp_path_factory):
    """The razor profile with every effect off except white noise (and integer counts)."""
    return write_white_profile(tmp_path_factory.mktemp("prof") / "white.toml")


def test_parse_grid():
    ax = sw.parse_grid("gyro_var=1e-6:1e1:25:log")
    v = ax.values()
    assert len(v) == 25 and v[0] == pytest.approx(1e-6) and v[-1] == pytest.approx(10.0)
    assert np.allclose(np.diff(np.log10(v)), 7 / 24)
    assert np.allclose(sw.parse_grid("x=0:1:5:lin").values(), [0, 0.25, 0.5, 0.75, 1])
    for bad in ("gyro_var", "g=1:2", "g=1:2:3:cubic", "g=0:1:5:log", "g=2:1:5", "g=a:1:3", "g=1:2:0"):
        with pytest.raises(UserError):
            sw.parse_grid(bad)


def test_steady_state_is_where_the_filter_converges_and_its_time_constant():
    dt, q, r = 0.01, 1e-3, 1e-2
    t = np.arange(3000) * dt
    still = np.zeros((len(t), 3))
    acc = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    est = estimators.get("kalman").run(t, acc, still, gyro_var=q, acc_var=r)
    ss = sw.steady_state(q, r, dt)
    assert est.info["K"][-1] == pytest.approx(float(ss["K"]), rel=1e-9)
    assert est.info["P_rad2"][-1] == pytest.approx(float(ss["P_post_rad2"]), rel=1e-9)
    # a constant gyro bias b leaves the steady error b * tau (first-order low-pass)
    b = 0.05
    biased = still + [b, 0.0, 0.0]
    est = estimators.get("kalman").run(t, acc, biased, gyro_var=q, acc_var=r)
    assert est.pitch_rad[-1] == pytest.approx(b * float(ss["tau_s"]), rel=1e-6)


def test_output_depends_only_on_the_ratio_of_the_variances(real_pitch):
    """(gyro_var, acc_var) -> (c gyro_var, c acc_var) leaves K and the estimate unchanged."""
    from imusim.formats.readers import read_imu_file

    s = read_imu_file(real_pitch)
    k = estimators.get("kalman")
    a = k.run(s.t_s, s.acc_m_s2, s.gyro_rad_s, gyro_var=1.0, acc_var=1.0)
    b = k.run(s.t_s, s.acc_m_s2, s.gyro_rad_s, gyro_var=0.1, acc_var=0.1)
    assert np.max(np.abs(a.pitch_rad - b.pitch_rad)) < 1e-12
    assert np.max(np.abs(a.info["K"] - b.info["K"])) < 1e-12


def test_theory_units_match_the_simulated_noise(white_profile):
    """gyro_var is the variance growth per second of the integrated gyro, acc_var the per-sample
    variance of the accelerometer angle: both measured on a white-noise-only still run."""
    prof = load_profile(white_profile)
    stream, truth = simulate(Twin("static", str(white_profile), 120.0), seed=3)
    th = sw.theoretical_optimum(prof, "pitch")
    from imusim.estimators.tilt import tilt_from_acc

    pitch, _ = tilt_from_acc(stream.acc_m_s2)
    assert np.var(pitch) == pytest.approx(th["acc_var_rad2"], rel=0.1)
    dt = np.diff(stream.t_s)
    incr = stream.gyro_rad_s[1:, 0] * dt  # angle increment per step, the truth is still
    assert np.mean(incr**2) / np.mean(dt) == pytest.approx(th["gyro_var_rad2_s"], rel=0.1)


@pytest.mark.slow
def test_white_noise_sweep_finds_the_theoretical_optimum(white_profile, tmp_path):
    """A long white-noise-only stand run: the likelihood sweep's best point is within a factor 3
    of the theory in each variance; the RMSE sweep (which only sees the ratio) in the ratio."""
    assert cli("generate", "static", "--profile", white_profile, "--duration", 600, "--out", tmp_path)[0] == 0
    data = tmp_path / "static.txt"
    grid = ["-e", "kalman", "--grid", "gyro_var=1e-10:1e-5:21:log", "--grid", "acc_var=1e-6:1e-3:19:log"]
    rc, text = cli(
        "sweep", data, *grid, "--metric", "pitch_nll", "--profile", white_profile, "--out", tmp_path / "nll"
    )
    assert rc == 0 and "best pitch_nll" in text
    doc = json.loads((tmp_path / "nll" / "sweep.json").read_text())
    r = doc["best_over_theory"]
    assert 1 / 3 < r["gyro_var"] < 3 and 1 / 3 < r["acc_var"] < 3
    assert len(doc["lab_settings"]) == 4
    rows = (tmp_path / "nll" / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 21 * 19 and rows[0].startswith("gyro_var_rad2_s,acc_var_rad2,")
    assert (tmp_path / "nll" / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    rc, text = cli(
        "sweep", data, *grid, "--metric", "pitch_rmse", "--profile", white_profile, "--out", tmp_path / "rmse"
    )
    doc = json.loads((tmp_path / "rmse" / "sweep.json").read_text())
    assert 1 / 3 < doc["best_over_theory"]["ratio"] < 3
    # the valley: its ratio range holds the theory's ratio, and the text says so
    v = doc["valley"]
    assert v["ratio_lo"] <= v["ratio_best"] <= v["ratio_hi"] and v["unit"] == "1/s"
    assert v["ratio_lo"] / 3 < doc["theory"]["ratio_per_s"] < 3 * v["ratio_hi"]
    # tau ~ 1 / sqrt(ratio) at small ratios: a ratio within 3x is a tau within sqrt(3)x
    assert 1 / math.sqrt(3) < v["tau_s"] / doc["theory"]["tau_s"] < math.sqrt(3)
    assert "valley: best gyro_var/acc_var" in text and "time constant tau" in text
    assert doc["valley"]["ratio_best_on_edge"] is False and doc["minimum"] is None
    # the best RMSE is near the optimal filter's steady-state error sqrt(P_post)
    assert doc["best"]["pitch_rmse"] == pytest.approx(doc["theory"]["rmse_deg"], rel=0.3)
    # an existing sweep is not overwritten without --force
    assert cli("sweep", data, *grid, "--out", tmp_path / "rmse")[0] == 1


def test_sweep_runs_on_a_real_recording_without_truth(real_static, tmp_path):
    rc, text = cli(
        "sweep",
        real_static,
        "-e",
        "kalman",
        "--grid",
        "gyro_var=1e-8:1e-2:7:log",
        "--grid",
        "acc_var=1e-5:1e-1:5:log",
        "--metric",
        "roll_nll",
        "--out",
        tmp_path,
    )
    assert rc == 0
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["source"]["truth"] is None and math.isfinite(doc["best"]["roll_nll"])
    # metrics that need a truth are asked for: a clear error
    assert (
        cli(
            "sweep",
            real_static,
            "-e",
            "kalman",
            "--grid",
            "gyro_var=1e-8:1e-2:3:log",
            "--grid",
            "acc_var=1e-5:1e-1:3:log",
            "--out",
            tmp_path / "x",
        )[0]
        == 1
    )


def test_the_library_sweep_is_what_the_command_writes(real_static, tmp_path):
    """im.sweep on the recording in memory holds everything sweep.json and sweep.csv hold: the
    same document (but the provenance, which names the stream's source) and the same CSV bytes;
    with a profile, the theory and the lab's four settings."""
    import imusim as im
    from imusim.formats.recording import read_recording

    grid = ["gyro_var=1e-8:1e-2:7:log", "acc_var=1e-5:1e-1:5:log"]
    argv = [
        "sweep",
        real_static,
        "-e",
        "kalman",
        "--grid",
        grid[0],
        "--grid",
        grid[1],
        "--metric",
        "roll_nll",
    ]
    assert cli(*argv, "--profile", "razor", "--out", tmp_path)[0] == 0
    stream = read_recording(real_static).stream
    res = im.sweep("kalman", stream, None, grid, metric="roll_nll", profile="razor")
    doc = json.loads(res.to_json())
    on_disk = json.loads((tmp_path / "sweep.json").read_text())
    assert doc.pop("source") == {"file": stream.source, "truth": None}
    assert on_disk.pop("source")["truth"] is None
    assert doc == on_disk
    assert res.to_csv().encode("ascii") == (tmp_path / "sweep.csv").read_bytes()
    assert res.theory["axis"] == "roll" and res.theory == on_disk["theory"]
    assert [(p["gyro_var"], p["acc_var"]) for p in res.lab_settings] == list(sw.LAB_SETTINGS)


def test_unknown_grid_parameter_suggests_the_nearest(tmp_path):
    """A typo in a --grid name gets the same 'did you mean' as a typo in -p."""
    import io
    from contextlib import redirect_stderr

    from imusim.cli import main

    data = tmp_path / "d"
    assert cli("generate", "static", "--duration", 1, "--out", data)[0] == 0
    err = io.StringIO()
    with redirect_stderr(err):
        rc = main(
            [
                "sweep",
                str(data / "static.txt"),
                "-e",
                "kalman",
                "--grid",
                "gyro_vr=1e-6:1e-2:3:log",
                "--grid",
                "acc_var=1e-4:1e-2:3:log",
                "--out",
                str(tmp_path / "sw"),
            ]
        )
    assert rc == 2  # a bad option value: usage error
    assert "gyro_vr" in err.getvalue() and "did you mean 'gyro_var'" in err.getvalue()


# ---------------------------------------------------------------------------------------------
# valleys


def test_valley_ratio_and_range_do_not_move_when_both_variances_scale(white_profile, tmp_path):
    """The 1-D filter's RMSE depends on gyro_var / acc_var only: a grid scaled by c in both
    variances reports the same best ratio and range; the ratio range holds the best ratio, tau
    is the steady state's, and a grid whose ratios stop short of the valley is flagged."""
    stream, truth = simulate(Twin("static", str(white_profile), 30.0), seed=5)
    spec = estimators.get("kalman")
    dt = float(np.median(np.diff(stream.t_s)))
    out = []
    for c in (1.0, 1e3):
        axes = [
            sw.parse_grid(f"gyro_var={1e-10 * c:g}:{1e-5 * c:g}:16:log"),
            sw.parse_grid(f"acc_var={1e-6 * c:g}:{1e-2 * c:g}:13:log"),
        ]
        vals = sw.sweep_stream(spec, stream, truth, axes, metric="pitch_rmse")
        res = sw.SweepResult("kalman", axes, "pitch_rmse", vals)
        out.append(sw.valley(res, dt_s=dt))
    a, b = out
    assert a.ratio.best == pytest.approx(b.ratio.best, rel=1e-9)
    assert (a.ratio.lo, a.ratio.hi) == pytest.approx((b.ratio.lo, b.ratio.hi), rel=1e-9)
    assert a.ratio.best_value == pytest.approx(b.ratio.best_value, rel=1e-9)
    assert a.ratio.lo <= a.ratio.best <= a.ratio.hi and a.ratio.lo < a.ratio.hi
    assert not a.ratio.best_on_edge
    assert a.tau_s == pytest.approx(float(sw.steady_state(a.ratio.best, 1.0, dt)["tau_s"]))
    # the valley is near the theory's ratio (white noise only)
    th = sw.theoretical_optimum(load_profile(white_profile), "pitch")
    assert a.ratio.lo / 3 < th["ratio_per_s"] < a.ratio.hi * 3
    # ratios that stop short of the valley: the best ratio is on the edge
    axes = [sw.parse_grid("gyro_var=1e-10:1e-9:3:log"), sw.parse_grid("acc_var=1e-2:1e-1:3:log")]
    res = sw.SweepResult(
        "kalman", axes, "pitch_rmse", sw.sweep_stream(spec, stream, truth, axes, metric="pitch_rmse")
    )
    v = sw.valley(res, dt_s=dt)
    assert v.ratio.best_on_edge and any("WARNING" in s for s in sw.valley_lines(v, None, []))
    assert sw.valley(sw.SweepResult("kalman", axes, "pitch_nll", {"pitch_nll": vals["pitch_rmse"]})) is None


def test_minimum_range_and_a_sharp_run_is_flagged():
    x = np.logspace(-3, 0, 31)
    broad = 1.0 + (np.log10(x) + 1.5) ** 2  # minimum at 10^-1.5, within 5 % for +-0.22 decades
    mr = sw.minimum_range(x, broad)
    assert mr.best == pytest.approx(10**-1.5) and mr.width_decades == pytest.approx(0.4, abs=0.01)
    assert not mr.best_on_edge and sw.minimum_range(x, -np.log10(x)).best_on_edge
    lucky = broad.copy()
    lucky[5] = 0.5  # one run: a deep, one-point minimum
    axes = [sw.GridAxis("beta", 1e-3, 1.0, 31)]
    res = sw.SweepResult("madgwick", axes, "pitch_rmse", {"pitch_rmse": (2 * broad + lucky) / 3})
    spread = sw.run_spread(res, [{"pitch_rmse": broad}, {"pitch_rmse": broad}, {"pitch_rmse": lucky}])
    assert spread.sharp_runs == [2] and spread.per_run[2].best == pytest.approx(x[5])
    assert any("run 2" in s and "sharper" in s for s in sw.valley_lines(None, spread, []))


def test_vectorised_consistency_metrics_equal_the_estimators_diagnostics(white_profile):
    """The Kalman sweep kernel's NEES and NIS (pitch and roll, 2 dof) for a pair equal
    imusim.analysis.scoring.consistency on the kalman estimator's own diagnostics; kalman2 through the
    generic loop likewise."""
    from imusim.analysis.scoring import consistency as cs

    stream, truth = simulate(Twin("static", str(white_profile), 20.0), seed=2)
    for name, axes in (
        ("kalman", ["gyro_var=1e-8:1e-6:2:log", "acc_var=1e-5:1e-4:2:log"]),
        ("kalman2", ["gyro_var=1e-8:1e-6:2:log", "acc_var=1e-5:1e-4:2:log"]),
    ):
        spec = estimators.get(name)
        ax = [sw.parse_grid(a) for a in axes]
        vals = sw.sweep_stream(spec, stream, truth, ax, metric="nees_misfit", settle_s=1.0)
        for i, q in enumerate(ax[0].values()):
            for j, r in enumerate(ax[1].values()):
                est = spec.run(stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, gyro_var=q, acc_var=r)
                c = cs.consistency(est, truth, settle_s=1.0)
                assert vals["nees"][i, j] == pytest.approx(c.nees.mean, rel=1e-9)
                assert vals["nees_hits"][i, j] == pytest.approx(c.nees.hit_rate, rel=1e-9)
                assert vals["nis"][i, j] == pytest.approx(c.nis.mean, rel=1e-9)
                assert vals["nis_hits"][i, j] == pytest.approx(c.nis.hit_rate, rel=1e-9)
                assert vals["nees_misfit"][i, j] == pytest.approx(abs(np.log10(c.nees.mean / 2)))
    with pytest.raises(UserError, match="no covariance"):
        sw.sweep_stream(
            estimators.get("madgwick"), stream, truth, [sw.parse_grid("beta=0.01:0.1:2:log")], metric="nis"
        )
