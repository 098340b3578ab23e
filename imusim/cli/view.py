"""``imu-testbench view SCENARIO``: watch a run in MuJoCo's interactive viewer (needs a screen)."""

from __future__ import annotations

import os

from imusim.core.errors import UsageError, UserError

NAME = "view"
HELP = "replay a scenario in MuJoCo's interactive viewer (needs a screen)"
DESCRIPTION = (
    "Re-simulate SCENARIO (a name, a .toml, or a dataset's NAME.txt / NAME.json) and replay it "
    "in real time in MuJoCo's interactive viewer, looping until the window is closed. Needs a "
    "screen (DISPLAY or WAYLAND_DISPLAY); on a machine without one use 'imu-testbench render'."
)


def add_arguments(p):
    p.add_argument(
        "source", metavar="SCENARIO", help="scenario name or .toml, or a dataset's NAME.txt / NAME.json"
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds (default: the scenario's)",
    )
    p.add_argument(
        "--fps", type=float, default=60.0, help="replay frames per second of simulated time (default 60)"
    )


def has_screen() -> bool:
    """True where a window can be opened (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args) -> int:
    if not has_screen():
        raise UserError(
            "no screen: DISPLAY and WAYLAND_DISPLAY are not set, so MuJoCo's viewer "
            "cannot open a window; use 'imu-testbench render SCENARIO --out run.mp4' "
            "(or --frame T --out frame.png) instead"
        )
    if not (0 < args.fps <= 240):
        raise UsageError(f"--fps must be in (0, 240], got {args.fps}")
    from imusim.viz.render import replay_in_viewer, resolve_source

    scenario = resolve_source(args.source, args.duration)
    print(f"{scenario.name}: simulating {scenario.duration_s:g} s ...", flush=True)
    replay_in_viewer(scenario, args.fps)
    return 0
