"""The offline MEKF smoother (estimators/smoother.py: ``mekf_rts``, ``mekf_rts_marg``): on the
project's simulated flights against the causal MEKF on the same data (attitude and gyro bias),
its block and plugin contracts (blocks of the whole-record result, ``estimate -o``), its
``acausal`` flag in the registry and the outputs, and on the given BROAD trials beside the vqf
package's offline VQF, computed here with BROAD's definitions (skipped without the trials).

The flights: ``attitude_steps`` (22 s) and ``mag_tumble`` (50 s) through the razor9 profile with
every effect off but the white noise and the gyro's turn-on bias (0.0753, 0.0417, 0.0008 rad/s,
i.e. 4.3 / 2.4 / 0.05 deg/s: the Razor's measured one), seed 1.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from imusim import estimators
from imusim.analysis.scoring import broad
from imusim.analysis.scoring.evaluate import evaluate, iter_estimate_blocks, run_estimator
from imusim.analysis.scoring.scoring import broad_rmse_deg
from imusim.estimators.registry import REGISTRY
from helpers.cli import cli
from test_blocks_mekf import assert_blocks_equal_whole

SMOOTHERS = ("mekf_rts", "mekf_rts_marg")
CAUSAL = {"mekf_rts": "mekf", "mekf_rts_marg": "mekf_marg"}


@pytest.fixture(scope="module")
def white_profile():
    from imusim.sensor.profile import load_profile

    return load_profile("razor9").white_noise_only(keep=("gyroscope.bias",))


@pytest.fixture(scope="module")
def flights(white_profile):
    from imusim.pipeline.memory import simulate

    return {name: simulate(name, white_profile, seed=1) for name in ("attitude_steps", "mag_tumble")}


# ---------------------------------------------------------------------------------------------
# on simulated flights, beside the causal MEKF


@pytest.mark.parametrize("flight", ["attitude_steps", "mag_tumble"])
@pytest.mark.parametrize("name", SMOOTHERS)
def test_smoothed_attitude_beats_the_causal_filter_on_the_same_data(flights, name, flight):
    """Measured (inclination RMSE after 2 s): attitude_steps 0.84 deg smoothed against the
    filter's 5.01 (9-axis 0.80 vs 5.00), mag_tumble 0.19 vs 0.85 (0.17 vs 0.86); the 9-axis
    heading 2.07 vs 3.27 and 4.92 vs 7.02 deg. The filter starts from a zero bias 4.3 deg/s off
    and tilts while it learns it; the smoother's bias holds from the first sample."""
    stream, truth = flights[flight]
    ours = evaluate(name, stream, truth, settle_s=2.0).score
    causal = evaluate(CAUSAL[name], stream, truth, settle_s=2.0).score
    assert ours.inclination_rmse_deg < 0.3 * causal.inclination_rmse_deg
    if name == "mekf_rts_marg":
        assert ours.heading_rmse_deg < 0.75 * causal.heading_rmse_deg


@pytest.mark.parametrize("flight", ["attitude_steps", "mag_tumble"])
@pytest.mark.parametrize("name", SMOOTHERS)
def test_the_gyro_bias_is_recovered_from_the_first_sample(flights, white_profile, name, flight):
    """The smoothed bias is within 0.3 deg/s of the true 4.3 / 2.4 / 0.05 deg/s on every sample
    (measured at most 0.28); the filter's is the full bias off at the start (its b0 is zero) and
    reaches the smoothed value only at the end of the record, where both are the same estimate."""
    stream, truth = flights[flight]
    true_bias = white_profile.gyro.bias
    ours = run_estimator(REGISTRY[name], stream).info["gyro_bias_rad_s"]
    causal = run_estimator(REGISTRY[CAUSAL[name]], stream).info["gyro_bias_rad_s"]
    err = np.degrees(np.abs(ours - true_bias))
    assert err.max() < 0.3, err.max(axis=0)
    assert np.degrees(np.abs(causal[0] - true_bias)).max() > 4.0
    assert np.array_equal(ours[-1], causal[-1])  # the last sample: smoothed = filtered


def test_the_forward_pass_is_the_causal_filter_and_the_result_looks_ahead(flights):
    """The smoother's last sample is the filter's last sample bit for bit (the backward pass
    starts there); an early sample changes when only later input changes (acausal), while the
    filter's does not."""
    stream, _ = flights["attitude_steps"]
    t, acc, gyro = stream.t_s, stream.acc_m_s2, stream.gyro_rad_s
    smo = estimators.get("mekf_rts").run(t, acc, gyro)
    fil = estimators.get("mekf").run(t, acc, gyro)
    assert np.array_equal(smo.q_world_sensor[-1], fil.q_world_sensor[-1])
    late = acc.copy()
    late[-200:] = late[-200:] @ np.array([[1.0, 0, 0], [0, 0.99, -0.14], [0, 0.14, 0.99]]).T
    assert not np.array_equal(
        estimators.get("mekf_rts").run(t, late, gyro).q_world_sensor[:10], smo.q_world_sensor[:10]
    )
    assert np.array_equal(
        estimators.get("mekf").run(t, late, gyro).q_world_sensor[:-200], fil.q_world_sensor[:-200]
    )


def test_keeping_the_history_leaves_the_filter_bit_for_bit():
    """mekf_steps with its history arrays gives mekf_loop's every output (the causal filter's
    numbers do not depend on the smoother's bookkeeping)."""
    from imusim.estimators._quat_kernels import MekfParams, mekf_initial_state, mekf_loop, mekf_steps
    from imusim.estimators.mekf import NO_MAG, filter_args

    rng = np.random.default_rng(3)
    n = 3000
    dt = np.full(n, 0.01)
    dt[0] = 0.0
    gyro = rng.normal(0, 0.5, (n, 3))
    acc = np.array([0.3, -0.2, 9.7]) + rng.normal(0, 0.5, (n, 3))
    spec = REGISTRY["mekf"]
    args = filter_args(**{k: v for k, v in spec.defaults().items() if k != "q0"})
    state = mekf_initial_state(np.array([1.0, 0.0, 0.0, 0.0]), args[3], args[4])
    params = MekfParams(*args[:3], *args[5:])
    plain = mekf_loop(dt, acc, gyro, *NO_MAG, params, state)
    history = (np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 6, 6)), np.empty((n, 6, 6)))
    kept = mekf_steps(dt, acc, gyro, *NO_MAG, params, state, history, np.zeros(0))
    for a, b in zip(plain[:-1], kept[:-1]):
        assert np.array_equal(a, b, equal_nan=True)
    assert plain[-1].tobytes() == kept[-1].tobytes()  # the state record after the last sample
    q_pred, _, p_pred, p_filt = history
    assert np.array_equal(p_filt[-1], kept[-1]["P"][0])
    # the prediction adds the process noise: trace(P_pred) > trace(P_filt) of the step before
    assert np.all(np.trace(p_pred[1:], axis1=1, axis2=2) > np.trace(p_filt[:-1], axis1=1, axis2=2))
    assert np.allclose(np.linalg.norm(q_pred, axis=1), 1.0)


def test_the_smoothed_covariance_is_below_the_filtered_one(flights):
    """P_s <= P_f (RTS: the later samples can only add information): on every sample the
    attitude variances of the smoother are at most the filter's (to rounding)."""
    stream, _ = flights["mag_tumble"]
    smo = run_estimator(REGISTRY["mekf_rts_marg"], stream).info["P_diag"]
    fil = run_estimator(REGISTRY["mekf_marg"], stream).info["P_diag"]
    assert np.all(smo <= fil * (1 + 1e-9) + 1e-18)
    # the bias at the start: the filter's prior (1e-4 rad^2/s^2), the smoother's what the whole
    # record tells (5.5e-6, 4.4e-6, 5.8e-6 measured)
    assert np.all(fil[0, 3:] > 0.99e-4)
    assert np.all(smo[0, 3:] < 0.1 * fil[0, 3:])


# ---------------------------------------------------------------------------------------------
# the contracts: registry, blocks, outputs


@pytest.mark.parametrize("name", SMOOTHERS)
def test_declared_acausal_with_the_mekf_parameters(name):
    spec = estimators.get(name)
    assert spec.acausal and not estimators.get(CAUSAL[name]).acausal
    assert spec.blocks is not None and spec.outputs == ("quaternion",)
    causal = estimators.get(CAUSAL[name]).defaults()
    assert spec.defaults() == {**causal, "acc_guard_two_sided": False}
    assert spec.uses_mag == (name == "mekf_rts_marg")


@pytest.mark.parametrize("block_rows", (1, 100, 333))
@pytest.mark.parametrize("name", SMOOTHERS)
def test_blocks_are_the_one_run_estimate(flights, name, block_rows):
    """The block form yields the whole-record result in blocks: joined, every field (the
    covariances and innovations included) is the one run's bit for bit."""
    stream, _ = flights["mag_tumble"]
    spec = REGISTRY[name]
    whole = run_estimator(spec, stream)
    parts = list(iter_estimate_blocks(spec, stream, {}, block_rows=block_rows))
    assert len(parts) == -(-len(stream) // block_rows)
    assert all(len(p.t_s) == block_rows for p in parts[:-1])
    assert_blocks_equal_whole(parts, whole)


def test_estimate_csv_in_blocks_and_the_acausal_mark(real_pitch, tmp_path, monkeypatch):
    """``estimate -o`` (blocks of 333 rows) writes the bytes ``estimate`` prints; the listing, the
    message and ``score --json`` say acausal, and a causal estimator's JSON has no such key."""
    import imusim.analysis.scoring.evaluate as evaluate_module

    code, whole = cli("estimate", real_pitch, "-e", "mekf_rts")
    assert code == 0 and whole.count("\n") > 1000
    monkeypatch.setattr(evaluate_module, "BLOCK_ROWS", 333)
    out = tmp_path / "est.csv"
    code, _ = cli("estimate", real_pitch, "-e", "mekf_rts", "-o", out)
    assert code == 0 and out.read_bytes() == whole.encode("ascii")
    code, text = cli("estimators", "--json")
    items = {e["name"]: e for e in json.loads(text)}
    assert items["mekf_rts"]["acausal"] is True and items["mekf_rts_marg"]["acausal"] is True
    assert "acausal" not in items["mekf"]
    code, text = cli("estimators", "mekf_rts")
    assert code == 0 and "acausal" in text.splitlines()[0]


def test_score_and_broad_json_carry_the_flag(tmp_path, capsys):
    from test_broad import _write_synthetic_trial

    from imusim.cli import main

    _write_synthetic_trial(tmp_path / "01_still_tilted.mat")
    assert main(["broad", str(tmp_path), "-e", "mekf_rts", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["acausal"] is True
    assert doc["trials"][0]["inclination_rmse_deg"] == pytest.approx(0.0, abs=1e-3)  # still: level
    assert main(["broad", str(tmp_path), "-e", "mekf", "--json"]) == 0
    assert "acausal" not in json.loads(capsys.readouterr().out)
    run = broad.score_folder("mekf_rts", tmp_path)
    assert run.acausal and run.to_dict()["acausal"] is True


def test_score_json_of_a_generated_flight_says_acausal(tmp_path):
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    generate(load_scenario("attitude_steps"), "razor", seed=1, out_dir=tmp_path)
    code, text = cli("score", tmp_path / "attitude_steps.txt", "-e", "mekf_rts", "--json")
    assert code == 0 and json.loads(text)["acausal"] is True
    code, text = cli("score", tmp_path / "attitude_steps.txt", "-e", "mekf", "--json")
    assert code == 0 and "acausal" not in json.loads(text)


# ---------------------------------------------------------------------------------------------
# on the given BROAD trials, beside the vqf package's offline VQF


def test_beside_the_offline_vqf_on_the_given_trials(broad_dir):
    """The vqf package's offlineVQF (defaults, whole record, quat6D / quat9D) and ours, scored the
    BROAD way on the movement samples of the four given trials, computed here.

    Measured: offline VQF mean inclination 0.508 deg (6D; 0.312 / 0.959 / 0.249 / 0.513 per
    trial 02/07/10/24), heading 1.375 deg (9D); mekf_rts 0.675 deg (0.326 / 1.223 / 0.625 /
    0.526), mekf_rts_marg heading 1.710 deg (1.121 / 2.253 / 2.187 / 1.279), inclination 0.654.
    So the smoother does NOT beat the offline VQF on these trials (it beats the causal MEKF:
    0.858 deg, heading 1.920); the assertions hold the numbers reached, not the goal."""
    vqf = pytest.importorskip("vqf", reason="vqf (test extra) is not installed")
    from test_broad import _four_trials

    trials = _four_trials(broad_dir)
    ref_inc, ref_head, inc6, inc9, head9, causal6, causal9 = ([] for _ in range(7))
    for stream, truth in trials:
        out = vqf.offlineVQF(
            np.ascontiguousarray(stream.gyro_rad_s),
            np.ascontiguousarray(stream.acc_m_s2),
            np.ascontiguousarray(stream.mag_uT),
            1.0 / stream.meta["rate_hz"],
        )
        ref_inc.append(
            broad_rmse_deg(out["quat6D"], truth.q_world_sensor, truth.valid)["inclination_rmse_deg"]
        )
        ref_head.append(broad_rmse_deg(out["quat9D"], truth.q_world_sensor, truth.valid)["heading_rmse_deg"])
        inc6.append(broad.score_trial(REGISTRY["mekf_rts"], stream, truth).inclination_rmse_deg)
        r9 = broad.score_trial(REGISTRY["mekf_rts_marg"], stream, truth)
        inc9.append(r9.inclination_rmse_deg)
        head9.append(r9.heading_rmse_deg)
        causal6.append(broad.score_trial(REGISTRY["mekf"], stream, truth).inclination_rmse_deg)
        causal9.append(broad.score_trial(REGISTRY["mekf_marg"], stream, truth).heading_rmse_deg)
    assert np.mean(ref_inc) == pytest.approx(0.508, abs=0.005)  # the reference ran as it should
    assert np.mean(ref_head) == pytest.approx(1.375, abs=0.005)
    assert np.mean(inc6) == pytest.approx(0.675, abs=0.005), inc6
    assert np.mean(head9) == pytest.approx(1.710, abs=0.005), head9
    assert np.mean(inc9) == pytest.approx(0.654, abs=0.005), inc9
    # better than the causal filter on every trial; short of the offline VQF on the means
    assert all(a < b for a, b in zip(inc6, causal6)) and all(a < b for a, b in zip(head9, causal9))
    assert np.mean(inc6) > np.mean(ref_inc) and np.mean(head9) > np.mean(ref_head)


def test_the_module_example_runs():
    import doctest

    import imusim.estimators.smoother as mod

    res = doctest.testmod(mod)
    assert res.attempted > 0 and res.failed == 0
