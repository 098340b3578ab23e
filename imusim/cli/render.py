"""``imu-testbench render SCENARIO_OR_DATASET --out run.mp4``: an offscreen video of a run."""

from __future__ import annotations

NAME = "render"
HELP = "render a run offscreen with MuJoCo: a video, or one frame as PNG (--frame T)"
DESCRIPTION = (
    "Re-simulate SCENARIO (a name or .toml) or the scenario of a dataset (its NAME.txt or "
    "NAME.json; the physics is deterministic) and draw it offscreen with MuJoCo, the camera "
    "following the quadrotor. Writes a video (.mp4, needs the 'video' extra: imageio and "
    "imageio-ffmpeg) or, with --frame T, one PNG of the instant T. Uses MUJOCO_GL=egl, then "
    "osmesa (or the MUJOCO_GL you set)."
)


def add_arguments(p):
    p.add_argument(
        "source",
        metavar="SCENARIO_OR_DATASET",
        help="scenario name or .toml, or a dataset's NAME.txt / NAME.json",
    )
    p.add_argument(
        "-o",
        "--out",
        required=True,
        metavar="FILE",
        help="output .mp4 (or .mkv/.mov/.avi); .png with --frame",
    )
    p.add_argument("--fps", type=float, default=30.0, help="video frames per second (default 30)")
    p.add_argument("--width", type=int, default=640, help="image width [px], even (default 640)")
    p.add_argument("--height", type=int, default=480, help="image height [px], even (default 480)")
    p.add_argument(
        "--frame",
        type=float,
        default=None,
        metavar="T",
        help="write only the frame at simulated time T [s] as a PNG",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds (default: the scenario's or dataset's)",
    )
    p.add_argument(
        "--distance",
        type=float,
        default=None,
        metavar="M",
        help="camera distance [m] (default 1.3 flight, 1.6 stand)",
    )
    p.add_argument(
        "--azimuth",
        type=float,
        default=60.0,
        metavar="DEG",
        help="camera azimuth [deg] (MuJoCo's: 90 looks along +y, north; default 60)",
    )
    p.add_argument(
        "--elevation",
        type=float,
        default=-15.0,
        metavar="DEG",
        help="camera elevation [deg] (negative looks down; default -15)",
    )


def run(args) -> int:
    from imusim.viz.render import RenderRequest, render

    req = RenderRequest(
        source=args.source,
        out=args.out,
        fps=args.fps,
        width=args.width,
        height=args.height,
        frame_t_s=args.frame,
        distance_m=args.distance,
        azimuth_deg=args.azimuth,
        elevation_deg=args.elevation,
        duration_s=args.duration,
    )
    res = render(req)
    t0, t1 = res["t_s"]
    if args.frame is not None:
        what = f"frame at t = {t0:.3f} s"
    else:
        what = f"{res['frames']} frames, t = {t0:.2f}..{t1:.2f} s at {args.fps:g} fps"
    print(
        f"{res['scenario']}: {what} ({args.width}x{args.height}, MUJOCO_GL={res['backend']}) -> {res['out']}"
    )
    return 0
