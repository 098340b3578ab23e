"""``imu-testbench scenarios``: list the shipped scenarios (or check a scenario file)."""

from __future__ import annotations

NAME = "scenarios"
HELP = "list the scenarios 'generate' can run, or check a scenario .toml"
DESCRIPTION = (
    "Without FILE: list the shipped scenarios. With FILE: read and check it (keys, types, "
    "limits such as move accelerations and tilt references) and print 'ok' if it is valid. "
    "Nothing is simulated, so 'ok' does not mean the quadrotor can fly the plan as written: "
    "'generate' checks that (flight health: controller saturation and tracking error, warned "
    "about or, with --strict, an error; data/scenarios/README.md)."
)


def add_arguments(p):
    p.add_argument("file", nargs="?", help="a scenario .toml to check (default: list the shipped ones)")


def run(args) -> int:
    from imusim.sim.scenario import list_scenarios, load_scenario

    paths = [args.file] if args.file else [p.stem for p in list_scenarios()]
    rows = [load_scenario(p) for p in paths]
    width = max((len(s.name) for s in rows), default=4)
    for s in rows:
        print(f"{s.name:<{width}}  {s.kind:<6}  {s.duration_s:6.1f} s  {s.description}")
    if args.file:
        print(f"{args.file}: ok (valid; flight health is checked by generate)")
    return 0
