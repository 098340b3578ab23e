"""Studies built on the scoring: Monte Carlo runs of a dataset's twin, parameter sweeps and the
Kalman filters' theory, the rotor-vibration study, a twin compared with its recording."""
