"""Helpers shared by the command-line tests (not a test module): run ``imu-testbench`` in-process,
and write the white-noise-only razor profile."""

from __future__ import annotations

import io
from contextlib import redirect_stdout
from pathlib import Path


def cli(*argv) -> tuple[int, str]:
    """``imu-testbench ARGV...`` in this process: (exit code, standard output)."""
    from imusim.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main([str(a) for a in argv])
    return rc, buf.getvalue()


def write_white_profile(path: Path) -> Path:
    """The razor profile with every effect off except white noise (and integer counts)."""
    from imusim.sensor.profile import load_profile, profile_to_toml

    path.write_text(profile_to_toml(load_profile("razor").white_noise_only()))
    return path
