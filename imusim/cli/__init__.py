"""The ``imu-testbench`` command line.

Each sub-command lives in its own module of this package and defines ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; modules are discovered, so adding a
command touches no other file. Exit codes: 0 success, 1 data or settings error
(:class:`~imusim.core.errors.UserError`, and operating-system errors such as a permission problem or
a full disk, reported with the file), 2 usage error (argparse, :class:`~imusim.core.errors.UsageError`).
Errors go to stderr as one line, never as a traceback; ``--debug`` shows the traceback. An
unexpected exception (a bug) is reported as an internal error, exit code 1; an estimator's
exception is the estimator's (:mod:`imusim.analysis.scoring.evaluate`), and ``sys.exit(0)`` inside
a command, which only user code can call, is an error, exit code 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import types
import warnings

from imusim import __version__
from imusim.core.errors import UserError, from_os_error


def _broken_command(name: str, exc: BaseException) -> types.ModuleType:
    """Stand-in for a command module that fails to import: the other commands keep working, and
    running this one reports the import error (with --debug, its traceback)."""
    mod = types.ModuleType(f"imusim.cli.{name}")
    mod.NAME = name
    mod.HELP = f"(unavailable: {type(exc).__name__} while loading imusim.cli.{name})"

    def add_arguments(p):
        p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    def run(args):
        raise exc

    mod.add_arguments, mod.run = add_arguments, run
    return mod


def _command_modules():
    mods = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        try:
            mod = importlib.import_module(f"imusim.cli.{info.name}")
        except Exception as exc:  # noqa: BLE001 - one broken command must not break the others
            mods.append(_broken_command(info.name, exc))
            continue
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            mods.append(mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="imu-testbench",
        description="Physics-simulated IMU testbench: simulate, write Razor streams, estimate, score.",
    )
    parser.add_argument("--version", action="version", version=f"imu-testbench {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    parser._command_parsers = {}
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        parser._command_parsers[mod.NAME] = p
        p.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _error(command: str, message: str) -> None:
    print(f"imu-testbench {command}: error: {message}", file=sys.stderr)


def _warning_line(command: str):
    """The library's warnings (a gap in time, ...) as one line on stderr, without a source line."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"imu-testbench {command}: warning: {message}", file=sys.stderr)

    return show


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # report an unknown option with the command's own usage, not the top level's
        sub = parser._command_parsers.get(getattr(args, "command", None), parser)
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", UserWarning)
            warnings.showwarning = _warning_line(args.command)
            return int(args._run(args) or 0)
    except UserError as exc:
        if args.debug:
            raise
        _error(args.command, str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"imu-testbench {args.command}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:
        # nothing of imusim's exits inside a command, and an estimator's sys.exit is an error of
        # the runner's: this is other user code (a plugin's, ...), and exit 0 would pass for success
        if exc.code not in (None, 0) or args.debug:
            raise
        _error(args.command, f"sys.exit({exc.code!r}) was called before the command finished (by user code?)")
        return 1
    except BrokenPipeError:
        # stdout closed early (| head): not an error; keep Python from complaining at exit
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except OSError as exc:  # permission, full disk, ...: the file and the reason, no traceback
        if args.debug:
            raise
        _error(args.command, str(from_os_error(exc)))
        return 1
    except MemoryError:
        if args.debug:
            raise
        _error(args.command, "out of memory")
        return 1
    except Exception as exc:  # noqa: BLE001 - a bug: say so, without a traceback
        if args.debug:
            raise
        _error(
            args.command,
            f"internal error: {type(exc).__name__}: {exc} "
            "(this is a bug; run again with --debug for the traceback)",
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
