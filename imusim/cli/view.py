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
    import time

    import mujoco
    import mujoco.viewer

    from imusim.viz.render import airframe_qpos, frame_times, render_model, resolve_source

    scenario = resolve_source(args.source, args.duration)
    times = frame_times(scenario.duration_s, args.fps)
    print(f"{scenario.name}: simulating {scenario.duration_s:g} s ...", flush=True)
    qpos, _ = airframe_qpos(scenario, times)
    model = render_model(scenario.kind, 640, 480)
    data = mujoco.MjData(model)
    body = model.body("quad").id
    with mujoco.viewer.launch_passive(model, data) as viewer:
        viewer.cam.distance = 1.6 if scenario.kind == "stand" else 1.3
        viewer.cam.azimuth, viewer.cam.elevation = 60.0, -15.0
        while viewer.is_running():
            start = time.perf_counter()
            for t, q in zip(times, qpos):
                if not viewer.is_running():
                    break
                data.qpos[:] = q
                data.time = t
                mujoco.mj_kinematics(model, data)
                with viewer.lock():
                    viewer.cam.lookat[:] = data.xpos[body]
                viewer.sync()
                delay = start + t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
    return 0
