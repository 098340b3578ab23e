"""Sub-commands of ``imu-testbench``: one module each (see :mod:`imusim.cli`)."""
