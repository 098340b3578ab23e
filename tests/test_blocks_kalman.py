"""The block forms of the linear and accelerometer estimators (kalman, kalman_lab, kalman2, lowpass,
gyro, tilt): run block by block, the filter's whole state carried across, they give the one-run
estimate bit for bit -- every field: the angles, ``info``'s per-sample arrays and the Kalman
filters' diagnostics (the covariances and innovations NEES and NIS are computed from) -- and
``estimate -o`` writes the same CSV bytes as the one-run path.

The references are the estimators' own one-run results on real Razor recordings and on a
simulated flight (the flip, razor profile), also with two seconds cut out of it (a gap: the whole
record's gap threshold must reach every block). Blocks of 1 row (the state carried at every
sample), 100 and 333 (neither divides the record). Nothing is typed in from a run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imusim.analysis.scoring.evaluate import iter_estimate_blocks, run_estimator
from imusim.core.types import ImuStream
from imusim.estimators.registry import REGISTRY, AttitudeEstimate, estimator
from imusim.formats.estimate_csv import iter_estimate_csv, iter_estimates_csv
from imusim.formats.razor import read_razor
from helpers.cli import cli

# (estimator, parameters): every branch that computes something differently
CASES = [
    ("kalman", {}),
    ("kalman", {"x0": -0.7, "P0": 0.0, "gyro_var": 3e-3}),
    ("kalman_lab", {"est_angle0": -np.pi / 4}),
    ("kalman2", {}),
    ("kalman2", {"bias_var": 1e-4, "P0_bias": 0.0}),
    ("lowpass", {}),
    ("lowpass", {"order": 4, "apply_to": "angles", "lab_normalisation": True}),
    ("lowpass", {"mode": "zero_phase"}),
    ("gyro", {}),
    ("gyro", {"rule": "trapezoid", "bias": "linear", "bias_segment_s": [[0.0, 2.0], [9.0, 12.0]]}),
    ("gyro", {"rule": "trapezoid", "bias": "segment", "bias_segment_s": [0.0, 2.0]}),
    ("gyro", {"bias": "constant", "bias_rad_s": [0.07, -0.01, 0.02]}),
    ("tilt", {}),
]
CASE_IDS = [f"{n}-{i}" for i, (n, _) in enumerate(CASES)]
BLOCK_ROWS = (1, 100, 333)


def _arrays(est: AttitudeEstimate) -> dict:
    """Every field of the estimate by name; info's and the diagnostics' entries too."""
    out = {"t_s": est.t_s, "heading_meaningful": est.heading_meaningful}
    for a in ("yaw_rad", "pitch_rad", "roll_rad", "q_world_sensor"):
        out[a] = getattr(est, a)
    for k, v in est.info.items():
        out[f"info.{k}"] = v
    if est.diagnostics is not None:
        for f in dataclasses.fields(est.diagnostics):
            out[f"diagnostics.{f.name}"] = getattr(est.diagnostics, f.name)
    else:
        out["diagnostics"] = None
    return out


def _per_sample(value, n: int) -> bool:
    return isinstance(value, np.ndarray) and value.ndim >= 1 and len(value) == n


def assert_blocks_are_the_whole(
    parts: list[AttitudeEstimate], whole: AttitudeEstimate, block_rows: int
) -> None:
    n = len(whole.t_s)
    assert [len(p.t_s) for p in parts] == [min(block_rows, n - lo) for lo in range(0, n, block_rows)]
    ref = _arrays(whole)
    got = [_arrays(p) for p in parts]
    for name, value in ref.items():
        assert all(g.keys() == ref.keys() for g in got)
        if _per_sample(value, n):
            joined = np.concatenate([g[name] for g in got])
            assert joined.dtype == value.dtype and joined.shape == value.shape, name
            assert np.array_equal(joined, value), name  # exact: the same operations in order
        else:  # a per-record value (None, a scalar, the bias fit, a dict): the same in every block
            for g in got:
                assert repr(g[name]) == repr(value), name
    assert b"".join(iter_estimates_csv(parts)) == b"".join(iter_estimate_csv(whole))


def _run_all_sizes(stream: ImuStream, name: str, params: dict) -> None:
    spec = REGISTRY[name]
    assert spec.blocks is not None
    whole = run_estimator(spec, stream, params)
    assert len(whole.t_s) == len(stream)
    for rows in BLOCK_ROWS:
        parts = list(iter_estimate_blocks(spec, stream, params, block_rows=rows))
        assert_blocks_are_the_whole(parts, whole, rows)


@pytest.fixture(scope="module")
def flip_streams() -> dict[str, ImuStream]:
    from imusim.pipeline.generate import simulate_in_memory
    from imusim.sim.scenario import load_scenario

    stream, _ = simulate_in_memory(load_scenario("flip"), "razor", seed=1)
    keep = np.ones(len(stream), dtype=bool)
    keep[700:900] = False  # 2 s of 100 Hz: a gap longer than the 1 s threshold
    cut = ImuStream(stream.t_s[keep], stream.acc_m_s2[keep], stream.gyro_rad_s[keep])
    assert np.max(np.diff(cut.t_s)) > 1.5
    return {"flip": stream, "flip with a gap": cut}


@pytest.mark.slow
@pytest.mark.parametrize(("name", "params"), CASES, ids=CASE_IDS)
@pytest.mark.parametrize("key", ["pitch55", "roll65"])
def test_blocks_on_a_real_recording_are_the_one_run_estimate(real_razor_files, key, name, params):
    _run_all_sizes(read_razor(real_razor_files[key]), name, params)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::imusim.analysis.scoring.guards.TimeGapWarning")
@pytest.mark.parametrize(("name", "params"), CASES, ids=CASE_IDS)
@pytest.mark.parametrize("key", ["flip", "flip with a gap"])
def test_blocks_on_a_simulated_flight_are_the_one_run_estimate(flip_streams, key, name, params):
    _run_all_sizes(flip_streams[key], name, params)


def test_kalman_blocks_carry_the_covariance_the_nees_is_computed_from(real_razor_files):
    """The diagnostics' per-sample covariances and innovations, not one block's worth repeated:
    the variance keeps falling from its start across the block boundaries (P0 = acc_var, then
    towards the steady state), so a block restarted from P0 would show here."""
    stream = read_razor(real_razor_files["pitch55"])
    for name in ("kalman", "kalman2"):
        parts = list(iter_estimate_blocks(REGISTRY[name], stream, block_rows=100))
        cov = np.concatenate([p.diagnostics.att_cov for p in parts])
        assert cov.shape == (len(stream), 2, 2)
        first_of_block = cov[100::100, 0, 0]
        assert np.all(first_of_block < cov[0, 0, 0])
        assert np.all(np.isfinite(np.concatenate([p.diagnostics.innovation for p in parts])))


@pytest.mark.parametrize("name", ["kalman", "kalman2", "lowpass", "gyro", "tilt"])
def test_estimate_out_writes_the_one_run_bytes(real_pitch, tmp_path, monkeypatch, name):
    """``estimate -o`` (blocks of 100 rows) against ``estimate`` to standard output (one run)."""
    import imusim.analysis.scoring.evaluate as evaluate

    monkeypatch.setattr(evaluate, "BLOCK_ROWS", 100)
    out = tmp_path / "est.csv"
    code, _ = cli("estimate", real_pitch, "-e", name, "-o", out)
    assert code == 0
    code, stdout = cli("estimate", real_pitch, "-e", name)
    assert code == 0
    assert out.read_bytes() == stdout.encode("ascii")
    assert out.read_bytes().count(b"\n") == len(read_razor(real_pitch)) + 1


def test_an_estimator_without_block_form_gives_one_block(real_pitch):
    """A plugin's spec has no block form: its one run is the one block."""

    @estimator("level", "always level", outputs=("pitch", "roll"))
    def level(t_s, acc_m_s2, gyro_rad_s):
        return AttitudeEstimate(t_s, pitch_rad=np.zeros(len(t_s)), roll_rad=np.zeros(len(t_s)))

    assert level.blocks is None
    stream = read_razor(real_pitch)
    (only,) = iter_estimate_blocks(level, stream, block_rows=100)
    assert len(only.t_s) == len(stream)


@pytest.mark.parametrize("name", ["kalman", "kalman_lab", "kalman2", "lowpass", "gyro", "tilt"])
def test_block_rows_below_one_is_refused(real_pitch, name):
    stream = read_razor(real_pitch)
    with pytest.raises(ValueError, match="block_rows must be >= 1"):
        list(REGISTRY[name].run_blocks(stream.t_s, stream.acc_m_s2, stream.gyro_rad_s, block_rows=0))
