"""Exports for other tools: EuRoC/ASL folders and ROS 2 bags."""

# The choices of the export options, here rather than in the writers' modules: the command line
# builds its parser from them, and importing a writer (numpy, scipy, numba) costs a start-up.
CLOCKS = ("host", "sample")  # EuRoC timestamps: the Razor file's host times, or the sample times
STORAGES = ("sqlite3", "mcap")  # ROS 2 bag storage plugins
