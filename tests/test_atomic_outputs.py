"""Outputs are atomic: a killed run leaves nothing that looks complete, nothing is overwritten
without --force, and ``imu-testbench verify`` checks the recorded sha256s (issue 8, item 4)."""

from __future__ import annotations

import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from imusim.core.atomic import write_bytes_atomic
from imusim.formats.dataset import DatasetWriter, verify_dir
from imusim.core.errors import UserError
from imusim.formats.razor import read_razor
from imusim.core.types import GroundTruth, ImuStream

CLI = [sys.executable, "-m", "imusim"]


def _cli(*args, cwd=None, **kw):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300, **kw)


def _chunk(i: int, n: int = 50):
    t = (i * n + np.arange(n)) * 0.01
    counts = np.tile(np.array([[1, 2, 250]]), (n, 1))
    stream = ImuStream(
        t_s=t,
        acc_m_s2=counts * 0.03928,
        gyro_rad_s=np.zeros((n, 3)),
        acc_counts=counts,
        gyro_counts=np.zeros((n, 3), dtype=np.int64),
    )
    truth = GroundTruth(t_s=t, q_world_sensor=np.tile([1.0, 0, 0, 0], (n, 1)))
    return stream, truth


def _write_dataset(out, name, chunks=3, force=False):
    with DatasetWriter(out, name, force=force) as w:
        for i in range(chunks):
            w.append(*_chunk(i))
        return w.finish({"what": "test"})


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _wait_for_partial(out: Path, proc, what: str, timeout: float = 120.0) -> list[Path]:
    """Wait until the writer has put bytes into a partial file (so it is killed mid-write)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        parts = [p for p in out.glob(".*.partial-*") if p.stat().st_size > 0]
        if len(parts) >= 2 and all(p.name.startswith(f".{what}.") for p in parts):
            return parts
        if proc.poll() is not None:
            out_, err = proc.communicate()
            pytest.fail(f"the writer ended (rc {proc.returncode}) before writing: {err[-2000:]}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("no partial file with data appeared in time")


def _assert_nothing_complete(out: Path, name: str):
    assert not (out / f"{name}.json").exists(), "a killed run left a metadata file"
    assert not (out / f"{name}.txt").exists() and not (out / f"{name}.truth.csv").exists()
    problems = verify_dir(out)
    leftovers = [f for f, what in problems if what == "left over from an interrupted run"]
    assert len(leftovers) >= 2, problems
    r = _cli("verify", out)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "left over from an interrupted run" in r.stdout
    assert "error:" in r.stderr


# ----------------------------------------------------------------------------- DatasetWriter


_SLOW_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_atomic_outputs import _chunk
    from imusim.formats.dataset import DatasetWriter
    out, name = sys.argv[1:3]
    with DatasetWriter(out, name) as w:
        for i in range(100000):
            w.append(*_chunk(i, 2000))  # unbuffered: the bytes are in the file at once
            time.sleep(0.01)
        w.finish({{}})
""")


@pytest.mark.slow
def test_datasetwriter_killed_mid_write_leaves_nothing_complete(tmp_path):
    out = tmp_path / "out"
    script = _SLOW_WRITER.format(tests=str(Path(__file__).parent))
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(out), "run"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for_partial(out, proc, "run")
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    _assert_nothing_complete(out, "run")
    # a new run of the same dataset works and clears the dead run's partial files
    meta = _write_dataset(out, "run")
    assert meta["samples"] == 150
    assert verify_dir(out) == []


def test_existing_dataset_not_overwritten_without_force(tmp_path):
    _write_dataset(tmp_path, "d", chunks=2)
    before = {p.name: _sha(p) for p in tmp_path.iterdir()}
    with pytest.raises(UserError, match="exists.*--force"):
        DatasetWriter(tmp_path, "d")
    assert {p.name: _sha(p) for p in tmp_path.iterdir()} == before
    meta = _write_dataset(tmp_path, "d", chunks=3, force=True)
    assert meta["samples"] == 150 and len(read_razor(tmp_path / "d.txt")) == 150
    assert verify_dir(tmp_path) == []
    # any one of the three files is enough to refuse
    (tmp_path / "d.json").unlink()
    with pytest.raises(UserError, match="d.txt"):
        DatasetWriter(tmp_path, "d")


def test_dataset_appearing_during_the_run_is_not_overwritten(tmp_path):
    with pytest.raises(UserError, match="appeared while writing"):
        with DatasetWriter(tmp_path, "d") as w:
            w.append(*_chunk(0))
            (tmp_path / "d.txt").write_bytes(b"someone else's\n")
            w.finish({})
    assert (tmp_path / "d.txt").read_bytes() == b"someone else's\n"
    assert not list(tmp_path.glob(".*partial*")) and not (tmp_path / "d.json").exists()


def test_exception_mid_run_removes_partials(tmp_path):
    with pytest.raises(RuntimeError):
        with DatasetWriter(tmp_path, "d") as w:
            w.append(*_chunk(0))
            raise RuntimeError("simulated crash")
    assert list(tmp_path.iterdir()) == []


def test_metadata_records_sha256_and_size(tmp_path):
    meta = _write_dataset(tmp_path, "d")
    on_disk = json.loads((tmp_path / "d.json").read_text())
    assert on_disk["files"] == meta["files"]
    for fname, info in meta["files"].items():
        assert info["sha256"] == _sha(tmp_path / fname)
        assert info["bytes"] == (tmp_path / fname).stat().st_size


@pytest.mark.parametrize(
    "tamper", ["append", "flip", "truncate", "delete", "bad_json", "bad_entry", "escape"]
)
@pytest.mark.slow
def test_verify_reports_tampering(tmp_path, tamper):
    _write_dataset(tmp_path, "d")
    txt = tmp_path / "d.txt"
    if tamper == "append":
        txt.write_bytes(txt.read_bytes() + b"x")
    elif tamper == "flip":  # same size, one byte changed
        b = bytearray(txt.read_bytes())
        b[100] ^= 1
        txt.write_bytes(bytes(b))
    elif tamper == "truncate":
        txt.write_bytes(txt.read_bytes()[:-10])
    elif tamper == "delete":
        txt.unlink()
    elif tamper == "bad_json":
        (tmp_path / "d.json").write_text('{"files": {')
    elif tamper == "bad_entry":
        m = json.loads((tmp_path / "d.json").read_text())
        m["files"]["d.txt"] = 1
        (tmp_path / "d.json").write_text(json.dumps(m))
    elif tamper == "escape":
        m = json.loads((tmp_path / "d.json").read_text())
        m["files"]["../../etc/passwd"] = {"sha256": "0" * 64}
        (tmp_path / "d.json").write_text(json.dumps(m))
    problems = verify_dir(tmp_path)
    assert problems, tamper
    r = _cli("verify", tmp_path)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    expect = {
        "append": "sha256 differs",
        "flip": "sha256 differs",
        "truncate": "sha256 differs",
        "delete": "missing",
        "bad_json": "unreadable metadata",
        "bad_entry": "no sha256",
        "escape": "not a file name",
    }[tamper]
    assert expect in r.stdout
    assert f"{tmp_path}: " in r.stderr and "problem(s) found" in r.stderr


@pytest.mark.slow
def test_verify_clean_and_usage(tmp_path):
    _write_dataset(tmp_path, "a")
    _write_dataset(tmp_path, "b")
    r = _cli("verify", tmp_path)
    assert r.returncode == 0 and "all datasets verified" in r.stdout and r.stderr == ""
    r = _cli("verify", tmp_path / "nope")
    assert r.returncode == 1 and "no such folder" in r.stderr and "Traceback" not in r.stderr
    r = _cli("verify", tmp_path / "a.txt")
    assert r.returncode == 1 and "not a folder" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _cli("verify", empty)
    assert r.returncode == 1 and "no dataset metadata" in r.stdout


def test_verify_flags_data_files_without_metadata(tmp_path):
    """A dataset whose NAME.json is missing (killed between the renames and the metadata, or an
    old run with --force) does not pass as complete."""
    _write_dataset(tmp_path, "a")
    _write_dataset(tmp_path, "b")
    (tmp_path / "b.json").unlink()
    assert ("b.txt", "incomplete dataset: no b.json metadata") in verify_dir(tmp_path)


def test_write_bytes_atomic(tmp_path, monkeypatch):
    p = tmp_path / "f.csv"
    write_bytes_atomic(p, b"one")
    with pytest.raises(UserError, match="exists; use --force"):
        write_bytes_atomic(p, b"two")
    write_bytes_atomic(p, b"two", force=True)
    assert p.read_bytes() == b"two"

    def boom(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(UserError, match="f.csv: cannot write: No space left on device"):
        write_bytes_atomic(p, b"three", force=True)
    assert p.read_bytes() == b"two", "a failed write damaged the old file"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["f.csv"], "temporary file left"


# ----------------------------------------------------------------------------- generate


@pytest.mark.slow
def test_generate_killed_with_sigkill_leaves_nothing_complete(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "generate", "figure8", "--profile", "razor", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for_partial(out, proc, "figure8", timeout=240)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "generate finished before it could be killed"
    _assert_nothing_complete(out, "figure8")
    # a subsequent generate works (and replaces the dead run's partial files)
    r = _cli("generate", "figure8", "--duration", "2", "--out", out)
    assert r.returncode == 0, r.stderr
    assert (out / "figure8.json").is_file()
    r = _cli("verify", out)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_generate_refuses_to_overwrite_and_verify_sees_tampering(tmp_path):
    out = tmp_path / "out"
    r = _cli("generate", "hover", "--duration", "1", "--out", out)
    assert r.returncode == 0, r.stderr
    before = {p.name: _sha(p) for p in out.iterdir()}
    r = _cli("generate", "hover", "--duration", "1", "--seed", "3", "--out", out)
    assert r.returncode == 1 and "--force" in r.stderr and "Traceback" not in r.stderr
    assert {p.name: _sha(p) for p in out.iterdir()} == before
    r = _cli("generate", "hover", "--duration", "1", "--seed", "3", "--out", out, "--force")
    assert r.returncode == 0, r.stderr
    assert _cli("verify", out).returncode == 0
    t = out / "hover.truth.csv"
    t.write_bytes(t.read_bytes().replace(b"1", b"2", 1))
    r = _cli("verify", out)
    assert r.returncode == 1 and "hover.truth.csv: sha256 differs from the metadata" in r.stdout


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))


@pytest.mark.slow
def test_generate_on_a_full_disk_is_a_clean_error(tmp_path):
    """A write failing part-way (here: a file size limit, like a full disk) is reported with the
    file and leaves no partial or complete-looking files."""
    out = tmp_path / "out"
    r = subprocess.run(
        [*CLI, "generate", "hover", "--duration", "5", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_limit_file_size,
    )
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert "error:" in r.stderr and "File too large" in r.stderr and str(out) in r.stderr
    assert not list(out.glob("*")) and not list(out.glob(".*")), list(out.iterdir())


@pytest.mark.slow
def test_truth_file_errors_name_the_line(tmp_path):
    """A damaged truth file is named with the line and the problem, like the Razor reader."""
    from imusim.formats.dataset import read_truth_csv
    from imusim.core.errors import FormatError, UserError
    from imusim.pipeline.generate import generate
    from imusim.sim.scenario import load_scenario

    generate(load_scenario("static").with_duration(0.5), "ideal", out_dir=tmp_path / "d")
    lines = (tmp_path / "d" / "static.truth.csv").read_text().splitlines(keepends=True)
    bad = tmp_path / "bad.truth.csv"
    bad.write_text("".join(lines[:4]) + lines[4].replace(",1.0000000000,", ",x,", 1))
    with pytest.raises(FormatError) as ei:
        read_truth_csv(bad)
    assert ei.value.line == 5 and "not a number" in str(ei.value)
    bad.write_text("".join(lines[:3]) + "1,2,3\n")
    with pytest.raises(FormatError) as ei:
        read_truth_csv(bad)
    assert ei.value.line == 4 and "3 fields" in str(ei.value)
    bad.write_text(lines[0])
    with pytest.raises(UserError, match="no rows"):
        read_truth_csv(bad)
