"""Output safety (issue 17, the output side): no planted link is ever followed, concurrent writers
of one dataset leave one complete dataset, ``--force`` replaces only regular files, ``verify``
trusts nothing it has not checked, and ``generate`` never publishes what its reader rejects.

Every input is made in the test; the links point at "victim" files outside the output folder whose
bytes must stay as they were.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import stat
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from helpers.cli import cli
from imusim.core import atomic
from imusim.core.atomic import check_replaceable, write_bytes_atomic
from imusim.core.errors import UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.dataset import DatasetWriter, metadata_sum_path, verify_dir
from imusim.sensor.profile import COUNTS_LIMIT, load_profile

ROOT = Path(__file__).resolve().parents[1]
PLANTED = "planted0000000"  # the first "random" suffix the writer draws, in the tests that pin it


def _chunk(i: int, n: int = 20, counts=(1, 2, 250)):
    t = 100.0 + (i * n + np.arange(n)) * 0.01
    c = np.tile(np.array([counts], dtype=np.int64), (n, 1))
    stream = ImuStream(
        t_s=t,
        acc_m_s2=c * 0.03928,
        gyro_rad_s=np.zeros((n, 3)),
        acc_counts=c,
        gyro_counts=np.zeros((n, 3), dtype=np.int64),
    )
    truth = GroundTruth(t_s=t, q_world_sensor=np.tile([1.0, 0, 0, 0], (n, 1)))
    return stream, truth


def _write_dataset(out, name="d", force=False):
    with DatasetWriter(out, name, force=force) as w:
        for i in range(2):
            w.append(*_chunk(i))
        return w.finish({"what": "test"})


def _names_a_writer_may_use(folder: Path, finals: list[str]) -> list[Path]:
    """Every name a writer of ``finals`` could open: the finals, their lock, their temporaries
    under the old predictable scheme and the next ones it will draw (suffix pinned)."""
    pid = os.getpid()
    names = []
    for f in finals:
        names += [f, f".{f}.partial-{pid}", f".{f}.partial-{pid}-{PLANTED}"]
    names += [f".{Path(f).name.split('.')[0]}.lock" for f in finals]
    return sorted({folder / n for n in names})


def _plant(links: list[Path], outside: Path) -> dict[Path, bytes]:
    """A link at each name, each to its own victim file outside; returns victim -> bytes."""
    outside.mkdir(exist_ok=True)
    victims = {}
    for i, link in enumerate(links):
        victim = outside / f"victim{i}"
        victim.write_bytes(f"victim {i} must stay\n".encode())
        victims[victim] = victim.read_bytes()
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(victim)
    return victims


def _untouched(victims: dict[Path, bytes]) -> bool:
    return all(v.is_file() and not v.is_symlink() and v.read_bytes() == b for v, b in victims.items())


def _reset_suffix(monkeypatch) -> list[str]:
    """The next temporary name the writer draws is the planted one, then random ones; returns
    the list of suffixes drawn (to check that the planted name was tried)."""
    drawn: list[str] = []
    real = atomic.secrets.token_hex

    def draw():
        drawn.append(PLANTED if not drawn else real(6))
        return drawn[-1]

    monkeypatch.setattr(atomic, "_random_suffix", draw)
    return drawn


# ------------------------------------------------------------------ 1. unsafe temporaries


def test_temporaries_are_exclusive_unpredictable_and_private(tmp_path):
    fd1, t1 = atomic.create_temp(tmp_path / "x.csv")
    fd2, t2 = atomic.create_temp(tmp_path / "x.csv")
    os.close(fd1), os.close(fd2)
    assert t1 != t2 and t1.name.startswith(f".x.csv.partial-{os.getpid()}-")
    assert stat.S_IMODE(os.stat(t1).st_mode) == 0o600
    write_bytes_atomic(tmp_path / "y.csv", b"y")
    assert stat.S_IMODE(os.stat(tmp_path / "y.csv").st_mode) == atomic.final_mode()


def test_publishing_without_force_never_clobbers(tmp_path):
    """Without --force the final step is a hard link, which the file system refuses if anything
    (a file, a link) appeared at the name while the output was being written."""
    for what in ("file", "link"):
        target = tmp_path / f"out_{what}.csv"
        with pytest.raises(UserError, match="appeared while writing"):
            with atomic.AtomicFile(target) as f:
                f.write(b"mine")
                if what == "file":
                    target.write_bytes(b"theirs")
                else:
                    target.symlink_to(tmp_path / "nowhere")
                f.commit(replace=False)
        assert os.path.lexists(target) and not (tmp_path / "nowhere").exists()
        assert what == "link" or target.read_bytes() == b"theirs"
    assert not list(tmp_path.glob(".*partial*"))


def test_dataset_writer_never_follows_a_planted_link(tmp_path, monkeypatch):
    out, outside = tmp_path / "shared", tmp_path / "elsewhere"
    finals = ["d.txt", "d.truth.csv", "d.json", "d.json.sha256"]
    links = _names_a_writer_may_use(out, finals)
    victims = _plant(links, outside)
    _reset_suffix(monkeypatch)
    with pytest.raises(UserError, match="exists.*--force"):
        _write_dataset(out)
    with pytest.raises(UserError, match="lock file is a symbolic link"):
        _write_dataset(out, force=True)
    (out / ".d.lock").unlink()
    for link in links:  # every link is still there, pointing where it did
        assert link.is_symlink() or link == out / ".d.lock"
    drawn = _reset_suffix(monkeypatch)
    meta = _write_dataset(out, force=True)
    assert drawn[0] == PLANTED and len(drawn) > 1  # the planted name was tried, and skipped
    assert _untouched(victims), "a write went through a planted link"
    for f in finals:  # the links at the final names were replaced by the dataset's own files
        assert (out / f).is_file() and not (out / f).is_symlink()
    assert meta["samples"] == 40
    # the temporaries' planted links were skipped (not opened, not removed), the rest is clean
    assert [p for p in verify_dir(out) if "left over" not in p[1]] == []
    assert all(p.is_symlink() for p in out.glob(".*partial*"))


def test_generate_and_estimate_never_follow_a_planted_link(tmp_path, monkeypatch):
    out, outside = tmp_path / "shared", tmp_path / "elsewhere"
    finals = ["static.txt", "static.truth.csv", "static.json", "static.json.sha256", "e.csv"]
    links = [p for p in _names_a_writer_may_use(out, finals) if p.name != ".static.lock"]
    victims = _plant(links, outside)
    _reset_suffix(monkeypatch)
    rc, _ = cli("generate", "static", "--duration", "0.2", "--out", out)
    assert rc == 1
    drawn = _reset_suffix(monkeypatch)
    rc, _ = cli("generate", "static", "--duration", "0.2", "--out", out, "--force")
    assert rc == 0 and _untouched(victims) and drawn[0] == PLANTED and len(drawn) > 1
    _reset_suffix(monkeypatch)
    rc, _ = cli("estimate", out / "static.txt", "-e", "madgwick", "-o", out / "e.csv")
    assert rc == 1 and _untouched(victims)
    drawn = _reset_suffix(monkeypatch)
    rc, _ = cli("estimate", out / "static.txt", "-e", "madgwick", "-o", out / "e.csv", "--force")
    assert rc == 0 and _untouched(victims) and drawn[:1] == [PLANTED] and len(drawn) == 2
    assert (out / "e.csv").is_file() and not (out / "e.csv").is_symlink()
    assert (out / "e.csv").read_bytes().startswith(b"t_s,")


def test_exports_never_follow_a_planted_link(tmp_path, monkeypatch):
    pytest.importorskip("rosbags", reason="rosbags not installed (extra 'ros2')")
    src = tmp_path / "real"
    rc, _ = cli("generate", "static", "--duration", "0.3", "--out", src)
    assert rc == 0
    # EuRoC: a link at its first file (and that file's temporaries); ROS 2: a link at the bag
    euroc, bag, outside = tmp_path / "euroc", tmp_path / "bags" / "b", tmp_path / "elsewhere"
    first = "mav0/imu0/data.csv"
    victims = _plant(
        [euroc / first, euroc / "mav0/imu0" / f".data.csv.partial-{os.getpid()}-{PLANTED}"], outside
    )
    target_dir = tmp_path / "elsewhere_dir"
    target_dir.mkdir()
    (target_dir / "keep").write_bytes(b"keep")
    bag.parent.mkdir()
    bag.symlink_to(target_dir)
    drawn = _reset_suffix(monkeypatch)
    rc, _ = cli("export", src / "static.txt", "--format", "euroc", "--out", euroc, "--force")
    assert rc == 0 and _untouched(victims) and not (euroc / first).is_symlink()
    assert (
        drawn[0] == PLANTED
        and (euroc / "mav0/imu0" / f".data.csv.partial-{os.getpid()}-{PLANTED}").is_symlink()
    )
    rc, _ = cli("export", src / "static.txt", "--format", "ros2", "--out", bag, "--force")
    assert rc == 1 and bag.is_symlink() and sorted(os.listdir(target_dir)) == ["keep"]


def test_every_writer_goes_through_core_atomic():
    """No module but imusim/core/atomic.py opens an output by name or renames one into place;
    the exceptions are inside folders the writer created private (0o700) or a mkstemp file."""
    pattern = re.compile(
        r"open\([^)]*[\"'][wax]b?\+?[\"']|\.write_text\(|\.write_bytes\("
        r"|os\.replace\(|os\.rename\(|\.rename\(|savefig\([^b]"
    )
    allowed = {
        ("imusim/formats/export/ros2.py", "f.rename(tmp / new)"),  # inside the private folder
        ("imusim/formats/export/ros2.py", "meta.write_text(text)"),  # inside the private folder
        ("imusim/viz/render.py", "Path(argv[1]).write_text(json.dumps(result))"),  # mkstemp file
    }
    found = set()
    for path in sorted((ROOT / "imusim").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel == "imusim/core/atomic.py":
            continue
        for line in path.read_text().splitlines():
            code = line.split("#")[0].strip()
            if pattern.search(code) and not code.startswith((">>>", "...")):
                found.add((rel, code))
    assert found <= allowed, sorted(found - allowed)


# ------------------------------------------------------------------ 2. racing writers


def _race_child(out: str, log: str, go) -> None:
    from imusim.cli import main

    rc = 99
    try:
        with open(log, "w") as err, open(os.devnull, "w") as null:
            sys.stdout, sys.stderr = null, err
            go.wait()
            rc = main(["generate", "static", "--duration", "0.5", "--profile", "razor", "--out", out])
    finally:
        os._exit(rc)


def test_twenty_concurrent_generates_leave_one_complete_dataset(tmp_path):
    rc, _ = cli("generate", "static", "--duration", "0.2", "--out", tmp_path / "warm")
    assert rc == 0  # imports and compiled kernels are inherited by the forked runs
    out = tmp_path / "shared"
    ctx = multiprocessing.get_context("fork")
    go = ctx.Event()
    logs = [tmp_path / f"run{i}.err" for i in range(20)]
    procs = [ctx.Process(target=_race_child, args=(str(out), str(log), go)) for log in logs]
    for p in procs:
        p.start()
    go.set()
    for p in procs:
        p.join(timeout=120)
    codes = [p.exitcode for p in procs]
    assert codes.count(0) == 1, codes
    assert all(c == 1 for c in codes if c != 0), codes
    for log, code in zip(logs, codes):
        text = log.read_text()
        assert "Traceback" not in text
        if code:
            assert "another run is writing dataset 'static'" in text or "dataset 'static' exists" in text, (
                text
            )
    assert verify_dir(out) == []
    assert sorted(os.listdir(out)) == ["static.json", "static.json.sha256", "static.truth.csv", "static.txt"]


def test_lock_refuses_a_second_writer_and_is_removed(tmp_path):
    with DatasetWriter(tmp_path, "d") as w:
        with pytest.raises(UserError, match="another run is writing dataset 'd'"):
            DatasetWriter(tmp_path, "d")
        w.append(*_chunk(0))
        w.finish({})
    assert not (tmp_path / ".d.lock").exists()
    with pytest.raises(UserError, match="exists"):
        DatasetWriter(tmp_path, "d")


# ------------------------------------------------------------------ 3. --force and non-regular


def _non_regular_targets(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "folder").mkdir()
    os.mkfifo(tmp_path / "fifo")
    targets = {"a folder": tmp_path / "folder", "a FIFO": tmp_path / "fifo"}
    for name, to in (
        ("link_dev", "/dev/null"),
        ("link_stdout", "/proc/self/fd/1"),
        ("link_dir", tmp_path / "folder"),
        ("link_fifo", tmp_path / "fifo"),
        ("link_nothing", tmp_path / "nothing"),
    ):
        (tmp_path / name).symlink_to(to)
        targets[name] = tmp_path / name
    return targets


def test_force_replaces_only_regular_files(tmp_path):
    for what, p in _non_regular_targets(tmp_path).items():
        if what == "link_stdout" and os.path.isfile(p):
            continue  # pytest captures fd 1 into a file: a link to a regular file (allowed)
        with pytest.raises(UserError, match=r"folder|device|FIFO|link to nothing|not a regular"):
            write_bytes_atomic(p, b"x", force=True)
        assert not os.path.isfile(p) or p.is_symlink()
    assert Path("/dev/null").is_char_device()
    # a regular file and a link to one are replaced; the link's target stays as it was
    (tmp_path / "file").write_bytes(b"old")
    (tmp_path / "target").write_bytes(b"target")
    (tmp_path / "link_file").symlink_to(tmp_path / "target")
    for name in ("file", "link_file"):
        assert check_replaceable(tmp_path / name, force=True)
        write_bytes_atomic(tmp_path / name, b"new", force=True)
        assert (tmp_path / name).read_bytes() == b"new" and not (tmp_path / name).is_symlink()
    assert (tmp_path / "target").read_bytes() == b"target"


def test_force_on_non_regular_targets_from_the_command_line(tmp_path):
    src = tmp_path / "src"
    assert cli("generate", "static", "--duration", "0.2", "--out", src)[0] == 0
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "static.txt").symlink_to("/dev/null")
    os.mkfifo(bad / "static.truth.csv")
    with pytest.raises(UserError, match="static.txt: is a symbolic link to a device"):
        cli("generate", "static", "--duration", "0.2", "--out", bad, "--force", "--debug")
    assert cli("generate", "static", "--duration", "0.2", "--out", bad, "--force")[0] == 1
    assert (bad / "static.txt").is_symlink() and stat.S_ISFIFO(os.lstat(bad / "static.truth.csv").st_mode)
    (bad / "out.csv").symlink_to("/proc/self/fd/1")
    read_end, write_end = os.pipe()
    saved = os.dup(1)
    os.dup2(write_end, 1)  # standard output is a pipe, as in `imu-testbench ... | less`
    try:
        with pytest.raises(UserError, match="out.csv: is a symbolic link to a FIFO"):
            cli("estimate", src / "static.txt", "-e", "madgwick", "-o", bad / "out.csv", "--force", "--debug")
    finally:
        os.dup2(saved, 1)
        os.close(saved), os.close(write_end)
    with os.fdopen(read_end, "rb") as fh:
        assert fh.read() == b""  # nothing went to standard output through the link
    assert (bad / "out.csv").is_symlink()


# ------------------------------------------------------------------ 4. verify trusts nothing


def _edit_meta(out: Path, edit) -> None:
    mp = out / "d.json"
    meta = json.loads(mp.read_text())
    edit(meta)
    mp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


@pytest.mark.parametrize(
    "tamper, expect",
    [
        ("empty_files", "does not list d.txt"),
        ("drop_truth", "does not list d.truth.csv"),
        ("no_files_key", "lists no files"),
        ("edit_seed", "the metadata changed after it was written"),
        ("no_sum", "the metadata is not protected"),
        ("sum_fifo", "d.json.sha256 is not a regular file"),
    ],
)
def test_verify_checks_the_metadata_itself(tmp_path, tamper, expect):
    _write_dataset(tmp_path, "d")
    _write_dataset(tmp_path, "other")
    assert verify_dir(tmp_path) == []
    if tamper == "empty_files":
        _edit_meta(tmp_path, lambda m: m.__setitem__("files", {}))
    elif tamper == "drop_truth":
        _edit_meta(tmp_path, lambda m: m["files"].pop("d.truth.csv"))
    elif tamper == "no_files_key":
        _edit_meta(tmp_path, lambda m: m.pop("files"))
    elif tamper == "edit_seed":
        _edit_meta(tmp_path, lambda m: m.__setitem__("what", "edited"))
    elif tamper == "no_sum":
        metadata_sum_path(tmp_path / "d.json").unlink()
    elif tamper == "sum_fifo":
        metadata_sum_path(tmp_path / "d.json").unlink()
        os.mkfifo(metadata_sum_path(tmp_path / "d.json"))
    problems = verify_dir(tmp_path)
    assert any(expect in what for _, what in problems), problems
    if tamper in ("empty_files", "drop_truth", "no_files_key"):  # even with a fitting checksum
        body = (tmp_path / "d.json").read_bytes()
        metadata_sum_path(tmp_path / "d.json").write_bytes(atomic_sum_line(body))
        assert any(expect in what for _, what in verify_dir(tmp_path))


def atomic_sum_line(body: bytes) -> bytes:
    import hashlib

    return f"{hashlib.sha256(body).hexdigest()}  d.json\n".encode()


def test_metadata_checksum_is_sha256sum_compatible(tmp_path):
    _write_dataset(tmp_path, "d")
    line = metadata_sum_path(tmp_path / "d.json").read_text()
    assert line == atomic_sum_line((tmp_path / "d.json").read_bytes()).decode()


def test_verify_does_not_block_on_a_fifo(tmp_path):
    _write_dataset(tmp_path, "d")
    os.mkfifo(tmp_path / "x.json")
    rc, stdout = cli("verify", tmp_path)
    assert rc == 1 and "x.json: not a regular file" in stdout


# ------------------------------------------------------------------ 5. what the reader rejects


def test_profile_refuses_counts_ranges_the_format_cannot_hold(tmp_path):
    for lo, hi, key in (
        (-(2**40), 511, "counts_min"),
        (-512, 2**40, "counts_max"),
        (-(2**31), 511, "counts_min"),
    ):
        p = tmp_path / "wide.toml"
        p.write_text(f'name = "wide"\n[accelerometer]\ncounts_min = {lo}\ncounts_max = {hi}\n')
        with pytest.raises(UserError, match=f"accelerometer.{key}.*Razor format's count range"):
            load_profile(p)
    p.write_text(f'name = "edge"\n[gyroscope]\ncounts_min = {-COUNTS_LIMIT}\ncounts_max = {COUNTS_LIMIT}\n')
    assert load_profile(p).gyro.counts_max == 2**31 - 1


@pytest.mark.parametrize("counts", [(2**31, 0, 0), (0, -(2**31), 0), (0, 0, -(2**63))])
def test_writer_refuses_counts_beyond_the_format(tmp_path, counts):
    with pytest.raises(UserError, match=r"d\.txt: .*beyond what the Razor format holds"):
        with DatasetWriter(tmp_path, "d") as w:
            w.append(*_chunk(0))
            w.append(*_chunk(1, counts=counts))
            w.finish({})
    assert list(tmp_path.iterdir()) == []  # nothing published, nothing left


def test_writer_refuses_non_finite_truth(tmp_path):
    stream, truth = _chunk(0)
    truth.q_world_sensor[3, 1] = np.nan
    with pytest.raises(UserError, match=r"d\.truth\.csv: the truth's q is not finite"):
        with DatasetWriter(tmp_path, "d") as w:
            w.append(stream, truth)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "profile",
    [
        "[gyroscope]\nbias = [1e308, 0.0, 0.0]\nscale_factor = [1e308, 0.0, 0.0]\n",  # NaN counts
        "[gyroscope]\nbias = [1e7, 0.0, 0.0]\n",  # 8.2e9 counts
    ],
)
def test_generate_publishes_nothing_its_reader_rejects(tmp_path, profile, capsys):
    p = tmp_path / "absurd.toml"
    p.write_text('name = "absurd"\n' + profile)
    out = tmp_path / "out"
    with warnings.catch_warnings():
        # the profile's error comes before any cast: numpy has nothing to warn about
        warnings.simplefilter("error", RuntimeWarning)
        rc, _ = cli("generate", "static", "--duration", "0.2", "--profile", p, "--out", out)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "warning" not in err[0], err  # the user error only
    assert "internal error" not in err[0] and (
        "no integer count holds it" in err[0] or "beyond what the Razor format holds" in err[0]
    )
    assert not out.exists() or list(out.iterdir()) == []


# ------------------------------------------------------------------ --duration past the end


def test_duration_past_the_scenario_end_is_said(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(
        'kind = "stand"\ndescription = "0.2 s level"\nduration_s = 0.2\n\n[[keyframe]]\n'
        "t_s = 0.0\nyaw_deg = 0.0\npitch_deg = 0.0\nroll_deg = 0.0\n"
    )
    rc, _ = cli("generate", sc, "--duration", "0.5", "--out", tmp_path / "a")
    err = capsys.readouterr().err
    assert (
        rc == 0
        and "warning: --duration 0.5 s runs 0.3 s past the end of scenario 'short' "
        "(0.2 s); from t = 0.2 s on the board holds its last pose"
        in err
    )
    rc, _ = cli("generate", sc, "--duration", "0.2", "--out", tmp_path / "b")
    assert rc == 0 and "warning" not in capsys.readouterr().err
