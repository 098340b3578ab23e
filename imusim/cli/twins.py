"""``imu-testbench twins --profile P --out DIR``: the twin scenarios of the four real recordings.

The shipped ``data/scenarios/razor_*_twin.toml`` are this command's output for the razor profile
(``--profile razor --out data/scenarios --force``); for a profile of your own it writes
``DIR/NAME_static_twin.toml`` ... which ``generate`` runs. What a twin is:
:func:`imusim.lab.analyses.twin_scenario_toml`.
"""

from __future__ import annotations

NAME = "twins"
HELP = "write the twin scenarios of the four real recordings for a sensor profile"
DESCRIPTION = (
    "Write the stand scenarios that are the twins of the static, pitch55, roll65 and yaw90 "
    "recordings for a sensor profile: the nominal scenarios' plateau angles (what the recording's "
    "accelerometer showed) mapped to the true angles at which the profile's accelerometer (scale "
    "errors, biases) shows them. The shipped razor twins are its output for --profile razor."
)


def add_arguments(p):
    p.add_argument("--profile", default="razor", help="sensor profile: name or .toml (default razor)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="folder for the four .toml files")
    p.add_argument("--force", action="store_true", help="overwrite existing twin scenarios")


def run(args) -> int:
    from imusim.lab.analyses import write_twin_scenarios
    from imusim.sensor.profile import load_profile

    profile = load_profile(args.profile)
    for path in write_twin_scenarios(profile, args.out, force=args.force):
        print(f"wrote {path}")
    return 0
