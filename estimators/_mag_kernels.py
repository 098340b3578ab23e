"""Magnetometer helpers shared by the compiled 9-axis loops (numba, inlined): the sensor-to-world
rotation of a vector, and the magnetic disturbance detector of :mod:`imusim.estimators.vqf` (vqf9d) (its
docstring, steps 3-5, has the rules) as a step function on a small state array, so that vqf9d and
mekf_marg detect disturbances the same way."""

from __future__ import annotations

import numba as nb
import numpy as np

# detector state: index -> meaning
_S00, _S01, _S10, _S11 = 0, 1, 2, 3  # low-pass states of the norm (S0*) and the dip (S1*)
_FIRST, _REF_NORM, _REF_DIP, _CAND_NORM, _CAND_DIP, _CAND_T, _UNDIST_T, _DISTURBED, _REJECT_T = range(4, 13)
STATE_SIZE = 13
# detector parameters: index -> meaning
(
    P_B0,
    P_B1,
    P_B2,
    P_A1,
    P_A2,
    P_K_REF,
    P_NORM_TH,
    P_DIP_TH,
    P_MIN_UNDIST_T,
    P_NEW_T,
    P_NEW_FIRST_T,
    P_NEW_MIN_GYR,
    P_MAX_REJECT_T,
    P_REJECT_FACTOR,
) = range(14)
PARAM_SIZE = 14


@nb.njit(cache=True, inline="always")
def _to_world(w, x, y, z, vx, vy, vz):
    """R(q) v: a sensor-frame vector in the world frame (q unit)."""
    return (
        (1.0 - 2.0 * (y * y + z * z)) * vx + 2.0 * (x * y - w * z) * vy + 2.0 * (x * z + w * y) * vz,
        2.0 * (x * y + w * z) * vx + (1.0 - 2.0 * (x * x + z * z)) * vy + 2.0 * (y * z - w * x) * vz,
        2.0 * (x * z - w * y) * vx + 2.0 * (y * z + w * x) * vy + (1.0 - 2.0 * (x * x + y * y)) * vz,
    )


@nb.njit(cache=True, inline="always")
def _north_in_sensor(w, x, y, z):
    """R(q)^T e_y: the world's north axis in the sensor frame (q unit)."""
    return 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)


def detector_params(
    b_nd,
    a_nd,
    k_ref,
    norm_th,
    dip_th_rad,
    min_undisturbed_t_s,
    new_t_s,
    new_first_t_s,
    new_min_gyr_rad_s,
    max_reject_t_s,
    reject_factor,
) -> np.ndarray:
    """(PARAM_SIZE,) float64 parameter vector of :func:`detector_step` (b_nd, a_nd: the (norm, dip)
    Butterworth low-pass, a_nd[0] = 1)."""
    return np.array(
        [
            b_nd[0],
            b_nd[1],
            b_nd[2],
            a_nd[1],
            a_nd[2],
            k_ref,
            norm_th,
            dip_th_rad,
            min_undisturbed_t_s,
            new_t_s,
            new_first_t_s,
            new_min_gyr_rad_s,
            max_reject_t_s,
            reject_factor,
        ]
    )


@nb.njit(cache=True)
def detector_init():
    """Fresh detector state: no reference, no candidate, disturbed."""
    st = np.zeros(STATE_SIZE)
    st[_FIRST] = 1.0
    st[_CAND_NORM] = -1.0
    st[_DISTURBED] = 1.0
    return st


@nb.njit(cache=True, inline="always")
def detector_step(st, p, ex, ey, ez, gyr_lp_norm, dt):
    """One magnetometer sample (field in the earth frame ex, ey, ez): updates ``st`` and returns
    the heading gain scale, 1 (use the field), 0 (rejected) or 1 / reject_factor (disturbed for
    longer than the longest rejection), and whether the field is disturbed."""
    nrm = np.sqrt(ex * ex + ey * ey + ez * ez)
    dip = -np.arcsin(ez / nrm)
    b0, b1, b2, a1, a2 = p[P_B0], p[P_B1], p[P_B2], p[P_A1], p[P_A2]
    if st[_FIRST] != 0.0:  # filters in steady state on the first sample
        st[_S00], st[_S01] = (1.0 - b0) * nrm, (b2 - a2) * nrm
        st[_S10], st[_S11] = (1.0 - b0) * dip, (b2 - a2) * dip
        st[_FIRST] = 0.0
    yn = b0 * nrm + st[_S00]
    st[_S00] = b1 * nrm - a1 * yn + st[_S01]
    st[_S01] = b2 * nrm - a2 * yn
    yd = b0 * dip + st[_S10]
    st[_S10] = b1 * dip - a1 * yd + st[_S11]
    st[_S11] = b2 * dip - a2 * yd
    k_ref, norm_th, dip_th = p[P_K_REF], p[P_NORM_TH], p[P_DIP_TH]
    # detection: the field agrees with the accepted reference in norm and dip
    if abs(yn - st[_REF_NORM]) < norm_th * st[_REF_NORM] and abs(yd - st[_REF_DIP]) < dip_th:
        st[_UNDIST_T] += dt
        if st[_UNDIST_T] >= p[P_MIN_UNDIST_T]:
            st[_DISTURBED] = 0.0
            st[_REF_NORM] += k_ref * (yn - st[_REF_NORM])
            st[_REF_DIP] += k_ref * (yd - st[_REF_DIP])
    else:
        st[_UNDIST_T] = 0.0
        st[_DISTURBED] = 1.0
    # acceptance of a new field: a candidate that stays consistent while the sensor turns (so that
    # it is fixed in the earth, not carried along with the sensor)
    if abs(yn - st[_CAND_NORM]) < norm_th * st[_CAND_NORM] and abs(yd - st[_CAND_DIP]) < dip_th:
        if gyr_lp_norm >= p[P_NEW_MIN_GYR]:
            st[_CAND_T] += dt
        st[_CAND_NORM] += k_ref * (yn - st[_CAND_NORM])
        st[_CAND_DIP] += k_ref * (yd - st[_CAND_DIP])
        if st[_DISTURBED] != 0.0 and (
            st[_CAND_T] >= p[P_NEW_T] or (st[_REF_NORM] == 0.0 and st[_CAND_T] >= p[P_NEW_FIRST_T])
        ):
            st[_REF_NORM] = st[_CAND_NORM]
            st[_REF_DIP] = st[_CAND_DIP]
            st[_DISTURBED] = 0.0
            st[_UNDIST_T] = p[P_MIN_UNDIST_T]
    else:
        st[_CAND_T] = 0.0
        st[_CAND_NORM] = yn
        st[_CAND_DIP] = yd
    # rejection: none for at most the longest rejection time, then a reduced gain
    scale = 1.0
    if st[_DISTURBED] != 0.0:
        if st[_REJECT_T] <= p[P_MAX_REJECT_T]:
            st[_REJECT_T] += dt
            scale = 0.0
        else:
            scale = 1.0 / p[P_REJECT_FACTOR]
    else:
        st[_REJECT_T] = max(st[_REJECT_T] - p[P_REJECT_FACTOR] * dt, 0.0)
    return scale, st[_DISTURBED] != 0.0


@nb.njit(cache=True, inline="always")
def has_reference(st):
    """True once a reference field has been accepted."""
    return st[_REF_NORM] != 0.0
