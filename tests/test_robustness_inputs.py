"""Robustness of the inputs and the run (issue 17): every bad input is a user error with a message,
never an internal error, a hang, a non-finite output or memory that grows with the input.

Inputs are written in the tests. One test (or a few) per class of fault:

1. input read once (pipes: tests/test_fuzz_readers.py), timestamps outside the checksum;
2. values checked: the truth CSV, non-finite estimates, gaps in time;
3. memory bounded: lines without an end, the lag grid across a gap, lazy chunk starts, --jobs;
4. absurd but valid settings: documented limits, output size against the free space;
5. FIFOs never hang (info, verify);
6. no internal error: every estimator on empty, one-sample, constant-time inputs; every
   scenario and profile key on extreme values; fit-profile on equal timestamps;
7. misleading outputs: the lag 'not determinable', the Monte Carlo sample count, 'did you mean'.
"""

from __future__ import annotations

import math
import os
import resource
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from helpers.cli import cli
from imusim.core.errors import UserError

RAZOR_LINE = "{t:.6f},$SFIMU,{a},{b},{c},{d},{e},{f}*{cs:02X}"


def _razor_lines(t_s, counts=(14, 10, 203, 61, 33, 3)) -> bytes:
    from imusim.formats.razor import format_lines

    t = np.asarray(t_s, dtype=np.float64)
    c = np.tile(np.asarray(counts), (len(t), 1))
    return format_lines(t, c[:, :3], c[:, 3:])


def _run_cli(*argv):
    """(exit code, stdout, stderr) of the command line in this process."""
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc, out = cli(*argv)
    return rc, out, err.getvalue()


def _assert_user_error(rc, err):
    assert rc in (1, 2), (rc, err)
    assert "internal error" not in err and "Traceback" not in err, err
    assert "error:" in err


# ------------------------------------------------------------------- 1. timestamps, one read


def test_cut_first_line_is_a_bad_line_naming_file_and_line(tmp_path):
    t = 1426506350.0 + 0.01 * np.arange(50)
    data = _razor_lines(t)[4:]  # the first line lost its first 4 characters: '506350.000000,...'
    p = tmp_path / "cut.txt"
    p.write_bytes(data)
    rc, _, err = _run_cli("info", p)
    _assert_user_error(rc, err)
    assert f"{p}:1:" in err and "timestamp" in err
    rc, out, err = _run_cli("info", p, "--skip-bad-lines", "--json")
    assert rc == 0 and '"time_jump": 1' in out and '"samples": 49' in out


@pytest.mark.slow
def test_estimate_from_stdin_pipe_keeps_every_sample(tmp_path):
    import subprocess
    import sys

    t = 1426506350.0 + 0.01 * np.arange(4000)  # > 64 kB: more than the sniffer's prefix
    data = _razor_lines(t)
    out = tmp_path / "e.csv"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    res = subprocess.run(
        [sys.executable, "-m", "imusim", "estimate", "/dev/stdin", "-e", "tilt", "-o", str(out)],
        input=data,
        capture_output=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert len(out.read_text().splitlines()) == 1 + len(t)


# ------------------------------------------------------------------- 2. values checked


def _truth_file(tmp_path, n=20, edit=None) -> Path:
    from imusim.core.types import GroundTruth
    from imusim.formats.dataset import TRUTH_COLUMNS, format_truth_rows

    t = 100.0 + 0.01 * np.arange(n)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    text = (",".join(TRUTH_COLUMNS) + "\n" + format_truth_rows(GroundTruth(t, q)).decode()).splitlines()
    if edit is not None:
        edit(text)
    p = tmp_path / "x.truth.csv"
    p.write_text("\n".join(text) + "\n")
    return p


def _set(text, row, column, value):
    from imusim.formats.dataset import TRUTH_COLUMNS

    cells = text[row].split(",")
    cells[TRUTH_COLUMNS.index(column)] = value
    text[row] = ",".join(cells)


@pytest.mark.parametrize(
    "column,value,what",
    [
        ("qw", "inf", "not a finite number"),
        ("acc_true_x_m_s2", "nan", "not a finite number"),
        ("gyro_bias_z_rad_s", "-inf", "not a finite number"),
        ("qx", "0.5", "quaternion norm"),
        ("t_s", "0.5", "goes backwards"),
        ("t_sample_s", "0.5", "goes backwards"),
    ],
)
def test_truth_csv_every_value_checked(tmp_path, column, value, what):
    from imusim.core.errors import FormatError
    from imusim.formats.dataset import read_truth_csv

    p = _truth_file(tmp_path, edit=lambda text: _set(text, 7, column, value))
    with pytest.raises(FormatError) as ei:
        read_truth_csv(p)
    assert what in str(ei.value) and ei.value.line == 8 and str(p) in str(ei.value)


def test_truth_csv_unknown_position_stays_allowed(tmp_path):
    from imusim.formats.dataset import read_truth_csv

    truth = read_truth_csv(_truth_file(tmp_path))  # pos/vel written as nan: unknown
    assert truth.pos_world_m is None and len(truth.t_s) == 20


def test_non_finite_estimate_is_an_error_not_an_output(tmp_path):
    t = 1426506350.0 + 0.01 * np.arange(300)
    p = tmp_path / "r.txt"
    p.write_bytes(_razor_lines(t))
    out = tmp_path / "k.csv"
    rc, _, err = _run_cli(
        "estimate", p, "-e", "kalman", "-p", "gyro_var=1e308", "-p", "acc_var=1e308", "-o", out
    )
    _assert_user_error(rc, err)
    assert "non-finite" in err and "kalman" in err and not out.exists()


def test_users_own_estimator_is_guarded_too():
    from imusim import estimators
    from imusim.estimators.registry import REGISTRY, AttitudeEstimate, estimator
    from imusim.analysis.scoring.evaluate import run_estimator
    from imusim.core.types import ImuStream

    @estimator("_test_nan", "returns NaN", params=(), outputs=("pitch",), register=True)
    def _nan(t_s, acc_m_s2, gyro_rad_s):
        return AttitudeEstimate(t_s=np.asarray(t_s), pitch_rad=np.full(len(t_s), np.nan))

    def plain_nan(t_s, acc_m_s2, gyro_rad_s):  # a user's function, not registered
        return AttitudeEstimate(t_s=np.asarray(t_s), roll_rad=np.full(len(t_s), np.inf))

    try:
        t = np.arange(5) * 0.01
        stream = ImuStream(t, np.zeros((5, 3)), np.zeros((5, 3)))
        with pytest.raises(UserError, match="non-finite pitch_rad at sample 0"):
            run_estimator(estimators.get("_test_nan"), stream)
        with pytest.raises(UserError, match="non-finite roll_rad at sample 0"):
            run_estimator(plain_nan, stream)
    finally:
        del REGISTRY["_test_nan"]


def test_gap_in_time_is_held_by_every_estimator_and_warned():
    from imusim import estimators
    from imusim.analysis.scoring.evaluate import run_estimator
    from imusim.analysis.scoring.guards import TimeGapWarning, find_gaps
    from imusim.core.types import ImuStream

    n = 400
    t = 0.01 * np.arange(n)
    t[200:] += 1e6  # an 11-day gap
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    gyro = np.tile([0.3, 0.0, 0.0], (n, 1))  # turning: integrated over the gap it would spin
    mag = np.tile([0.0, 20.0, -45.0], (n, 1))  # for the 9-axis estimators
    stream = ImuStream(t, acc, gyro, mag_uT=mag)
    gaps = find_gaps(t)
    assert gaps.count == 1 and gaps.first_index == 200
    for name in sorted(estimators.REGISTRY):
        spec = estimators.get(name)
        with pytest.warns(TimeGapWarning, match="1 gap"):
            est = run_estimator(spec, stream)
        if name == "gyro":  # hold: no rotation over the gap, only the 0.01 s steps around it
            pitch = est.pitch_rad
            assert pitch[200] == pitch[199]
            np.testing.assert_allclose(pitch[-1], 0.3 * 0.01 * (n - 2), rtol=1e-10)


def test_gap_warning_on_stderr(tmp_path):
    t = 1426506350.0 + 0.01 * np.arange(300)
    t[150:] += 86400.0
    p = tmp_path / "r.txt"
    p.write_bytes(_razor_lines(t))
    rc, _, err = _run_cli("estimate", p, "-e", "madgwick", "-o", tmp_path / "e.csv")
    assert rc == 0 and "warning" in err and "gap" in err and "86400" in err


# ------------------------------------------------------------------- 3. memory


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def test_file_without_line_breaks_reads_in_bounded_memory(tmp_path):
    from imusim.formats.razor import iter_razor_chunks, ReadStats

    p = tmp_path / "noeol.txt"
    with open(p, "wb") as fh:
        for _ in range(64):
            fh.write(b"7" * (1 << 20))  # 64 MB, no LF
    before = _peak_rss_mb()
    stats = ReadStats()
    chunks = list(iter_razor_chunks(p, skip_bad_lines=True, stats=stats, block_bytes=1 << 20))
    assert chunks == []  # lenient: its one line is bad, nothing valid
    assert stats.bad == {"line_too_long": 1} and stats.lines == 1
    assert _peak_rss_mb() - before < 48  # the old reader held the whole 64 MB line (and more)


def test_lag_grid_spans_the_samples_not_the_time():
    from imusim.analysis.scoring.scoring import estimate_lag_s

    rng = np.random.default_rng(1)
    n = 1309
    t = 0.01 * np.arange(n) + rng.uniform(0, 2e-3, n)  # not uniform: the resampling path
    t[600:] += 11 * 86400.0  # an 11-day gap (the old grid: 95 M points, 13.5 GB)
    sig = np.sin(2 * np.pi * 0.5 * t) + 0.1 * rng.standard_normal(n)
    delayed = np.interp(t - 0.05, t, sig)
    before = _peak_rss_mb()
    lag = estimate_lag_s(t, delayed, sig)
    assert _peak_rss_mb() - before < 50
    assert abs(lag - 0.05) < 0.012  # the delay is still found from the samples on each side


def test_chunk_starts_are_lazy():
    from imusim.sim.scenario import load_scenario
    from imusim.sim.simulate import Simulation

    sc = load_scenario("pitch55").with_duration(1e6)  # 1e9 steps: a list of starts was GBs
    sim = Simulation(sc, chunk_steps=1000)
    before = _peak_rss_mb()
    it = sim.sensordata_blocks()
    first, block = next(it)
    it.close()
    assert first == 0 and len(block) == 1000 and _peak_rss_mb() - before < 100


def test_jobs_capped_at_the_cores():
    from imusim.core.executors import available_cores, make_executor

    with make_executor("process", jobs=10 * available_cores() + 3) as ex:
        assert ex.workers == available_cores()


# ------------------------------------------------------------------- 4. absurd settings


def test_duration_beyond_the_limit_refused(tmp_path):
    rc, _, err = _run_cli("generate", "pitch55", "--duration", "1e9", "--out", tmp_path)
    _assert_user_error(rc, err)
    assert "duration" in err and not any(tmp_path.iterdir())


def test_sample_rate_beyond_the_limit_refused(tmp_path):
    from imusim.sensor.profile import profile_from_dict

    with pytest.raises(UserError, match="rate_hz"):
        profile_from_dict({"clock": {"rate_hz": 1e9}})


def test_output_larger_than_the_free_space_refused(tmp_path, monkeypatch):
    import shutil

    from imusim.pipeline import generate as gen
    from imusim.sim.scenario import load_scenario

    real = shutil.disk_usage

    def tiny(path):
        u = real(path)
        return type(u)(u.total, u.total - 10_000, 10_000)  # 10 kB free

    monkeypatch.setattr(shutil, "disk_usage", tiny)
    with pytest.raises(UserError, match="free"):
        gen.generate(load_scenario("pitch55"), "ideal", out_dir=tmp_path)
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------- 5. FIFOs never hang


def _in_thread(fn, timeout_s=20.0):
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["exc"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(timeout_s)
    assert not th.is_alive(), "hangs"
    return box


def test_fifo_without_writer_does_not_hang_info(tmp_path, monkeypatch):
    import imusim.core.errors as errors

    monkeypatch.setattr(errors, "FIFO_WAIT_S", 0.3)
    fifo = tmp_path / "rec.txt"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    box = _in_thread(lambda: _run_cli("info", fifo))
    rc, _, err = box["value"]
    _assert_user_error(rc, err)
    assert "FIFO" in err and time.monotonic() - t0 < 10


def test_fifo_named_json_in_verify_folder_does_not_hang(tmp_path):
    os.mkfifo(tmp_path / "evil.json")
    box = _in_thread(lambda: _run_cli("verify", tmp_path))
    rc, out, err = box["value"]
    assert rc == 1 and "not a regular file" in out and "internal error" not in err


def test_fifo_scenario_file_refused(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    box = _in_thread(lambda: _run_cli("scenarios", fifo))
    rc, _, err = box["value"]
    _assert_user_error(rc, err)


# ------------------------------------------------------------------- 6. no internal error


def _estimator_inputs():
    yield "empty", np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    yield "one sample", np.zeros(1), np.array([[0.0, 0.0, 9.81]]), np.zeros((1, 3))
    yield "constant time", np.full(50, 3.0), np.tile([0.0, 0.0, 9.81], (50, 1)), np.zeros((50, 3))
    yield "two samples", np.array([0.0, 0.01]), np.tile([0.0, 0.0, 9.81], (2, 1)), np.zeros((2, 3))


def test_every_estimator_on_degenerate_inputs_gives_a_result_or_a_user_error():
    from imusim import estimators
    from imusim.analysis.scoring.evaluate import run_estimator
    from imusim.core.types import ImuStream

    for name in sorted(estimators.REGISTRY):
        spec = estimators.get(name)
        for what, t, acc, gyro in _estimator_inputs():
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    stream = ImuStream(t, acc, gyro, mag_uT=np.tile([0.0, 20.0, -45.0], (len(t), 1)))
                    est = run_estimator(spec, stream)
            except UserError:
                continue
            except Exception as exc:  # noqa: BLE001 - this is what the test is about
                pytest.fail(f"{name} on {what}: {type(exc).__name__}: {exc}")
            assert len(est.t_s) == len(t), (name, what)


EXTREME_NUMBERS = [0, -1, 1e-300, 1e-12, 1e12, 1e300, -1e300]


def _scenario_variants():
    stand = (
        'kind = "stand"\nduration_s = {duration}\n[model]\ntimestep_s = {timestep}\n'
        "[[keyframe]]\nt_s = 0\npitch_deg = 0\n[[keyframe]]\nt_s = 0.05\npitch_deg = 5\n"
    )
    flight = (
        'kind = "flight"\nduration_s = {duration}\n[model]\ntimestep_s = {timestep}\n'
        '[controller]\nrate_hz = {rate}\n[[segment]]\ntype = "hold"\nuntil_s = 0.05\n'
    )
    for x in EXTREME_NUMBERS:
        yield "stand duration", stand.format(duration=x, timestep=0.001)
        yield "stand timestep", stand.format(duration=0.05, timestep=x)
        yield "flight timestep", flight.format(duration=0.05, timestep=x, rate=500)
        yield "flight controller rate", flight.format(duration=0.05, timestep=0.001, rate=x)
        for key in ("max_saturated_s", "max_position_error_m", "max_attitude_error_rms_deg"):
            yield (
                f"flight health.{key}",
                flight.format(duration=0.05, timestep=0.001, rate=500) + f"[health]\n{key} = {x}\n",
            )


def test_every_scenario_key_on_extreme_values_is_ok_or_a_user_error(tmp_path):
    """What ``scenarios`` calls ok must generate (a short run); the rest is a UserError."""
    from imusim.pipeline.generate import simulate_in_memory
    from imusim.sim.scenario import load_scenario

    for i, (what, text) in enumerate(_scenario_variants()):
        p = tmp_path / f"s{i}.toml"
        p.write_text(text)
        try:
            sc = load_scenario(p)
        except UserError:
            continue
        except Exception as exc:  # noqa: BLE001
            pytest.fail(f"{what}: load: {type(exc).__name__}: {exc}\n{text}")
        try:
            stream, _ = simulate_in_memory(sc, "ideal")
        except UserError:
            continue
        except Exception as exc:  # noqa: BLE001
            pytest.fail(f"{what}: ok to load, then {type(exc).__name__}: {exc}\n{text}")
        assert np.all(np.isfinite(stream.acc_m_s2)), what


def _profile_keys():
    from imusim.sensor.profile import _CLOCK_KEYS, _TRIAD_KEYS

    for key in _TRIAD_KEYS:
        for table in ("accelerometer", "gyroscope"):
            yield table, key
    for key in _CLOCK_KEYS:
        yield "clock", key


def test_every_profile_key_on_extreme_values_is_ok_or_a_user_error():
    from imusim.pipeline.generate import simulate_in_memory
    from imusim.sensor.profile import profile_from_dict
    from imusim.sim.scenario import load_scenario

    sc = load_scenario("pitch55").with_duration(0.3)
    for table, key in _profile_keys():
        if table != "accelerometer" and key == "g_sensitivity":
            pass
        values = EXTREME_NUMBERS
        if key in ("misalignment", "g_sensitivity"):
            values = [[[0, x, 0], [0, 0, 0], [0, 0, 0]] for x in EXTREME_NUMBERS]
        elif key == "quantize" or key == "random_phase":
            values = [True, False]
        elif key == "lowpass_order":
            values = [0, 1, 8, 9, 10**6]
        for v in values:
            doc = {table: {key: v}}
            if key in ("counts_min", "counts_max"):
                doc = {
                    table: {
                        "counts_min": -abs(v) if key == "counts_min" else -1,
                        "counts_max": abs(v) + 1 if key == "counts_max" else 1,
                    }
                }
            try:
                prof = profile_from_dict(doc)
                simulate_in_memory(sc, prof)
            except UserError:
                continue
            except Exception as exc:  # noqa: BLE001
                pytest.fail(f"[{table}] {key} = {v!r}: {type(exc).__name__}: {exc}")


def test_fit_profile_on_equal_timestamps_is_a_user_error(tmp_path):
    t = np.full(600, 1426506350.0)
    p = tmp_path / "static.txt"
    p.write_bytes(_razor_lines(t))
    rc, _, err = _run_cli("fit-profile", p, "-o", tmp_path / "p.toml")
    _assert_user_error(rc, err)


# ------------------------------------------------------------------- 7. misleading outputs


def test_lag_on_the_search_bound_is_not_determinable():
    from imusim.analysis.scoring.scoring import estimate_lag_s

    t = 0.01 * np.arange(3000)
    truth = np.sin(2 * np.pi * 0.2 * t)
    ramp = truth + 0.5 * t  # a drift, not a delay: the old estimate sat on -2000 ms
    assert math.isnan(estimate_lag_s(t, ramp, truth))
    assert abs(estimate_lag_s(t, np.interp(t - 0.1, t, truth), truth) - 0.1) < 0.005


def test_monte_carlo_mean_sample_count_is_not_printed_as_a_count():
    from imusim.cli.score import format_score

    angles = {"yaw": None, "pitch": 1.0, "roll": 1.0}
    doc = {
        k: dict(angles)
        for k in ("rmse_deg", "max_abs_deg", "mean_deg", "std_deg", "drift_deg_s", "lag_ms_by_angle")
    }
    doc.update(
        inclination_rmse_deg=1.0,
        heading_rmse_deg=None,
        total_rmse_deg=None,
        lag_ms=None,
        lag_angle="pitch",
        n_samples=4000.25,
    )
    text = format_score(doc, doc)
    assert "samples scored: 4000.25" not in text and "mean" in text
    assert "not determinable" in text


def test_metric_typo_gets_did_you_mean(tmp_path):
    t = 1426506350.0 + 0.01 * np.arange(300)
    p = tmp_path / "r.txt"
    p.write_bytes(_razor_lines(t))
    _truth_file(tmp_path, 300)
    rc, _, err = _run_cli(
        "sweep",
        p,
        "-e",
        "kalman",
        "--metric",
        "pich_rmse",
        "--grid",
        "gyro_var=1e-4:1e-2:3:log",
        "--out",
        tmp_path / "sw",
    )
    assert rc == 2 and "did you mean 'pitch_rmse'" in err
