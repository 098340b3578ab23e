"""``imu-testbench generate SCENARIO``: simulate a scenario and write a synthetic Razor dataset."""

from __future__ import annotations

import math
import sys

from imusim.cli._options import add_executor_arguments, executor_from_args
from imusim.core import budget
from imusim.core.errors import UsageError

NAME = "generate"
HELP = (
    "simulate a scenario and write NAME.txt (Razor; or NAME.imu.csv, --format csv), "
    "NAME.truth.csv and NAME.json"
)
DESCRIPTION = (
    "Simulate SCENARIO (a name from 'imu-testbench scenarios' or a .toml file) in MuJoCo, pass "
    "the exact IMU signals through a sensor profile and write DIR/SCENARIO.txt (Razor $SFIMU "
    "lines), DIR/SCENARIO.truth.csv (time, attitude quaternion, yaw/pitch/roll in degrees, true "
    "gyro and specific force, biases applied) and DIR/SCENARIO.json (scenario, profile, seed, "
    "versions, sample count, format, sha256 of each file) with its own sha256 in "
    "DIR/SCENARIO.json.sha256. --format csv writes DIR/SCENARIO.imu.csv instead of the Razor "
    "text: the error model's float values in SI units (a header declaring them), unrounded where "
    "the profile says quantize = false, every value a decimal that reads back bit-exact; every "
    "command that reads recordings reads it. "
    "A second run writing the same dataset at the same time is refused (a lock in DIR). A "
    'scenario with kind = "replay" runs your own MJCF model instead: [model] names the file, '
    "the body carrying the IMU and its pose, [replay] the recorded (CSV) or scripted control "
    "sequence of its actuators (docs/any_model.md). A flight records its flight health "
    "(controller saturation, tracking error) in the metadata and warns when it is beyond the "
    'scenario\'s limits (data/scenarios/README.md, "Flight health"); --strict makes that an '
    "error."
)


def add_arguments(p):
    p.add_argument(
        "scenario",
        help='scenario name or path of a scenario .toml (kind = "replay": '
        "a user's MJCF model, docs/any_model.md)",
    )
    p.add_argument(
        "--profile", default="ideal", help="sensor profile: ideal, razor or a profile .toml (default: ideal)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the sensor errors (default: 0)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated seconds (default: the scenario's duration)",
    )
    p.add_argument("-o", "--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.add_argument("--force", action="store_true", help="overwrite an existing dataset")
    p.add_argument(
        "--format",
        choices=("razor", "csv"),
        default="razor",
        dest="fmt",
        help="samples file: razor = NAME.txt, $SFIMU integer counts (default); csv = "
        "NAME.imu.csv, float values in SI units, unrounded with quantize = false",
    )
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="Monte Carlo: N datasets SCENARIO_run000... with seeds drawn from --seed",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="a flight beyond its health limits (saturated controller, large "
        "tracking error) is an error: exit 1, nothing written",
    )
    add_executor_arguments(p)


def run(args) -> int:
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.runs is not None:
        return _run_many(args)
    from tqdm import tqdm

    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    if args.duration is not None:
        _warn_past_the_end(load_scenario(args.scenario), args.duration)
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        scenario = scenario.with_duration(args.duration)
    with tqdm(
        total=scenario.n_steps,
        unit="step",
        unit_scale=True,
        disable=not sys.stderr.isatty(),
        desc=scenario.name,
        leave=False,
    ) as bar:
        meta = generate(
            scenario,
            args.profile,
            seed=args.seed,
            out_dir=args.out,
            force=args.force,
            progress=bar.update,
            strict=args.strict,
            format=args.fmt,
        )
    _warn_flight_health([meta])
    files = ", ".join(meta["files"])
    print(
        f"{scenario.name}: {meta['samples']} samples ({scenario.duration_s:g} s, profile "
        f"{meta['profile']}, seed {meta['seed']}) -> {args.out}/ ({files}, {scenario.name}.json)"
    )
    return 0


def _run_many(args) -> int:
    """``--runs N``: the process pool's forkserver starts first, so that its imports run beside
    this process's own (the scenario, the pipeline: about a second each), not after them."""
    if args.runs < 1:  # before the pool starts
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    budget.check_runs(args.runs)
    with executor_from_args(args) as executor:
        executor.start()
        from imusim.analysis.studies.montecarlo import generate_runs
        from imusim.formats.dataset import Twin
        from imusim.sim.scenario import load_scenario

        if args.duration is not None:
            _warn_past_the_end(load_scenario(args.scenario), args.duration)
        metas = generate_runs(
            Twin(args.scenario, args.profile, args.duration, args.fmt),
            args.seed,
            args.runs,
            args.out,
            force=args.force,
            executor=executor,
            strict=args.strict,
        )
    _warn_flight_health(metas)
    print(f"{len(metas)} datasets -> {args.out}/")
    return 0


def _warn_past_the_end(scenario, duration_s: float) -> None:
    from imusim.pipeline.generate import past_the_end_note

    note = past_the_end_note(scenario, duration_s)
    if note is not None:
        print(f"imu-testbench generate: warning: {note}", file=sys.stderr)


def _warn_flight_health(metas: list[dict]) -> None:
    from imusim.pipeline.generate import flight_health_notes

    for note in flight_health_notes(metas):
        print(f"imu-testbench generate: warning: {note}", file=sys.stderr)
