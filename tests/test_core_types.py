"""The core types' concatenation and the rotations module (Euler convention, product, Slerp)."""

from __future__ import annotations

import numpy as np
import pytest

from scipy.spatial.transform import Rotation, Slerp

from imusim.core.rotations import (
    euler_zxy_from_quat,
    matrix_from_quat,
    quat_conjugate,
    quat_from_euler_zxy,
    quat_from_matrix,
    quat_multiply,
    slerp_quat,
)
from imusim.core.types import LINE_TRUNCATED, GroundTruth, ImuStream, PhysicsChunk


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def test_euler_zxy_is_rz_rx_ry_and_round_trips():
    rng = np.random.default_rng(3)
    yaw = rng.uniform(-3, 3, 20)
    pitch = rng.uniform(-1.4, 1.4, 20)
    roll = rng.uniform(-3, 3, 20)
    q = quat_from_euler_zxy(yaw, pitch, roll)
    R = matrix_from_quat(q)
    for k in range(20):  # the conventions page: R = Rz(yaw) Rx(pitch) Ry(roll)
        np.testing.assert_allclose(R[k], _rz(yaw[k]) @ _rx(pitch[k]) @ _ry(roll[k]), atol=1e-12)
    np.testing.assert_allclose(euler_zxy_from_quat(q), np.column_stack([yaw, pitch, roll]), atol=1e-12)
    q2 = quat_from_matrix(R)
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-12)  # q = -q
    assert euler_zxy_from_quat(np.zeros((0, 4))).shape == (0, 3)


def test_quat_product_conjugate_and_slerp_against_scipy():
    rng = np.random.default_rng(5)
    a = Rotation.random(30, rng=rng)
    b = Rotation.random(30, rng=rng)
    qa, qb = a.as_quat(scalar_first=True), b.as_quat(scalar_first=True)
    np.testing.assert_allclose(quat_multiply(qa, qb), (a * b).as_quat(scalar_first=True), atol=1e-15)
    np.testing.assert_allclose(
        quat_multiply(qa, quat_conjugate(qa)), np.tile([1.0, 0, 0, 0], (30, 1)), atol=1e-15
    )
    # unlike Rotation: a NaN row stays a NaN row, the others are untouched, no normalisation
    qa[3] = np.nan
    prod = quat_multiply(2.0 * qa, qb)
    assert np.all(np.isnan(prod[3])) and np.all(np.isfinite(np.delete(prod, 3, axis=0)))
    np.testing.assert_allclose(np.linalg.norm(np.delete(prod, 3, axis=0), axis=1), 2.0)
    t = np.arange(30.0)
    tq = np.linspace(0.0, 29.0, 77)
    np.testing.assert_allclose(slerp_quat(t, qb, tq), Slerp(t, b)(tq).as_quat(scalar_first=True), atol=1e-15)


def _stream(n, t0=0.0, faults=True):
    rng = np.random.default_rng(int(t0) + n)
    return ImuStream(
        t0 + np.arange(n) * 0.01,
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 3)),
        rng.integers(-9, 9, (n, 3)),
        rng.integers(-9, 9, (n, 3)),
        "s",
        {"x": n},
        rng.integers(0, 3, n).astype(np.uint8) if faults else None,
    )


def test_stream_concat_is_the_inverse_of_slicing():
    whole = _stream(25)
    parts = [whole.slice(slice(0, 7)), whole.slice(slice(7, 7)), whole.slice(slice(7, 25))]
    back = ImuStream.concat(parts)
    for name in ("t_s", "acc_m_s2", "gyro_rad_s", "acc_counts", "gyro_counts", "line_faults"):
        np.testing.assert_array_equal(getattr(back, name), getattr(whole, name))
    assert back.source == "s" and back.meta == {}
    assert ImuStream.concat(parts, source="other", meta={"k": 1}).source == "other"
    # a part without line faults (a real recording): the whole has none
    assert ImuStream.concat([_stream(3), _stream(4, 1.0, faults=False)]).line_faults is None
    with pytest.raises(ValueError):
        ImuStream.concat([])


def test_stream_concat_carries_the_per_row_meta_asked_for():
    parts = [_stream(3), _stream(4, 1.0)]
    for i, p in enumerate(parts):
        p.meta["t_us"] = np.arange(len(p)) + 10 * i
    back = ImuStream.concat(parts, meta={"k": 1}, meta_arrays=("t_us",))
    np.testing.assert_array_equal(back.meta["t_us"], [0, 1, 2, 10, 11, 12, 13])
    assert back.meta["k"] == 1 and "x" not in back.meta


def test_stream_checks_the_line_faults_length():
    s = _stream(4)
    with pytest.raises(ValueError, match="line_faults"):
        ImuStream(s.t_s, s.acc_m_s2, s.gyro_rad_s, line_faults=np.full(3, LINE_TRUNCATED, np.uint8))


def test_truth_and_chunk_concat():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(10, 4))
    t = np.arange(10.0)
    v = rng.normal(size=(10, 3))
    a = GroundTruth(t[:4], q[:4], pos_world_m=v[:4], vel_world_m_s=v[:4], source="a")
    b = GroundTruth(t[4:], q[4:], pos_world_m=v[4:], source="b")
    g = GroundTruth.concat([a, b], meta={"physics_dt_s": 0.001})
    np.testing.assert_array_equal(g.q_world_sensor, q)
    np.testing.assert_array_equal(g.pos_world_m, v)
    assert g.vel_world_m_s is None and g.gyro_true_rad_s is None  # b has no velocity
    assert g.source == "a" and g.meta == {"physics_dt_s": 0.001}
    c = [PhysicsChunk(t[s], v[s], v[s], v[s], q[s], v[s], 0.5, v[s]) for s in (slice(0, 6), slice(6, 10))]
    whole = PhysicsChunk.concat(c)
    assert len(whole) == 10 and whole.dt_s == 0.5
    np.testing.assert_array_equal(whole.vel_world_m_s, v)
