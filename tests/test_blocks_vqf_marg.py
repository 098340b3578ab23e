"""Block forms of vqf6d, vqf9d, madgwick_marg and mahony_marg (``imu-testbench estimate -o`` on a
long record): run block by block, their whole state carried across, they give the one-run
estimate bit for bit, every field of it, and ``estimate -o`` the same CSV bytes.

The references are the estimators' own one-run results, nothing typed in: 6-axis on real Razor
recordings (pitch 55 deg, and static, where vqf6d's rest detection and rest bias update act);
9-axis on a real BROAD trial (its magnetometer) and on a razor9 stream generated past a ferrous
object (the disturbance detector rejects, then accepts the field again), cut into blocks of 1, 100
and 333 rows.
"""

from __future__ import annotations

import numpy as np
import pytest

from imusim.analysis.scoring.evaluate import iter_estimate_blocks, run_estimator
from imusim.core.types import ImuStream
from imusim.estimators.registry import REGISTRY
from imusim.formats.broad import list_trials, read_trial
from imusim.formats.estimate_csv import iter_estimate_csv, iter_estimates_csv
from imusim.formats.razor import read_razor
from imusim.formats.recording import read_recording
from helpers.cli import cli

SIX_AXIS = ("vqf6d",)
NINE_AXIS = ("vqf9d", "madgwick_marg", "mahony_marg")
BLOCK_ROWS = (1, 100, 333)
ANGLES = ("yaw_rad", "pitch_rad", "roll_rad", "q_world_sensor")
# the flight turns too slowly for vqf9d to accept its first field by rotation; accepted after 5 s
# still instead (as in vqf9d's docstring), the detector then sees the object and the field after it
RAZOR9_PARAMS = {"vqf9d": {"mag_new_min_gyr_deg_s": 0.0}}


@pytest.fixture(scope="module")
def razor9_file(tmp_path_factory):
    """A razor9 CSV recording of the mag_ferrous_pass flight (22 s, seed 3)."""
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    d = tmp_path_factory.mktemp("razor9")
    generate(load_scenario("mag_ferrous_pass"), "razor9", seed=3, out_dir=d, format="csv")
    return d / "mag_ferrous_pass.imu.csv"


@pytest.fixture
def broad_stream(broad_dir) -> ImuStream:
    stream, _ = read_trial(list_trials(broad_dir)[-1])  # 24_disturbed_tapping_A of the four shipped
    assert stream.mag_uT is not None
    return stream


def assert_same_estimate(parts, whole, block_rows):
    """The blocks, joined, are ``whole``: every angle, quaternion and info array, bit for bit."""
    assert len(parts) == -(-len(whole.t_s) // block_rows)
    assert all(len(p.t_s) == block_rows for p in parts[:-1])
    assert np.array_equal(np.concatenate([p.t_s for p in parts]), whole.t_s)
    for field in ANGLES:
        if getattr(whole, field) is None:
            assert all(getattr(p, field) is None for p in parts)
        else:
            joined = np.concatenate([getattr(p, field) for p in parts])
            assert np.array_equal(joined, getattr(whole, field)), field
    arrays = {k for k, v in whole.info.items() if isinstance(v, np.ndarray)}
    for key, value in whole.info.items():
        if key in arrays:
            joined = np.concatenate([p.info[key] for p in parts])
            assert joined.dtype == value.dtype and np.array_equal(joined, value), key
        else:
            assert all(p.info[key] == value for p in parts), key
    assert all(p.heading_meaningful == whole.heading_meaningful for p in parts)
    assert b"".join(iter_estimates_csv(parts)) == b"".join(iter_estimate_csv(whole))


@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("recording", ["real_pitch", "real_static"])
def test_vqf6d_blocks_are_the_one_run_estimate(request, recording, block_rows):
    stream = read_razor(request.getfixturevalue(recording))
    spec = REGISTRY["vqf6d"]
    assert spec.blocks is not None
    whole = run_estimator(spec, stream)
    if recording == "real_static":  # the rest branch of the bias update is exercised
        assert whole.info["rest"].any() and not whole.info["rest"].all()
    parts = list(iter_estimate_blocks(spec, stream, block_rows=block_rows))
    assert_same_estimate(parts, whole, block_rows)


def test_vqf6d_blocks_with_latency(real_pitch):
    """The latency's prediction (scipy, on a block's rows) is the one-run's too."""
    stream = read_razor(real_pitch)
    spec = REGISTRY["vqf6d"]
    params = {"latency_s": 0.0025}
    whole = run_estimator(spec, stream, params)
    assert not np.array_equal(whole.q_world_sensor, run_estimator(spec, stream).q_world_sensor)
    assert_same_estimate(list(iter_estimate_blocks(spec, stream, params, block_rows=100)), whole, 100)


@pytest.mark.slow
@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("name", NINE_AXIS)
def test_marg_blocks_on_a_broad_trial(broad_stream, name, block_rows):
    spec = REGISTRY[name]
    assert spec.blocks is not None and spec.uses_mag
    whole = run_estimator(spec, broad_stream)
    parts = list(iter_estimate_blocks(spec, broad_stream, block_rows=block_rows))
    assert_same_estimate(parts, whole, block_rows)


@pytest.mark.slow
@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("name", NINE_AXIS)
def test_marg_blocks_on_a_disturbed_razor9_stream(razor9_file, name, block_rows):
    stream = read_recording(razor9_file).stream
    spec = REGISTRY[name]
    params = RAZOR9_PARAMS.get(name, {})
    whole = run_estimator(spec, stream, params)
    if name == "vqf9d":  # the field is rejected near the object and used again after it
        disturbed = whole.info["mag_disturbed"]
        assert disturbed.any() and not disturbed.all()
        assert np.any(np.diff(disturbed.astype(int)) > 0)  # turned disturbed after a reference
    parts = list(iter_estimate_blocks(spec, stream, params, block_rows=block_rows))
    assert_same_estimate(parts, whole, block_rows)


def _estimate_file_bytes(path, name, tmp_path, monkeypatch, block_rows, params=None) -> bytes:
    import imusim.analysis.scoring.evaluate as evaluate

    monkeypatch.setattr(evaluate, "BLOCK_ROWS", block_rows)
    out = tmp_path / f"{name}_{block_rows}.csv"
    options = [a for k, v in (params or {}).items() for a in ("-p", f"{k}={v}")]
    code, _ = cli("estimate", path, "-e", name, "-o", out, *options)
    assert code == 0
    return out.read_bytes()


@pytest.mark.parametrize("name", SIX_AXIS)
def test_estimate_out_in_blocks_is_the_whole_csv_6axis(real_pitch, name, tmp_path, monkeypatch):
    whole = b"".join(iter_estimate_csv(run_estimator(REGISTRY[name], read_razor(real_pitch))))
    for rows in (100, 333):
        assert _estimate_file_bytes(real_pitch, name, tmp_path, monkeypatch, rows) == whole


@pytest.mark.parametrize("name", NINE_AXIS)
def test_estimate_out_in_blocks_is_the_whole_csv_9axis(razor9_file, name, tmp_path, monkeypatch):
    stream = read_recording(razor9_file).stream
    params = RAZOR9_PARAMS.get(name, {})
    whole = b"".join(iter_estimate_csv(run_estimator(REGISTRY[name], stream, params)))
    for rows in (100, 333):
        assert _estimate_file_bytes(razor9_file, name, tmp_path, monkeypatch, rows, params) == whole


def test_nominal_step_is_numpys_median_of_the_positive_steps(real_razor_files):
    """The in-place median (one temporary, for a long record's filter coefficients) is
    np.median's number: on the real recordings, and on steps with repeats, zeros and odd and even
    counts."""
    from imusim.estimators._util import nominal_step_s

    def reference(t):
        steps = np.diff(t)
        return float(np.median(steps[steps > 0]))

    for path in real_razor_files.values():
        t = read_razor(path).t_s
        assert nominal_step_s(t) == reference(t)
    rng = np.random.default_rng(17)
    for n in (2, 3, 4, 5, 50, 51, 1000):
        t = np.cumsum(rng.integers(0, 4, n) * 0.0098)
        if np.any(np.diff(t) > 0):
            assert nominal_step_s(t) == reference(t)
    assert nominal_step_s(np.zeros(5), default=0.01) == 0.01
