"""Offline (acausal) attitude smoother: the MEKF of estimators/mekf.py run forward over the whole
record, then a Rauch-Tung-Striebel backward pass on its error state; 6-axis ``mekf_rts`` and 9-axis
``mekf_rts_marg``. Each output sample uses the samples after it too: for a recording, not for a
real-time loop (both are declared ``acausal``).

Math
----
Forward: exactly the MEKF, ``mekf`` or ``mekf_marg`` with the same parameters and defaults
(error state x = [dtheta, db] (6,), q_true = q (x) Exp(dtheta), dtheta in the sensor frame;
predict with F = [[R(omega dt)^T, -I dt], [0, I]], accelerometer update with the
specific-force guard, the heading-only magnetometer update, inject and reset). Per sample k it
keeps the predicted quaternion q_p[k], the transition's attitude block R(omega dt)^T, and the
predicted and filtered (after every update and reset) error-state covariances P_p[k], P_f[k]
(:func:`imusim.estimators._quat_kernels.mekf_steps`).

Backward (H. E. Rauch, F. Tung, C. T. Striebel, "Maximum likelihood estimates of linear dynamic
systems", AIAA Journal 3(8), 1965, 1445-1450; on the multiplicative error state as Markley's
MEKF defines it: F. L. Markley, J. Guidance, Control, and Dynamics 26(2), 2003), for k = N - 2
down to 0 (:func:`imusim.estimators._smoother_kernel.rts_backward`)::

    C_k      = P_f[k] F_{k+1}^T P_p[k+1]^-1
    x_p      = [Log(q_p[k+1]^-1 (x) q_s[k+1]), b_s[k+1] - b_f[k]]   smoothed state at k + 1
                                                                    as an error of the prediction
    x_s      = C_k x_p                                              (the filtered error at k has
                                                                    mean 0: it was injected)
    q_s[k]   = q_f[k] (x) Exp(dtheta_s),   b_s[k] = b_f[k] + db_s
    P_s[k]   = P_f[k] + C_k (P_s[k+1] - P_p[k+1]) C_k^T

started at the last sample, where the smoothed estimate is the filtered one. The measurement
noise each update used (the guard's R, the disturbance detector's decisions) is the forward
pass's, so the smoother weighs the samples as the filter did; what it adds is the information of
the later samples. The gyro bias is smoothed with the attitude: ``info['gyro_bias_rad_s']`` is
b_s (the filter reaches the bias only after it has seen the motion that makes it observable; the
smoothed one holds from the start). Without the magnetometer the heading stays the integrated gyro
(unobservable: its variance only grows and no later sample corrects it).

Defaults: the MEKF's (the same physics: the gyro noise density of a Razor/BROAD-class IMU, its
bias walk, the accelerometer direction's variance and the guard); nothing here is tuned on BROAD.

Memory: the forward history is 85 doubles a sample (q_p 4, the 3x3 block, P_p and P_f 6x6 each)
and the backward pass adds 43 (q_s, b_s, P_s) besides the filter's own outputs, about 1.3 kB a
sample: 75 MB for a 57 000-sample BROAD trial, 13 GB for 10 M samples (the streaming filters hold
one block). An acausal estimator cannot stream: its block form runs the whole record first and
then yields the smoothed result in blocks, so ``estimate -o`` holds the whole estimate for it.

Diagnostics: ``att_cov`` is the smoothed attitude covariance P_s[:3, :3] (the error of the
smoothed estimate, for NEES); the innovations and their S are the forward pass's (the smoother
makes no new ones; NIS checks the measurement model both passes share).

Example
-------
A sensor turning on three axes with a constant gyro bias and white noise: the smoothed attitude is
closer to the truth than the filter's, and its bias is the true one from the first sample on.

>>> import numpy as np, estimators
>>> from scipy.spatial.transform import Rotation
>>> rng = np.random.default_rng(0)
>>> t = np.arange(6000) / 100.0
>>> ypr = np.column_stack([0.8 * np.sin(0.3 * t), 0.5 * np.sin(0.7 * t), 0.4 * np.sin(0.5 * t)])
>>> rot = Rotation.from_euler("ZXY", ypr)
>>> acc = rot.inv().apply([0.0, 0.0, 9.81]) + rng.normal(0, 0.1, (6000, 3))
>>> gyro = np.vstack([[0, 0, 0], (rot[:-1].inv() * rot[1:]).as_rotvec() * 100.0])
>>> bias = np.array([0.01, -0.02, 0.015])
>>> gyro = gyro + bias + rng.normal(0, 0.01, (6000, 3))
>>> q0 = rot[0].as_quat(scalar_first=True)
>>> def incl_deg(est):  # rms of the tilt error (the heading is free)
...     err = (Rotation.from_quat(est.q_world_sensor, scalar_first=True) * rot.inv()).as_rotvec()
...     return np.degrees(np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2)))
>>> fwd = estimators.get("mekf").run(t, acc, gyro, q0=q0)
>>> smo = estimators.get("mekf_rts").run(t, acc, gyro, q0=q0)
>>> bool(incl_deg(smo) < 0.7 * incl_deg(fwd)), estimators.get("mekf_rts").acausal
(True, True)
>>> bool(np.abs(smo.info["gyro_bias_rad_s"][0] - bias).max() < 0.003)
True
"""

from __future__ import annotations

import inspect

import numpy as np

from ._quat_common import prepare_inputs
from ._quat_kernels import MekfParams, mekf_initial_state, mekf_steps
from ._smoother_kernel import rts_backward, two_sided_guard
from ._util import row_blocks, time_step_blocks_s
from .mekf import MARG_FORM, MARG_PARAMS, NO_MAG, PARAMS, filter_args, marg_setup, mekf_estimate
from .registry import AttitudeEstimate, Param, estimator
from .vqf import DETECTOR_PARAMS

TWO_SIDED = Param(
    "acc_guard_two_sided",
    False,
    "bool",
    "run the specific-force guard's two low-passes forward and backward "
    "(R grows before a motion too); false: the MEKF's causal guard",
)
# the MEKF's parameters are taken by name and handed on: the smoother is the MEKF's forward pass
_FILTER_ARG_NAMES = tuple(inspect.signature(filter_args).parameters)


def _filter_args_of(mekf_params: dict) -> tuple:
    """:func:`imusim.estimators.mekf.filter_args` of the MEKF parameters given by name."""
    return filter_args(*(mekf_params[name] for name in _FILTER_ARG_NAMES))


SMOOTHER_PARAMS = PARAMS + (TWO_SIDED,)
SMOOTHER_MARG_PARAMS = MARG_PARAMS + (TWO_SIDED,)


def smoothed(t, acc, gyro, mag, gyr_lp_norm, params, state, two_sided) -> tuple:
    """The forward MEKF over the whole record from ``state`` (1,) MEKF_STATE with ``params``
    (MekfParams; ``mag`` (N, 3) and ``gyr_lp_norm`` (N,) [rad/s], or (0, 3) and (0,) for none),
    then the backward pass: (q_s (N, 4), b_s (N, 3) [rad/s], P_s (N, 6, 6), the forward
    innovations (N, 3) and their covariances S (N, 3, 3)). ``two_sided``: the guard's factor
    from :func:`imusim.estimators._smoother_kernel.two_sided_guard` (when the guard is on)."""
    n = len(t)
    ((_, _, dt),) = time_step_blocks_s(t, None)
    p = params
    if two_sided and p.guard_tol > 0.0:
        factor = two_sided_guard(dt, acc, p.guard_tol, p.guard_max, p.guard_tau_s, p.guard_ref_tau_s)
    else:
        factor = np.zeros(0)
    history = (np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 6, 6)), np.empty((n, 6, 6)))
    q_f, b_f, _, _, innov, innov_cov, _ = mekf_steps(
        dt, acc, gyro, mag, gyr_lp_norm, params, state, history, factor
    )
    q_p, rt, p_p, p_f = history
    q_s, b_s, p_s = rts_backward(dt, q_f, b_f, q_p, rt, p_p, p_f)
    return q_s, b_s, p_s, innov, innov_cov


def _blocks(t, q_s, b_s, p_s, innov, innov_cov, block_rows, heading_meaningful):
    """The smoothed whole-record result as consecutive estimates of at most ``block_rows`` rows."""
    for lo, hi in row_blocks(len(t), block_rows):
        p = p_s[lo:hi]
        pdiag = np.ascontiguousarray(np.diagonal(p, axis1=1, axis2=2))
        yield mekf_estimate(
            t[lo:hi],
            q_s[lo:hi],
            b_s[lo:hi],
            pdiag,
            np.ascontiguousarray(p[:, :3, :3]),
            innov[lo:hi],
            innov_cov[lo:hi],
            heading_meaningful=heading_meaningful,
        )


@estimator(
    "mekf_rts",
    "Offline (acausal) MEKF smoother: forward MEKF + Rauch-Tung-Striebel backward pass on the "
    "error state (attitude and gyro bias), acc direction only",
    params=SMOOTHER_PARAMS,
    outputs=("quaternion",),
    block_form=True,
    register=True,
    acausal=True,
)
def mekf_rts(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    acc_guard_two_sided,
    block_rows,
    **mekf_params,
):
    """Smoothed attitude and gyro bias (6-axis) of the whole record, yielded in consecutive
    blocks of at most ``block_rows`` rows (None: one) after the whole-record pass.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    acc_guard_two_sided : bool, the guard on both sides of each sample (module docstring)
    **mekf_params
        The parameters of :func:`imusim.estimators.mekf.mekf`, by name (the same defaults).

    Yields
    ------
    AttitudeEstimate
        ``q_world_sensor`` (rows, 4), heading free; ``info['gyro_bias_rad_s']`` (rows, 3) the
        smoothed bias; ``info['P_diag']`` (rows, 6) the smoothed error-state variances [rad^2,
        rad^2/s^2]; ``diagnostics``: the smoothed attitude covariance (rows, 3, 3), the forward
        innovations (rows, 3) and their S (rows, 3, 3).
    """
    t, acc, gyro, start = prepare_inputs(t_s, acc_m_s2, gyro_rad_s, mekf_params["q0"])
    args = _filter_args_of(mekf_params)
    state = mekf_initial_state(start, args[3], args[4])
    two_sided = bool(acc_guard_two_sided)
    result = smoothed(t, acc, gyro, *NO_MAG, MekfParams(*args[:3], *args[5:]), state, two_sided)
    yield from _blocks(t, *result, block_rows, heading_meaningful=False)


@estimator(
    "mekf_rts_marg",
    "Offline (acausal) MEKF smoother with the magnetometer: forward mekf_marg (heading-only "
    "update, disturbance rejection) + Rauch-Tung-Striebel backward pass on the error state",
    params=SMOOTHER_MARG_PARAMS,
    acausal=True,
    **MARG_FORM,
)
def mekf_rts_marg(
    t_s,
    acc_m_s2,
    gyro_rad_s,
    *,
    mag_uT,
    acc_guard_two_sided,
    block_rows,
    **mekf_marg_params,
):
    """Smoothed attitude (heading from magnetic north) and gyro bias of the whole record, yielded
    in consecutive blocks of at most ``block_rows`` rows (None: one) after the whole-record pass.

    Parameters
    ----------
    t_s : (N,) [s]; acc_m_s2 : (N, 3) [m/s^2]; gyro_rad_s : (N, 3) [rad/s]
    mag_uT : (N, 3) [uT], sensor frame; required (zero rows: no sample)
    acc_guard_two_sided : bool, as :func:`mekf_rts`'s
    **mekf_marg_params
        The parameters of :func:`imusim.estimators.mekf.mekf_marg`, by name (the same defaults).

    Yields
    ------
    AttitudeEstimate
        As :func:`mekf_rts`'s, ``heading_meaningful`` True.
    """
    p = mekf_marg_params
    t, acc, gyro, mag, gyr_lp_norm, params, state = marg_setup(
        t_s,
        acc_m_s2,
        gyro_rad_s,
        mag_uT,
        _filter_args_of(p),
        p["q0"],
        p["mag_var"],
        p["mag_rejection"],
        p["gyro_filter_tau_s"],
        tuple(p[d.name] for d in DETECTOR_PARAMS),
    )
    result = smoothed(t, acc, gyro, mag, gyr_lp_norm(gyro), params, state, bool(acc_guard_two_sided))
    yield from _blocks(t, *result, block_rows, heading_meaningful=True)


__all__ = ["mekf_rts", "mekf_rts_marg", "smoothed", "AttitudeEstimate"]
