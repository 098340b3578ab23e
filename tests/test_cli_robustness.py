"""The command line under bad input (issue 8, item 3): exit code 0 on success, 1 for a data or
settings error, 2 for a usage error; errors on stderr as one line naming the file; ``--debug``
shows the traceback; never a traceback otherwise -- also for operating-system errors
(permission, full disk) and for bugs ("internal error").

Every command ``imu-testbench --help`` lists is exercised (``--help``, an unknown option); the
commands get bad files and bad options. A case for a command that --help does not list fails: every
command here is the project's own.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from imusim.core.paths import REAL_RAZOR_FILES, razor_data_dir

# Every case is a command run in a subprocess of its own (about 1 s of CPU each, 2 min in all).
pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "imusim"]
COMMANDS_DIR = Path(__file__).resolve().parents[1] / "imusim" / "cli"


def cli(*args, cwd=None, env=None, timeout=300):
    return subprocess.run(
        [*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout
    )


def assert_no_traceback(r):
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]


def assert_user_error(r, command: str, *fragments: str):
    """Exit 1, one clean error line on stderr (``imu-testbench CMD: error: ...``), not a bug."""
    assert_no_traceback(r)
    assert r.returncode == 1, f"rc {r.returncode}; stderr: {r.stderr[-2000:]}"
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith(f"imu-testbench {command}: error: "), r.stderr
    assert "internal error" not in line, line
    for f in fragments:
        assert f in line, f"{f!r} not in {line!r}"


def assert_usage_error(r, command: str | None = None):
    assert_no_traceback(r)
    assert r.returncode == 2, f"rc {r.returncode}; stderr: {r.stderr[-2000:]}"
    assert "usage:" in r.stderr and r.stdout == ""
    if command:
        assert f"imu-testbench {command}: error:" in r.stderr


def listed_commands() -> list[str]:
    r = cli("--help")
    assert r.returncode == 0, r.stderr
    block = r.stdout.split("positional arguments:")[1].split("options:")[0]
    return re.findall(r"^    ([a-z][a-z0-9_-]*)", block, flags=re.M)


COMMANDS = listed_commands()


def test_every_command_module_is_listed():
    modules = {p.stem for p in COMMANDS_DIR.glob("*.py") if not p.stem.startswith("_")}
    assert len(COMMANDS) == len(modules), (COMMANDS, modules)
    assert not any("unavailable" in line for line in cli("--help").stdout.splitlines()), (
        "a command module fails to import"
    )


def test_top_level_usage():
    assert_usage_error(cli())
    r = cli("no-such-command")
    assert_usage_error(r)
    assert "invalid choice" in r.stderr
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("imu-testbench ")
    r = cli("--no-such-flag")
    assert_usage_error(r)


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help_and_unknown_option(command):
    r = cli(command, "--help")
    assert r.returncode == 0 and r.stdout.startswith("usage: imu-testbench " + command), r.stderr
    assert r.stderr == ""
    r = cli(command, "--no-such-option")
    assert_usage_error(r, command)


# ----------------------------------------------------------------------------- bad input files


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    f = {"dir": d, "missing": d / "missing.txt", "folder": d / "folder"}
    f["folder"].mkdir()
    (d / "empty.txt").write_bytes(b"")
    f["empty"] = d / "empty.txt"
    (d / "garbage.bin").write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8)))
    f["garbage"] = d / "garbage.bin"
    real = razor_data_dir() / REAL_RAZOR_FILES["static"]
    lines = real.read_bytes().split(b"\r\n") if real.is_file() else None
    if lines is None:  # write our own lines
        from imusim.formats.razor import format_lines

        t = 1000 + np.arange(3000) / 100.0
        lines = format_lines(t, np.tile([14, 10, 203], (3000, 1)), np.tile([61, 33, 3], (3000, 1))).split(
            b"\r\n"
        )
    good = b"\r\n".join(lines[:-1]) + b"\r\n"
    (d / "static.txt").write_bytes(good)
    f["good"] = d / "static.txt"
    bad = list(lines)
    bad[20] = bad[20].replace(b"$SFIMU,", b"$SFIMU,x", 1)
    (d / "corrupt.txt").write_bytes(b"\r\n".join(bad))
    f["corrupt"] = d / "corrupt.txt"
    (d / "typo.toml").write_text('kind = "flight"\nduraton_s = 5.0\n')
    f["typo_toml"] = d / "typo.toml"
    (d / "syntax.toml").write_text("this is = not toml [\n")
    f["syntax_toml"] = d / "syntax.toml"
    (d / "garbage.toml").write_bytes(b"\xff\xfe\x00garbage\x80\n")
    f["garbage_toml"] = d / "garbage.toml"
    (d / "exists.csv").write_text("keep me\n")
    f["exists"] = d / "exists.csv"
    return f


def _needs(command):
    # A command of the project's that --help does not list is a failure, not a reason to skip.
    assert command in COMMANDS, f"command '{command}' is not listed by imu-testbench --help (imusim/cli/)"


# (command, args with {placeholders}, fragments the error line must contain)
BAD = [
    ("info", ["{missing}"], ["missing.txt", "no such file"]),
    ("info", ["{empty}"], ["empty.txt", "empty"]),
    ("info", ["{folder}"], ["folder", "is a folder"]),
    # an unknown file is refused by the one reader door, with the list of formats
    ("info", ["{garbage}"], ["garbage.bin:1:", "unsupported recording", "supported formats: razor"]),
    ("info", ["{corrupt}"], ["corrupt.txt:21:", "non-numeric count field", "$SFIMU,x"]),
    ("info", ["{garbage}", "--skip-bad-lines"], ["garbage.bin:1:", "unsupported recording"]),
    ("estimate", ["{missing}", "-e", "madgwick"], ["missing.txt", "no such file"]),
    ("estimate", ["{folder}", "-e", "madgwick"], ["folder", "is a folder"]),
    ("estimate", ["{empty}", "-e", "madgwick"], ["empty.txt", "empty"]),
    (
        "estimate",
        ["{garbage}", "-e", "madgwick"],
        ["garbage.bin", "unsupported recording", "supported formats: razor"],
    ),
    ("estimate", ["{corrupt}", "-e", "madgwick"], ["corrupt.txt:21:", "non-numeric"]),
    ("estimate", ["{good}", "-e", "madgwik"], ["did you mean 'madgwick'"]),
    ("estimate", ["{good}", "-e", "madgwick", "-p", "bta=0.1"], ["did you mean 'beta'"]),
    ("estimate", ["{good}", "-e", "madgwick", "-p", "beta=abc"], ["beta"]),
    ("estimate", ["{good}", "-e", "madgwick", "-p", "beta=nan"], ["beta"]),
    ("estimate", ["{good}", "-e", "madgwick", "-p", "beta=-1"], ["beta"]),
    ("estimate", ["{good}", "-e", "madgwick", "-o", "{exists}"], ["exists.csv", "--force"]),
    ("estimate", ["{good}", "-e", "madgwick", "-o", "{folder}", "--force"], ["folder"]),
    ("score", ["{missing}", "-e", "madgwick"], ["missing"]),
    ("score", ["{good}", "-e", "madgwick", "--truth", "{garbage}"], ["garbage.bin"]),
    ("score", ["{good}", "-e", "madgwick", "--truth", "{empty}"], ["empty.txt"]),
    ("score", ["{good}", "-e", "madgwick", "--truth", "{folder}"], ["folder"]),
    ("score", ["{good}", "-e", "madgwick", "--truth", "{missing}"], ["missing.txt"]),
    ("fit-profile", ["{missing}", "-o", "{dir}/p.toml"], ["missing.txt", "no such file"]),
    ("fit-profile", ["{folder}", "-o", "{dir}/p.toml"], ["folder"]),
    ("fit-profile", ["{corrupt}", "-o", "{dir}/p.toml"], ["corrupt.txt:21:"]),
    ("fit-profile", ["{good}", "-o", "{exists}"], ["exists.csv", "--force"]),
    ("generate", ["hovr", "--out", "{dir}/g"], ["did you mean 'hover'"]),
    ("generate", ["hover", "--profile", "razr", "--out", "{dir}/g"], ["did you mean 'razor'"]),
    ("generate", ["hover", "--duration", "1", "--out", "{exists}"], ["exists.csv"]),
    (
        "generate",
        ["{typo_toml}", "--out", "{dir}/g"],
        ["typo.toml", "duraton_s", "did you mean 'duration_s'"],
    ),
    ("generate", ["{syntax_toml}", "--out", "{dir}/g"], ["syntax.toml"]),
    ("generate", ["{garbage_toml}", "--out", "{dir}/g"], ["garbage.toml"]),
    ("generate", ["{missing}", "--out", "{dir}/g"], ["missing.txt"]),
    ("scenarios", ["{typo_toml}"], ["typo.toml", "did you mean 'duration_s'"]),
    ("scenarios", ["{garbage_toml}"], ["garbage.toml"]),
    ("scenarios", ["{garbage}"], ["garbage.bin"]),
    ("scenarios", ["{missing}"], ["missing.txt"]),
    ("export", ["{missing}", "--format", "euroc", "--out", "{dir}/ex"], ["missing"]),
    ("export", ["{garbage}", "--format", "euroc", "--out", "{dir}/ex"], ["garbage.bin"]),
    ("broad", ["{missing}", "-e", "madgwick"], ["missing.txt"]),
    ("broad", ["{folder}", "-e", "madgwick"], ["folder"]),
    ("estimators", ["madgwik"], ["did you mean 'madgwick'"]),
    ("verify", ["{missing}"], ["missing.txt", "no such folder"]),
]


def _fill(args, files):
    return [a.format(**{k: str(v) for k, v in files.items()}) for a in args]


def _id(i, case):
    command = case.values[0] if hasattr(case, "values") else case[0]
    return f"{command}-{i}"


@pytest.mark.parametrize("command,args,fragments", BAD, ids=[_id(i, c) for i, c in enumerate(BAD)])
def test_bad_input_is_a_clean_error(files, command, args, fragments):
    _needs(command)
    r = cli(command, *_fill(args, files), cwd=files["dir"])
    assert_user_error(r, command, *[_fill([f], files)[0] for f in fragments])
    assert r.stdout == "" or command == "verify"


# option values out of range or malformed: usage errors (exit 2), named in one clean line
BAD_OPTION_VALUES = [
    ("score", ["{good}", "-e", "madgwick", "--window", "5:1", "--truth", "{garbage}"], ["--window"]),
    ("score", ["{good}", "-e", "madgwick", "--settle", "nan", "--truth", "{garbage}"], ["--settle"]),
    ("sweep", ["{good}", "-e", "kalman", "--grid", "gyro_var=abc", "--out", "{dir}/sw"], ["--grid"]),
    ("sweep", ["{good}", "-e", "kalman", "--grid", "gyro_var=2:1:3:lin", "--out", "{dir}/sw"], ["gyro_var"]),
    (
        "sweep",
        ["{good}", "-e", "kalman", "--grid", "gyro_vr=1:2:3:lin", "--out", "{dir}/sw"],
        ["gyro_vr", "did you mean 'gyro_var'"],
    ),
    ("generate", ["hover", "--duration", "-1", "--out", "{dir}/g"], ["--duration"]),
    ("generate", ["hover", "--duration", "nan", "--out", "{dir}/g"], ["--duration"]),
    ("generate", ["hover", "--seed", "-1", "--out", "{dir}/g"], ["--seed"]),
    ("generate", ["hover", "--runs", "0", "--out", "{dir}/g"], ["--runs"]),
    ("fit-profile", ["{good}", "-o", "{dir}/p.toml", "--gravity", "-3"], ["--gravity"]),
]


@pytest.mark.parametrize(
    "command,args,fragments", BAD_OPTION_VALUES, ids=[_id(i, c) for i, c in enumerate(BAD_OPTION_VALUES)]
)
def test_bad_option_values_are_usage_errors(files, command, args, fragments):
    _needs(command)
    r = cli(command, *_fill(args, files), cwd=files["dir"])
    assert_no_traceback(r)
    assert r.returncode == 2, f"rc {r.returncode}; stderr: {r.stderr[-2000:]}"
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"imu-testbench {command}: error:"), r.stderr
    for f in fragments:
        assert _fill([f], files)[0] in lines[0], (f, lines[0])


USAGE = [
    ("info", []),
    ("estimate", ["{good}"]),  # --estimator is required
    ("score", ["{good}"]),
    ("generate", []),
    ("generate", ["hover", "--duration", "abc"]),
    ("generate", ["hover", "--seed", "1.5"]),
    ("export", ["{good}", "--format", "bogus", "--out", "{dir}/ex"]),
    ("verify", []),
]


@pytest.mark.parametrize("command,args", USAGE, ids=[f"{c}-{i}" for i, (c, _) in enumerate(USAGE)])
def test_usage_errors_exit_2(files, command, args):
    _needs(command)
    assert_usage_error(cli(command, *_fill(args, files)), command)


def test_success_exit_0_and_lenient_report(files):
    r = cli("info", files["good"], "--json")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    r = cli("info", files["corrupt"], "--skip-bad-lines")
    assert r.returncode == 0, r.stderr
    assert "bad 1" in r.stdout and "non_numeric" in r.stdout


# ----------------------------------------------------------------------------- --debug


def test_debug_shows_the_traceback(files):
    for args in (["--debug", "info", files["missing"]], ["info", "--debug", files["missing"]]):
        r = cli(*args)
        assert r.returncode == 1
        assert "Traceback" in r.stderr and "UserError" in r.stderr and "no such file" in r.stderr


# ----------------------------------------------------------------------------- OS errors, bugs

_FAKE = textwrap.dedent("""
    import builtins, errno, os, sys, types
    import imusim.cli as cli
    what, *argv = sys.argv[1:]

    def run(args):
        if what == "enospc":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/out/run.txt")
        if what == "eacces":
            open("/data/secret.txt")  # the open below is patched to refuse
        if what == "bug":
            return {}["missing key"]
        if what == "memory":
            raise MemoryError()
        if what == "pipe":
            raise BrokenPipeError()
        return 0

    real_open = builtins.open
    def fake_open(path, *a, **k):
        if str(path) == "/data/secret.txt":
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, *a, **k)
    builtins.open = fake_open

    mod = types.ModuleType("fake")
    mod.NAME, mod.HELP, mod.run = "fake", "a test command", run
    mod.add_arguments = lambda p: None
    cli._command_modules = lambda: [mod]
    sys.exit(cli.main(argv))
""")


@pytest.mark.parametrize(
    "what,message",
    [
        ("enospc", "imu-testbench fake: error: /data/out/run.txt: No space left on device"),
        ("eacces", "imu-testbench fake: error: /data/secret.txt: Permission denied"),
        ("memory", "imu-testbench fake: error: out of memory"),
        (
            "bug",
            "imu-testbench fake: error: internal error: KeyError: 'missing key' (this is a bug; "
            "run again with --debug for the traceback)",
        ),
    ],
)
def test_unexpected_errors_have_no_traceback(what, message):
    r = subprocess.run([sys.executable, "-c", _FAKE, what, "fake"], capture_output=True, text=True)
    assert_no_traceback(r)
    assert r.returncode == 1 and r.stderr.strip() == message, r.stderr
    r = subprocess.run([sys.executable, "-c", _FAKE, what, "--debug", "fake"], capture_output=True, text=True)
    assert r.returncode == 1 and "Traceback" in r.stderr


def test_broken_pipe_is_quiet():
    r = subprocess.run([sys.executable, "-c", _FAKE, "pipe", "fake"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr == ""
    _needs("estimators")  # a real pipe closed early
    p = subprocess.run(
        " ".join(CLI) + " estimators | head -c 10 > /dev/null", shell=True, capture_output=True, text=True
    )
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr


def test_broken_command_module_does_not_break_the_others(tmp_path):
    """A command module that fails to import (e.g. mid-edit) shows as unavailable; the others run."""
    script = textwrap.dedent("""
        import sys, importlib
        real = importlib.import_module
        def fake(name, *a, **k):
            if name == "imusim.cli.verify":
                raise SyntaxError("invalid syntax (verify.py, line 3)")
            return real(name, *a, **k)
        importlib.import_module = fake
        import imusim.cli as cli
        sys.exit(cli.main(sys.argv[1:]))
    """)
    r = subprocess.run(
        [sys.executable, "-c", script, "info", str(tmp_path / "x.txt")], capture_output=True, text=True
    )
    assert r.returncode == 1 and "no such file" in r.stderr
    r = subprocess.run(
        [sys.executable, "-c", script, "verify", str(tmp_path)], capture_output=True, text=True
    )
    assert_no_traceback(r)
    assert r.returncode == 1 and "internal error: SyntaxError" in r.stderr
    r = subprocess.run([sys.executable, "-c", script, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "unavailable: SyntaxError" in r.stdout


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_permission_denied_on_a_real_file(files, tmp_path):
    p = tmp_path / "secret.txt"
    p.write_bytes(files["good"].read_bytes())
    p.chmod(0)
    try:
        r = cli("info", p)
        assert_user_error(r, "info", "secret.txt", "Permission denied")
    finally:
        p.chmod(0o600)


def test_sweep_metric_follows_the_grid_path_and_settle_is_checked(tmp_path):
    """A Kalman filter swept over one variance takes the generic path, whose metrics include the
    inclination; a negative --settle is a usage error there as in 'score'."""
    _needs("sweep")
    assert cli("generate", "pitch55", "--duration", "3", "--out", tmp_path / "d").returncode == 0
    base = ["sweep", tmp_path / "d" / "pitch55.txt", "-e", "kalman", "--grid", "gyro_var=1e-6:1e-2:3:log"]
    r = cli(*base, "--metric", "inclination_rmse", "--out", tmp_path / "sw_incl")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sw_incl" / "sweep.csv").is_file()
    r = cli(*base, "--settle", "-1", "--out", tmp_path / "sw_settle")
    assert_no_traceback(r)
    assert r.returncode == 2 and "--settle" in r.stderr
