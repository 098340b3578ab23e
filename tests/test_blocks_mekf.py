"""The block forms of mekf, mekf_marg and complementary (issue 17: ``estimate -o`` streams them): run
block by block, the filter's whole state carried across (quaternion, bias, P, the specific-force
guard's two low-passes, the magnetic disturbance detector and its gyro low-pass; the per-axis
angles of the complementary filter), they give the one-run estimate bit for bit, every field
including the per-sample covariances and innovations that NEES and NIS read, and the same CSV
bytes through ``imu-testbench estimate``.

References are the estimators' own one-run results, never typed-in numbers, on real recordings (the
Razor pitch 55 deg file, 1312 samples, 6-axis; the BROAD fast-rotation trial, 9-axis, 52 518
samples, its first 10 000 for blocks of one row) and on a generated flight past a ferrous object
(mag_ferrous_pass through the razor9 profile, 9-axis, 2233 samples), cut into blocks of 1, 100 and
333 rows. The magnetic disturbance detector changes mekf_marg's estimate on both 9-axis streams
(a field rejected from sample 13 695 of the trial with the defaults; with the new-field acceptance
allowed without rotation, from sample 8237 of the trial and 902 of the flight), so its state
crosses block boundaries while it matters.
"""

from __future__ import annotations

import numpy as np
import pytest

from imusim.analysis.scoring.evaluate import iter_estimate_blocks, run_estimator
from imusim.core.types import ImuStream
from imusim.estimators._quat_kernels import MekfParams, mekf_initial_state, mekf_loop
from imusim.estimators._util import time_step_blocks_s
from imusim.estimators.registry import REGISTRY, AttitudeEstimate
from imusim.formats.razor import read_razor
from helpers.cli import cli

BLOCK_ROWS = (1, 100, 333)
SIX_AXIS = (
    ("mekf", {}),
    ("mekf", {"acc_guard_tol": 0.0, "b0": [0.01, -0.02, 0.005]}),
    ("complementary", {}),
    ("complementary", {"tau_s": 0.5}),
)
ALL = SIX_AXIS + (
    ("mekf_marg", {}),
    ("mekf_marg", {"mag_new_min_gyr_deg_s": 0.0}),
    ("mekf_marg", {"mag_rejection": False}),
)
FLIGHT = "mag_ferrous_pass"
ARRAY_FIELDS = ("t_s", "yaw_rad", "pitch_rad", "roll_rad", "q_world_sensor")


@pytest.fixture(scope="module")
def pitch_stream() -> ImuStream:
    from imusim.core.paths import REAL_RAZOR_FILES, razor_data_dir

    path = razor_data_dir() / REAL_RAZOR_FILES["pitch55"]
    if not path.is_file():
        pytest.skip(f"real Razor recording {path} not found")
    return read_razor(path)


@pytest.fixture(scope="module")
def rotation_trial() -> ImuStream:
    from imusim.core.paths import broad_data_dir
    from imusim.formats.broad import read_trial

    trials = sorted(broad_data_dir().glob("07_*.mat"))
    if not trials:
        pytest.skip(f"BROAD trial 07 not found in {broad_data_dir()}")
    stream, _ = read_trial(trials[0])
    return stream


@pytest.fixture(scope="module")
def flight_stream() -> ImuStream:
    from imusim.pipeline.generate import simulate_in_memory
    from imusim.sim.scenario import load_scenario

    stream, _ = simulate_in_memory(load_scenario(FLIGHT), "razor9", seed=1)
    assert stream.mag_uT is not None
    return stream


def _concat_equal(parts: list, whole) -> None:
    """Each block's value concatenated is the whole's (NaN where the whole has NaN); a scalar
    (a constant alpha) is the same in every block."""
    if whole is None:
        assert all(p is None for p in parts)
        return
    whole = np.asarray(whole)
    if whole.ndim == 0:
        assert all(np.asarray(p).ndim == 0 and p == whole for p in parts)
        return
    joined = np.concatenate([np.asarray(p) for p in parts])
    assert joined.dtype == whole.dtype and joined.shape == whole.shape
    assert np.array_equal(joined, whole, equal_nan=True)


def assert_blocks_equal_whole(parts: list[AttitudeEstimate], whole: AttitudeEstimate) -> None:
    """Every field of the blocks, joined, equals the one-run estimate's bit for bit."""
    for name in ARRAY_FIELDS:
        _concat_equal([getattr(p, name) for p in parts], getattr(whole, name))
    assert all(set(p.info) == set(whole.info) for p in parts)
    for key in whole.info:
        _concat_equal([p.info[key] for p in parts], whole.info[key])
    assert all(p.heading_meaningful == whole.heading_meaningful for p in parts)
    if whole.diagnostics is None:
        assert all(p.diagnostics is None for p in parts)
        return
    d = whole.diagnostics
    for p in parts:
        assert (p.diagnostics.att_frame, p.diagnostics.innovation_dof) == (d.att_frame, d.innovation_dof)
    for name in ("att_cov", "innovation", "innovation_cov"):
        _concat_equal([getattr(p.diagnostics, name) for p in parts], getattr(d, name))


def _check(stream: ImuStream, name: str, params: dict, block_rows: int) -> None:
    spec = REGISTRY[name]
    assert spec.blocks is not None
    whole = run_estimator(spec, stream, params)
    parts = list(iter_estimate_blocks(spec, stream, params, block_rows=block_rows))
    assert len(parts) == -(-len(stream) // block_rows)
    assert all(len(p.t_s) == block_rows for p in parts[:-1])
    assert_blocks_equal_whole(parts, whole)


@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("name, params", SIX_AXIS)
def test_blocks_on_the_razor_recording_are_the_one_run_estimate(pitch_stream, name, params, block_rows):
    _check(pitch_stream, name, params, block_rows)


@pytest.mark.slow
@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("name, params", ALL)
def test_blocks_on_a_broad_trial_are_the_one_run_estimate(rotation_trial, name, params, block_rows):
    # blocks of one row: the trial's first 10 000 samples (35 s; the whole takes 10 s a run)
    stream = rotation_trial.slice(slice(0, 10_000)) if block_rows == 1 else rotation_trial
    _check(stream, name, params, block_rows)


@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
@pytest.mark.parametrize("name, params", ALL)
def test_blocks_on_a_generated_flight_are_the_one_run_estimate(flight_stream, name, params, block_rows):
    _check(flight_stream, name, params, block_rows)


def test_the_guard_states_must_be_carried(pitch_stream):
    """The check above can fail: blocks that restart the guard's two low-passes (its slow mean of
    |acc| and the low-passed deviation) at every block, all else carried, give other numbers."""
    from imusim.estimators.mekf import NO_MAG, filter_args
    from imusim.estimators._quat_common import prepare_inputs

    spec = REGISTRY["mekf"]
    t, acc, gyro, start = prepare_inputs(
        pitch_stream.t_s, pitch_stream.acc_m_s2, pitch_stream.gyro_rad_s, None
    )
    args = filter_args(**{k: v for k, v in spec.defaults().items() if k != "q0"})
    state = mekf_initial_state(start, args[3], args[4])
    qs = []
    for lo, hi, dt in time_step_blocks_s(t, 333):
        state["g_ref"] = state["d2"] = 0.0
        q, *_, state = mekf_loop(
            dt, acc[lo:hi], gyro[lo:hi], *NO_MAG, MekfParams(*args[:3], *args[5:]), state
        )
        qs.append(q)
    whole = spec.run(pitch_stream.t_s, pitch_stream.acc_m_s2, pitch_stream.gyro_rad_s)
    assert np.array_equal(qs[0], whole.q_world_sensor[:333])  # nothing restarted yet
    assert not np.array_equal(np.concatenate(qs), whole.q_world_sensor)


def test_the_kernel_leaves_its_start_state_alone(pitch_stream):
    from imusim.estimators.mekf import NO_MAG, filter_args

    spec = REGISTRY["mekf"]
    args = filter_args(**{k: v for k, v in spec.defaults().items() if k != "q0"})
    state = mekf_initial_state(np.array([1.0, 0.0, 0.0, 0.0]), args[3], args[4])
    before = state.copy()
    n = 200
    t = pitch_stream.t_s[:n]
    dt = np.concatenate([[0.0], np.diff(t)])
    *_, after = mekf_loop(
        dt,
        pitch_stream.acc_m_s2[:n].copy(),
        pitch_stream.gyro_rad_s[:n].copy(),
        *NO_MAG,
        MekfParams(*args[:3], *args[5:]),
        state,
    )
    assert np.array_equal(state, before) and not np.array_equal(after, before)


@pytest.fixture(scope="module")
def flight_9dof_file(tmp_path_factory):
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    d = tmp_path_factory.mktemp("flight")
    generate(load_scenario(FLIGHT), "razor9", seed=1, out_dir=d)
    return d / f"{FLIGHT}.9dof.txt"


@pytest.mark.parametrize("block_rows", [100, 333])
@pytest.mark.parametrize(
    "name, params",
    [
        ("mekf", ""),
        ("mekf_marg", "mag_new_min_gyr_deg_s=0"),
        ("complementary", ""),
        ("complementary", "tau_s=0.5"),
    ],
)
def test_estimate_csv_written_in_blocks_is_the_one_run_csv(
    real_pitch, flight_9dof_file, tmp_path, monkeypatch, name, params, block_rows
):
    """``estimate -o`` (blocks of ``block_rows``) writes the bytes ``estimate`` prints to standard
    output (the one-run estimate): on the Razor recording, and for mekf_marg on the generated
    flight's 9-axis file."""
    import imusim.analysis.scoring.evaluate as evaluate

    src = flight_9dof_file if name == "mekf_marg" else real_pitch
    extra = ["-p", params] if params else []
    code, whole = cli("estimate", src, "-e", name, *extra)
    assert code == 0 and whole.count("\n") > 1000
    monkeypatch.setattr(evaluate, "BLOCK_ROWS", block_rows)
    out = tmp_path / "est.csv"
    code, _ = cli("estimate", src, "-e", name, *extra, "-o", out)
    assert code == 0
    assert out.read_bytes() == whole.encode("ascii")


@pytest.mark.parametrize("block_rows", BLOCK_ROWS)
def test_the_detectors_gyro_low_pass_in_blocks_is_the_one_run_norm(rotation_trial, block_rows):
    """The gyro low-pass whose norm the new-field acceptance reads, block after block, is vqf9d's
    one-run norm (:meth:`DetectorSettings.compile`) bit for bit; its threshold (20 deg/s) lies
    far below this trial's rates, so the estimates above would not show a restart of it."""
    from imusim.estimators._marg_common import LowPassNorm
    from imusim.estimators._util import nominal_step_s
    from imusim.estimators.vqf import DetectorSettings, butterworth_tau

    gyro = np.ascontiguousarray(rotation_trial.gyro_rad_s[:20_000])
    ts = nominal_step_s(rotation_trial.t_s)
    detector = DetectorSettings.checked(0.05, 20.0, 0.1, 10.0, 20.0, 5.0, 20.0, 0.5, 60.0, 2.0)
    _, whole = detector.compile(ts, gyro, 0.5)
    low_pass = LowPassNorm(*butterworth_tau(0.5, ts), gyro[0])
    parts = [low_pass(gyro[lo : lo + block_rows]) for lo in range(0, len(gyro), block_rows)]
    assert np.array_equal(np.concatenate(parts), whole)
    restarted = [
        LowPassNorm(*butterworth_tau(0.5, ts), gyro[lo])(gyro[lo : lo + block_rows])
        for lo in range(0, len(gyro), block_rows)
    ]
    assert not np.array_equal(np.concatenate(restarted), whole)
