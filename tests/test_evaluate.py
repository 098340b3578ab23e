"""imusim.analysis.scoring.evaluate: an estimator given by name, by spec or as a plain user callable, run
on a stream and scored; its document is exactly the one ``score --json`` prints.

The plain-callable case: a pure pitch motion (yaw = roll = 0) and an "estimator" that returns the
true pitch plus a constant offset d. The wrapped error is d on every sample, so RMSE = max = mean
= d and std = drift = 0; the error rotation Rx(p + d) Rx(p)^-1 = Rx(d) is a tilt, so the
inclination RMSE is d too (BROAD's definition). Nothing here comes from a run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imusim import estimators
from imusim.estimators.registry import AttitudeEstimate
from imusim.analysis.scoring.evaluate import Evaluation, evaluate, get_spec, run_estimator
from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from helpers.cli import cli

FS_HZ, N = 100.0, 1000


@pytest.fixture(scope="module")
def pitching():
    t = np.arange(N) / FS_HZ
    pitch = 0.6 * np.sin(2 * np.pi * 0.25 * t)
    rot = Rotation.from_euler("ZXY", np.column_stack([0 * t, pitch, 0 * t]))
    acc = rot.inv().apply([0.0, 0.0, 9.81])
    gyro = np.column_stack([np.gradient(pitch, t), 0 * t, 0 * t])
    stream = ImuStream(t, acc, gyro, source="pitching")
    truth = GroundTruth(t, rot.as_quat(scalar_first=True), source="pitching-truth")
    return stream, truth, pitch


def test_plain_callable_is_run_and_scored(pitching):
    stream, truth, pitch = pitching

    def offset_pitch(t_s, acc_m_s2, gyro_rad_s, offset_deg=0.0):
        # the test's own "estimator": the exact pitch the accelerometer gives, plus an offset
        p = np.arctan2(acc_m_s2[:, 1], acc_m_s2[:, 2]) + np.radians(offset_deg)
        return AttitudeEstimate(t_s, pitch_rad=p, roll_rad=np.zeros(len(t_s)))

    ev = evaluate(offset_pitch, stream, truth, params={"offset_deg": 2.0})
    assert isinstance(ev, Evaluation)
    assert ev.estimator == "offset_pitch" and ev.params == {"offset_deg": 2.0}
    assert ev.file == "pitching" and ev.truth_source == "pitching-truth"
    np.testing.assert_allclose(ev.estimate.pitch_rad, pitch + np.radians(2.0), atol=1e-12)
    sc = ev.score
    assert sc.n_samples == N
    for metric in (sc.rmse_deg, sc.max_abs_deg, sc.mean_deg):
        assert metric["pitch"] == pytest.approx(2.0, abs=1e-9)
    assert sc.std_deg["pitch"] == pytest.approx(0.0, abs=1e-9)
    assert sc.drift_deg_s["pitch"] == pytest.approx(0.0, abs=1e-9)
    assert sc.rmse_deg["roll"] == pytest.approx(0.0, abs=1e-9)
    assert sc.rmse_deg["yaw"] is None  # the callable gives no yaw
    assert sc.inclination_rmse_deg == pytest.approx(2.0, abs=1e-6)
    doc = ev.to_dict()
    assert list(doc)[:4] == ["file", "estimator", "params", "truth"]
    assert doc["rmse_deg"] == sc.to_dict()["rmse_deg"]


def test_callable_errors_name_the_estimator(pitching):
    stream, truth, _ = pitching

    def picky(t_s, acc_m_s2, gyro_rad_s, gain=1.0):
        if gain <= 0:
            raise ValueError("gain must be > 0")
        return AttitudeEstimate(t_s, pitch_rad=np.zeros(len(t_s)), roll_rad=np.zeros(len(t_s)))

    with pytest.raises(UserError, match=rf"estimator 'picky' \(module {__name__}\): gain must be > 0"):
        evaluate(picky, stream, truth, params={"gain": -1.0}, path="rec.txt")
    with pytest.raises(TypeError, match="not an AttitudeEstimate"):
        run_estimator(lambda t, a, g: None, stream)
    with pytest.raises(UserError, match="did you mean 'madgwick'"):
        evaluate("madgwik", stream, truth)


def test_name_spec_and_registered_function_give_the_same_score(pitching):
    """A registered estimator by name, by spec, and its bare function with the defaults: one
    result (the function gets no defaults filled in, so pass them)."""
    stream, truth, _ = pitching
    spec = get_spec("madgwick")
    by_name = evaluate("madgwick", stream, truth, params={"beta": 0.05})
    by_spec = evaluate(spec, stream, truth, params={"beta": 0.05})
    by_func = evaluate(spec.func, stream, truth, params={**spec.defaults(), "beta": 0.05})
    assert by_name.to_dict() == by_spec.to_dict()
    assert by_name.params == {**spec.defaults(), "beta": 0.05}
    assert by_func.score.to_dict() == by_name.score.to_dict()
    assert estimators.get("madgwick") is spec


def test_to_dict_is_the_score_json_document(tmp_path):
    from imusim.formats.dataset import read_truth_csv
    from imusim.formats.readers import read_imu_file

    assert cli("generate", "pitch55", "--duration", 3, "--out", tmp_path)[0] == 0
    data = tmp_path / "pitch55.txt"
    rc, text = cli("score", data, "-e", "kalman", "-p", "gyro_var=1e-6", "--settle", 0.5, "--json")
    assert rc == 0
    ev = evaluate(
        "kalman",
        read_imu_file(data),
        read_truth_csv(tmp_path / "pitch55.truth.csv"),
        params={"gyro_var": 1e-6},
        settle_s=0.5,
        path=data,
    )
    assert json.dumps(ev.to_dict(), indent=2, default=str) + "\n" == text
