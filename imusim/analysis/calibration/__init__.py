"""Fitting a sensor profile to real recordings: the Razor's noise, biases, scale and host delay
(fit_profile), the magnetometer's hard- and soft-iron calibration (mag_calibration)."""
