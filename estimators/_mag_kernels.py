"""The magnetic disturbance detector of :mod:`imusim.estimators.vqf` (vqf9d) (its docstring, steps 3-5,
has the rules) as a step function on a small state array, inlined into the compiled 9-axis loops,
so that vqf9d and mekf_marg detect disturbances the same way."""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

# detector state, a (DETECTOR_STATE_SIZE,) float64 array carried inside each filter's state:
# index -> meaning
_S00, _S01, _S10, _S11 = 0, 1, 2, 3  # low-pass states of the norm (S0*) and the dip (S1*)
_FIRST, _REF_NORM, _REF_DIP, _CAND_NORM, _CAND_DIP, _CAND_T, _UNDIST_T, _DISTURBED, _REJECT_T = range(4, 13)
DETECTOR_STATE_SIZE = 13


class DetectorParams(NamedTuple):
    """The settings of :func:`detector_step` at one sampling time (units as in
    :data:`imusim.estimators.vqf9d.MAG_PARAMS`, angles in rad)."""

    b0: float  # (norm, dip) Butterworth low-pass numerator b0, b1, b2 and denominator 1, a1, a2
    b1: float
    b2: float
    a1: float
    a2: float
    k_ref: float  # per-sample gain with which the reference follows the field
    norm_th: float  # [1]
    dip_th_rad: float
    min_undisturbed_t_s: float
    new_t_s: float
    new_first_t_s: float
    new_min_gyr_rad_s: float
    max_reject_t_s: float
    reject_factor: float


NO_DETECTOR = DetectorParams(*([0.0] * len(DetectorParams._fields)))  # (a filter without a field)


def detector_params(b_nd, a_nd, *settings) -> DetectorParams:
    """:class:`DetectorParams` from the (norm, dip) Butterworth low-pass ``b_nd``, ``a_nd`` (3,)
    each (a_nd[0] = 1) and the ``settings`` after it, in its order (``k_ref`` to
    ``reject_factor``)."""
    return DetectorParams(b_nd[0], b_nd[1], b_nd[2], a_nd[1], a_nd[2], *settings)


@nb.njit(cache=True)
def detector_init():
    """Fresh detector state: no reference, no candidate, disturbed."""
    st = np.zeros(DETECTOR_STATE_SIZE)
    st[_FIRST] = 1.0
    st[_CAND_NORM] = -1.0
    st[_DISTURBED] = 1.0
    return st


@nb.njit(cache=True, inline="always")
def detector_step(st, p, ex, ey, ez, gyr_lp_norm, dt):
    """One magnetometer sample (field in the earth frame ex, ey, ez; gyr_lp_norm [rad/s], dt [s])
    with the settings ``p`` (:class:`DetectorParams`): updates ``st`` and returns
    the heading gain scale, 1 (use the field), 0 (rejected) or 1 / reject_factor (disturbed for
    longer than the longest rejection), and whether the field is disturbed."""
    nrm = np.sqrt(ex * ex + ey * ey + ez * ez)
    dip = -np.arcsin(ez / nrm)
    b0, b1, b2, a1, a2 = p.b0, p.b1, p.b2, p.a1, p.a2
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
    k_ref, norm_th, dip_th = p.k_ref, p.norm_th, p.dip_th_rad
    # detection: the field agrees with the accepted reference in norm and dip
    if abs(yn - st[_REF_NORM]) < norm_th * st[_REF_NORM] and abs(yd - st[_REF_DIP]) < dip_th:
        st[_UNDIST_T] += dt
        if st[_UNDIST_T] >= p.min_undisturbed_t_s:
            st[_DISTURBED] = 0.0
            st[_REF_NORM] += k_ref * (yn - st[_REF_NORM])
            st[_REF_DIP] += k_ref * (yd - st[_REF_DIP])
    else:
        st[_UNDIST_T] = 0.0
        st[_DISTURBED] = 1.0
    # acceptance of a new field: a candidate that stays consistent while the sensor turns (so that
    # it is fixed in the earth, not carried along with the sensor)
    if abs(yn - st[_CAND_NORM]) < norm_th * st[_CAND_NORM] and abs(yd - st[_CAND_DIP]) < dip_th:
        if gyr_lp_norm >= p.new_min_gyr_rad_s:
            st[_CAND_T] += dt
        st[_CAND_NORM] += k_ref * (yn - st[_CAND_NORM])
        st[_CAND_DIP] += k_ref * (yd - st[_CAND_DIP])
        if st[_DISTURBED] != 0.0 and (
            st[_CAND_T] >= p.new_t_s or (st[_REF_NORM] == 0.0 and st[_CAND_T] >= p.new_first_t_s)
        ):
            st[_REF_NORM] = st[_CAND_NORM]
            st[_REF_DIP] = st[_CAND_DIP]
            st[_DISTURBED] = 0.0
            st[_UNDIST_T] = p.min_undisturbed_t_s
    else:
        st[_CAND_T] = 0.0
        st[_CAND_NORM] = yn
        st[_CAND_DIP] = yd
    # rejection: none for at most the longest rejection time, then a reduced gain
    scale = 1.0
    if st[_DISTURBED] != 0.0:
        if st[_REJECT_T] <= p.max_reject_t_s:
            st[_REJECT_T] += dt
            scale = 0.0
        else:
            scale = 1.0 / p.reject_factor
    else:
        st[_REJECT_T] = max(st[_REJECT_T] - p.reject_factor * dt, 0.0)
    return scale, st[_DISTURBED] != 0.0


@nb.njit(cache=True, inline="always")
def has_reference(st):
    """True once a reference field has been accepted."""
    return st[_REF_NORM] != 0.0
