"""``imu-testbench verify DIR``: check generated datasets against their recorded sha256s, and
their metadata against ``NAME.json.sha256`` (docs/robustness_outputs.md)."""

from __future__ import annotations

from imusim.core.errors import UserError

NAME = "verify"
HELP = (
    "check every dataset in a folder: the sha256s in its metadata, that the metadata lists "
    "the dataset's files and is unchanged (NAME.json.sha256)"
)


def add_arguments(p):
    p.add_argument("dir", help="folder written by 'generate'")


def run(args) -> int:
    from imusim.formats.dataset import verify_dir  # here: every command's parser imports this

    problems = verify_dir(args.dir)
    if problems:
        for fname, what in problems:
            print(f"{args.dir}/{fname}: {what}")
        raise UserError(f"{len(problems)} problem(s) found", path=args.dir)
    print(f"{args.dir}: all datasets verified")
    return 0
