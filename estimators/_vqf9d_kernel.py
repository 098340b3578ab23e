"""Per-sample heading loop of :mod:`imusim.estimators.vqf` (vqf9d), compiled with numba (private; the math is in
that module's docstring). It runs after the 6-axis loop, on its output: the magnetometer never
feeds back into the inclination or the gyro bias."""

from __future__ import annotations

import numpy as np
from numba import njit

from ._mag_kernels import STATE_SIZE as DETECTOR_STATE_SIZE
from ._mag_kernels import _to_world, detector_init, detector_step
from ._quat_kernels import _qmul
from ._vqf6d_kernel import _euler_zxy, _wrap_pi

# The heading loop's whole state, (STATE_SIZE,) float64: the heading offset delta [rad], the gain
# floor of the initial averaging (0 once over), 1 while disturbed, then the detector's state.
_DELTA, _K_INIT, _DISTURBED, _DET = 0, 1, 2, 3
STATE_SIZE = _DET + DETECTOR_STATE_SIZE


@njit(cache=True)
def initial_state(rejection):
    """(STATE_SIZE,) state before the first sample: delta 0, the averaging to come, a fresh
    detector; disturbed when the rejection is on (no reference yet)."""
    st = np.zeros(STATE_SIZE)
    st[_K_INIT] = 1.0
    st[_DISTURBED] = 1.0 if rejection else 0.0
    st[_DET:] = detector_init()
    return st


@njit(cache=True, error_model="numpy")
def heading_kernel(q6, mag, gyr_lp_norm, dt, ts, k_mag, tau_mag, det_params, rejection, state):
    """Heading offset between the 6-axis and the earth frame, sample by sample, over a block from
    the state ``state`` (updated in place: the next block continues from it).

    Parameters
    ----------
    q6 : (N, 4)          6-axis attitude [w x y z] (heading free)
    mag : (N, 3)         magnetometer, sensor frame (any unit; zero rows are skipped)
    gyr_lp_norm : (N,)   norm of the low-passed raw gyro [rad/s] (new-field acceptance)
    dt : (N,)            time step of each sample [s]
    ts : float           nominal sampling time [s]
    k_mag : float        first-order gain per sample of the heading filter
    tau_mag : float      its time constant [s] (end of the initial averaging)
    det_params : (PARAM_SIZE,)  disturbance detector parameters (:mod:`imusim.estimators._mag_kernels`)
    rejection : bool     disturbance detection and rejection on
    state : (STATE_SIZE,)  :func:`initial_state` before the first sample; left as it is after
                         the block's last sample

    Returns
    -------
    quat : (N, 4) 9-axis attitude; delta : (N,) [rad]; disturbed : (N,) bool; ypr : (N, 3) [rad];
    n_gimbal : int
    """
    n = q6.shape[0]
    quat = np.empty((n, 4))
    delta_out = np.empty(n)
    dist_out = np.zeros(n, dtype=np.bool_)
    ypr = np.empty((n, 3))
    n_gimbal = 0
    st = state[_DET:]
    delta = state[_DELTA]
    k_init = state[_K_INIT]  # gain floor 1/N for the first tau_mag s: delta averages the first samples
    disturbed = state[_DISTURBED] != 0.0
    for k in range(n):
        w, x, y, z = q6[k, 0], q6[k, 1], q6[k, 2], q6[k, 3]
        mx, my, mz = mag[k, 0], mag[k, 1], mag[k, 2]
        if mx != 0.0 or my != 0.0 or mz != 0.0:
            ex, ey, ez = _to_world(w, x, y, z, mx, my, mz)  # field in the 6-axis earth frame
            gain = k_mag
            if rejection:
                scale, disturbed = detector_step(st, det_params, ex, ey, ez, gyr_lp_norm[k], dt[k])
                gain *= scale
            # disagreement: heading of the horizontal field (from north towards east) minus delta
            e = _wrap_pi(np.arctan2(ex, ey) - delta)
            if k_init != 0.0:
                if gain < k_init:
                    gain = k_init
                k_init = k_init / (k_init + 1.0)
                if k_init * tau_mag < ts:
                    k_init = 0.0
            delta = _wrap_pi(delta + gain * e)
        c, s = np.cos(0.5 * delta), np.sin(0.5 * delta)
        q0, q1, q2, q3 = _qmul(c, 0.0, 0.0, s, w, x, y, z)
        quat[k, 0] = q0
        quat[k, 1] = q1
        quat[k, 2] = q2
        quat[k, 3] = q3
        delta_out[k] = delta
        dist_out[k] = disturbed
        yaw, pitch, roll, lock = _euler_zxy(q0, q1, q2, q3)
        ypr[k, 0] = yaw
        ypr[k, 1] = pitch
        ypr[k, 2] = roll
        n_gimbal += lock
    state[_DELTA] = delta
    state[_K_INIT] = k_init
    state[_DISTURBED] = 1.0 if disturbed else 0.0
    return quat, delta_out, dist_out, ypr, n_gimbal
