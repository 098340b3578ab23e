"""Analysis, one sub-package per role: ``scoring`` (run an estimator and score it), ``studies``
(Monte Carlo, sweeps, the Kalman theory, vibration, twins), ``calibration`` (profile fitting),
``signals`` (Allan deviation, spectra, stream and timestamp statistics)."""
