"""The Razor IMU's count scales: how the SDU firmware's integer counts map to SI units.

The course's conversions (docs/conventions.md, "The Razor format"): the ADXL345 at full resolution
gives 4 mg per count, with g taken as 9.82 m/s^2; the ITG-3200 gives 14.375 counts per deg/s. They are
properties of the sensor's output, so the error model quantises with them and the Razor reader converts
with them.
"""

import math

import numpy as np

from imusim.core.errors import UserError

ACC_M_S2_PER_COUNT = 4.0 / 1000.0 * 9.82
GYRO_RAD_S_PER_COUNT = math.pi / 180.0 / 14.375

# |count| below this casts to int64 exactly (2^63 itself does not)
_INT64_SPAN = 2.0**63


def rounded_counts(value: np.ndarray, counts_per_unit, *, what: str, unit: str, path=None) -> np.ndarray:
    """(n, 3) ``rint(value * counts_per_unit)`` as floats, checked castable to int64.

    Parameters
    ----------
    value : (n, 3) float
        Sensed values [``unit``] before the ADC.
    counts_per_unit : (3,) float or float
    what, unit : str
        The sensor and unit, named in the error (``"gyroscope"``, ``"rad/s"``).
    path : optional
        The profile file, named in the error.

    Raises
    ------
    UserError
        A value that is not a number, or whose count no integer holds (|count| >= 2^63): an
        absurd profile (gain, bias or noise). Checked before any cast, so numpy never warns.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        counts_f = np.rint(value * counts_per_unit)
    ok = np.abs(counts_f) < _INT64_SPAN  # False for NaN and infinities
    if not ok.all():
        row, axis = (int(i) for i in np.argwhere(~ok)[0])
        v = float(value[row, axis])
        raise UserError(
            f"the {what} produced {v:.6g} {unit} on axis {'xyz'[axis]}, "
            f"{float(counts_f[row, axis]):.6g} counts: no integer count holds it; "
            f"check the profile's {what} gains, biases and noise (nothing was "
            "written)",
            path=path,
        )
    return counts_f
