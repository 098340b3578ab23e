"""``imu-testbench plot-truth DATASET_OR_SCENARIO [--out PNG]``: a PNG of a true attitude."""

from __future__ import annotations

from pathlib import Path

from imusim.core.errors import UsageError

NAME = "plot-truth"
HELP = "plot the true attitude of a dataset or a scenario (Euler angles and quaternion) as a PNG"
DESCRIPTION = (
    "Draw the ground-truth attitude against time: yaw, pitch, roll [deg] (intrinsic Z-X-Y) and the "
    "quaternion [w x y z]. SOURCE is a dataset (its NAME.txt, NAME.json or NAME.truth.csv: the "
    "truth file is read) or a scenario (a shipped name or a .toml: simulated noise-free, nothing "
    "written but the PNG)."
)


def add_arguments(p):
    p.add_argument(
        "source",
        metavar="DATASET_OR_SCENARIO",
        help="a dataset's NAME.txt / NAME.json / NAME.truth.csv, or a scenario name or .toml",
    )
    p.add_argument(
        "-o", "--out", default=None, metavar="PNG", help="PNG to write (default: ./<name>_truth.png)"
    )
    p.add_argument(
        "--window",
        type=float,
        nargs=2,
        default=None,
        metavar=("T0", "T1"),
        help="show only this time window [s] (e.g. a flip)",
    )
    p.add_argument("--force", action="store_true", help="overwrite the PNG")


def run(args) -> int:
    from imusim.core.atomic import write_bytes_atomic
    from imusim.formats.dataset import DATASET_SUFFIXES, dataset_name
    from imusim.viz.truth import truth_for_source, truth_png

    if args.window is not None and not args.window[0] < args.window[1]:
        raise UsageError(f"--window needs T0 < T1, got {args.window[0]:g} {args.window[1]:g}")
    src = Path(args.source)
    is_dataset = src.name.endswith(DATASET_SUFFIXES)
    name = dataset_name(src) if is_dataset else src.name.removesuffix(".toml")
    out = Path(args.out) if args.out else Path(f"{name}_truth.png")
    if out.suffix.lower() != ".png":
        raise UsageError(f"--out must be a .png file, got {out}")
    truth, title = truth_for_source(args.source)
    write_bytes_atomic(out, truth_png(truth, title, t_range_s=args.window), force=args.force)
    print(f"wrote {out} ({len(truth)} truth rows)")
    return 0
