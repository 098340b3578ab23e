"""Parameter declarations shared by several estimators (same name, unit and meaning everywhere)."""

from .registry import Param

GYRO_VAR = Param(
    "gyro_var",
    1e-4,
    "rad^2/s",
    "gyro white-noise density squared: angle variance growth per second; Q = gyro_var*dt",
)
BIAS_VAR = Param("bias_var", 1e-8, "rad^2/s^3", "gyro bias random-walk density squared")
ACC_VAR_ANGLE = Param("acc_var", 1e-2, "rad^2", "variance of the accelerometer angle; R")
Q0 = Param("q0", None, "-", "initial quaternion [w x y z] sensor-to-world; None: acc tilt, yaw 0")
B0 = Param("b0", None, "rad/s", "initial gyro bias, 3 numbers; None: zero")
Q0_MARG = Param(
    "q0",
    None,
    "-",
    "initial quaternion [w x y z] sensor-to-world; None: acc tilt, heading "
    "from the first magnetometer sample",
)
