"""Compiled loop (numba, cached) of the 9-axis gradient filter, Madgwick MARG (Mahony's MARG form
shares the 6-axis loop, :func:`imusim.estimators._quat_kernels.mahony_loop`). Conventions as in
:mod:`imusim.estimators._quat_kernels` (quaternions [w x y z] sensor-to-world, world ENU: z up, north on
y); the math is in estimators/madgwick.py."""

from __future__ import annotations

import numba as nb
import numpy as np

from ._mag_kernels import _to_world
from ._quat_kernels import _gravity_in_sensor, _normalised_or, _qmul


_SQRT_HALF = np.sqrt(0.5)


@nb.njit(cache=True)
def madgwick_marg_state(q0):
    """(4,) state of :func:`madgwick_marg_loop` before the first sample, from the starting
    attitude ``q0`` (4,) [w x y z] (ENU): the quaternion in Madgwick's world."""
    c = _SQRT_HALF
    return np.array(_qmul(c, 0.0, 0.0, -c, q0[0], q0[1], q0[2], q0[3]))


@nb.njit(cache=True)
def madgwick_marg_loop(dt_s, acc, gyro, mag, beta, state):
    """(N, 4) quaternions (ENU) of a block from the state ``state`` (4,) (updated in place: the
    next block continues from it; :func:`madgwick_marg_state` before the first sample); see
    estimators/madgwick.py.

    The state is kept in Madgwick's world (north on x, west on y, z up): ``q_nwu = Rz(-90 deg) (x)
    q_enu``, and every output row turned back (the next block starts from the state, not from a
    row turned again: that would not give it bit for bit). His polynomial forms of f and J are used as written: forms
    that agree on unit quaternions differ in the radial part of J^T f, and since J^T f is
    normalised that part changes the step."""
    n = len(dt_s)
    out = np.empty((n, 4))
    c = _SQRT_HALF
    w, x, y, z = state[0], state[1], state[2], state[3]
    for k in range(n):
        dw, dx, dy, dz = _qmul(w, x, y, z, 0.0, gyro[k, 0], gyro[k, 1], gyro[k, 2])
        dw *= 0.5
        dx *= 0.5
        dy *= 0.5
        dz *= 0.5
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        an = np.sqrt(ax * ax + ay * ay + az * az)
        if an > 0.0:
            ax /= an
            ay /= an
            az /= an
            vx, vy, vz = _gravity_in_sensor(w, x, y, z)
            fx, fy, fz = vx - ax, vy - ay, vz - az
            # accelerometer part J_a^T f_a, J_a = d(R^T e_z)/dq
            g0 = -2.0 * y * fx + 2.0 * x * fy
            g1 = 2.0 * z * fx + 2.0 * w * fy - 4.0 * x * fz
            g2 = -2.0 * w * fx + 2.0 * z * fy - 4.0 * y * fz
            g3 = 2.0 * x * fx + 2.0 * y * fy
            mx, my, mz = mag[k, 0], mag[k, 1], mag[k, 2]
            mn = np.sqrt(mx * mx + my * my + mz * mz)
            if mn > 0.0:
                mx /= mn
                my /= mn
                mz /= mn
                # reference field b = [b_x, 0, b_z]: the measured one in the world, turned to north
                hx, hy, hz = _to_world(w, x, y, z, mx, my, mz)
                bx = np.sqrt(hx * hx + hy * hy)
                bz = hz
                ex = 2.0 * bx * (0.5 - y * y - z * z) + 2.0 * bz * (x * z - w * y) - mx
                ey = 2.0 * bx * (x * y - w * z) + 2.0 * bz * (w * x + y * z) - my
                ez = 2.0 * bx * (w * y + x * z) + 2.0 * bz * (0.5 - x * x - y * y) - mz
                # magnetometer part J_m^T f_m (Madgwick 2010, eq. 32)
                g0 += (-2.0 * bz * y) * ex + (-2.0 * bx * z + 2.0 * bz * x) * ey + (2.0 * bx * y) * ez
                g1 += (
                    (2.0 * bz * z) * ex
                    + (2.0 * bx * y + 2.0 * bz * w) * ey
                    + (2.0 * bx * z - 4.0 * bz * x) * ez
                )
                g2 += (
                    (-4.0 * bx * y - 2.0 * bz * w) * ex
                    + (2.0 * bx * x + 2.0 * bz * z) * ey
                    + (2.0 * bx * w - 4.0 * bz * y) * ez
                )
                g3 += (
                    (-4.0 * bx * z + 2.0 * bz * x) * ex
                    + (-2.0 * bx * w + 2.0 * bz * y) * ey
                    + (2.0 * bx * x) * ez
                )
            gn = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2 + g3 * g3)
            if gn > 0.0:
                dw -= beta * g0 / gn
                dx -= beta * g1 / gn
                dy -= beta * g2 / gn
                dz -= beta * g3 / gn
        dt = dt_s[k]
        w, x, y, z = _normalised_or(w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt, w, x, y, z)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = _qmul(c, 0.0, 0.0, c, w, x, y, z)
    state[0], state[1], state[2], state[3] = w, x, y, z
    return out
