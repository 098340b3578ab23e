"""imu-testbench: a physics-simulated IMU testbench.

Not to be confused with the unrelated PyPI package ``imusim`` (an older IMU simulator) that installs a
top-level module of the same name; do not install both into one environment.
"""

__version__ = "0.1.0"
