"""The Razor $SFIMU format: exact writing, strict and lenient reading, the real recordings."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imusim.core.errors import FormatError, UserError
from imusim.formats.razor import (
    ACC_M_S2_PER_COUNT,
    GYRO_RAD_S_PER_COUNT,
    checksum,
    format_lines,
    read_razor,
    read_razor_bytes,
)


def course_parse(text: str):
    """The course script's own parser logic, literally (imu_exercise.py)."""
    rows = []
    for line in text.splitlines():
        csv = line.replace("*", ",").split(",")
        rows.append(
            (float(csv[0]), int(csv[2]), int(csv[3]), int(csv[4]), int(csv[5]), int(csv[6]), int(csv[7]))
        )
    return rows


def test_written_line_exact_bytes():
    line = format_lines([1426506350.034857], [[14, 10, 203]], [[61, 33, 3]])
    assert line == b"1426506350.034857,$SFIMU,14,10,203,61,33,3*45\r\n"  # first real line


def test_checksum_is_xor_between_dollar_and_star():
    body = b"SFIMU,12,9,205,64,32,2"
    x = 0
    for ch in body:
        x ^= ch
    assert checksum(body) == x == 0x78  # the real file's second line says *78


def test_real_recordings_read_clean(real_razor_files):
    expected = {
        "static": (5924, 101.49),
        "pitch55": (1312, 101.50),
        "roll65": (1764, 101.58),
        "yaw90": (1790, 101.59),
    }
    for key, path in real_razor_files.items():
        s = read_razor(path)
        n, rate = expected[key]
        assert len(s) == n
        assert s.meta["bad_lines"] == {}
        assert round(s.rate_hz, 2) == rate
        assert np.all(np.diff(s.t_s) >= 0)


def test_static_mean_gyro(real_static):
    s = read_razor(real_static)
    np.testing.assert_allclose(s.gyro_rad_s.mean(axis=0), [0.0752914, 0.0417172, 0.000808950], atol=1e-6)
    # conversions are the course's
    np.testing.assert_allclose(s.acc_m_s2, s.acc_counts * 4 / 1000 * 9.82)
    np.testing.assert_allclose(s.gyro_rad_s, s.gyro_counts / 14.375 * math.pi / 180)


def test_reader_agrees_with_course_parser_on_real_files(real_razor_files):
    for path in real_razor_files.values():
        rows = course_parse(path.read_text())
        s = read_razor(path)
        assert np.array_equal(s.t_s, [r[0] for r in rows])
        assert np.array_equal(np.column_stack([s.acc_counts, s.gyro_counts]), [r[1:] for r in rows])


def test_rewriting_real_file_gives_identical_bytes(real_razor_files):
    for path in real_razor_files.values():
        s = read_razor(path)
        assert format_lines(s.t_s, s.acc_counts, s.gyro_counts) == path.read_bytes()


counts_st = st.integers(min_value=-32768, max_value=32767)
sample_st = st.tuples(st.integers(min_value=0, max_value=4_102_444_800_000_000), *([counts_st] * 6))


@settings(max_examples=200, deadline=None)
@given(st.lists(sample_st, min_size=1, max_size=40))
def test_round_trip_property(samples):
    samples.sort(key=lambda r: r[0])
    t_us = np.array([r[0] for r in samples], dtype=np.int64)
    # steps under an hour: the reader judges a first or last line further from its one
    # neighbour a damaged timestamp (docs/robustness.md)
    t_us = t_us[0] + np.concatenate([[0], np.cumsum(np.minimum(np.diff(t_us), 3_599_000_000))])
    t = t_us / 1e6
    c = np.array([r[1:] for r in samples], dtype=np.int64)
    data = format_lines(t, c[:, :3], c[:, 3:])
    # the course parser reads it
    rows = course_parse(data.decode("ascii"))
    assert [r[1:] for r in rows] == [tuple(x) for x in c.tolist()]
    assert data.count(b"\r\n") == len(samples) and data.endswith(b"\r\n")
    s = read_razor_bytes(data)
    assert np.array_equal(np.column_stack([s.acc_counts, s.gyro_counts]), c)
    assert np.array_equal(np.round(s.t_s * 1e6).astype(np.int64), t_us)
    assert np.array_equal(s.t_s, [r[0] for r in rows])  # identical to float() of the text
    assert format_lines(s.t_s, s.acc_counts, s.gyro_counts) == data


def test_lf_line_endings_accepted(real_pitch):
    data = real_pitch.read_bytes()
    a = read_razor_bytes(data)
    b = read_razor_bytes(data.replace(b"\r\n", b"\n"))
    assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.acc_counts, b.acc_counts)


def _corrupt(data: bytes):
    lines = data.split(b"\r\n")
    bad = {10: "checksum", 20: "malformed", 30: "non_numeric", 40: "time_backwards"}
    lines[10] = lines[10][:-2] + (b"00" if lines[10][-2:] != b"00" else b"01")
    lines[20] = lines[20].split(b"*")[0]
    lines[30] = lines[30].replace(b"$SFIMU,", b"$SFIMU,x")
    t39 = float(lines[39].split(b",")[0])
    rest = lines[40].split(b",", 1)[1]
    lines[40] = b"%.6f,%s" % (t39 - 1.0, rest)
    return b"\r\n".join(lines), bad


def test_corrupted_copy_strict_names_line_and_reason(real_pitch, tmp_path):
    data, _ = _corrupt(real_pitch.read_bytes())
    p = tmp_path / "corrupt.txt"
    p.write_bytes(data)
    with pytest.raises(FormatError) as ei:
        read_razor(p)
    e = ei.value
    assert e.line == 11 and e.reason_code == "checksum"
    assert str(p) in str(e) and ":11:" in str(e) and "$SFIMU" in str(e)


def test_corrupted_copy_lenient_gives_exactly_the_good_lines(real_pitch, tmp_path):
    clean = real_pitch.read_bytes()
    data, bad = _corrupt(clean)
    p = tmp_path / "corrupt.txt"
    p.write_bytes(data)
    s = read_razor(p, skip_bad_lines=True)
    assert s.meta["bad_lines"] == {v: 1 for v in bad.values()}
    ref = read_razor_bytes(clean)
    keep = np.setdiff1d(np.arange(len(ref)), list(bad))
    assert np.array_equal(s.t_s, ref.t_s[keep])
    assert np.array_equal(s.acc_counts, ref.acc_counts[keep])
    assert np.array_equal(s.gyro_counts, ref.gyro_counts[keep])


def test_block_boundaries_do_not_change_the_result(real_static):
    whole = read_razor(real_static)
    small = read_razor(real_static, block_bytes=997)
    assert np.array_equal(whole.t_s, small.t_s)
    assert np.array_equal(whole.gyro_counts, small.gyro_counts)


def test_backwards_across_block_boundary_detected(real_pitch, tmp_path):
    data, _ = _corrupt(real_pitch.read_bytes())
    p = tmp_path / "c.txt"
    p.write_bytes(data)
    a = read_razor(p, skip_bad_lines=True)
    b = read_razor(p, skip_bad_lines=True, block_bytes=64)
    assert a.meta["bad_lines"] == b.meta["bad_lines"]
    assert np.array_equal(a.t_s, b.t_s)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        read_razor(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_bytes(b"")
    with pytest.raises(UserError, match="empty"):
        read_razor(tmp_path / "empty.txt")
    with pytest.raises(UserError, match="folder"):
        read_razor(tmp_path)


def test_custom_scale_factors(real_pitch):
    s = read_razor(real_pitch, acc_m_s2_per_count=1.0, gyro_rad_s_per_count=2.0)
    assert np.array_equal(s.acc_m_s2, s.acc_counts.astype(float))
    assert np.array_equal(s.gyro_rad_s, 2.0 * s.gyro_counts)
    assert ACC_M_S2_PER_COUNT == pytest.approx(0.03928)
    assert GYRO_RAD_S_PER_COUNT == pytest.approx(math.radians(1 / 14.375))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "imusim", *args], capture_output=True, text=True)


def test_info_json_on_real_file(real_static):
    r = _cli("info", str(real_static), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["samples"] == 5924 and info["bad_lines"] == 0
    assert round(info["rate_hz"], 2) == 101.49
    assert info["duration_s"] == pytest.approx(58.36, abs=0.005)
    # course rectangle rule, no bias removal: the lab's static drift
    assert info["gyro_integrated_deg"]["z"] == pytest.approx(2.670, abs=0.01)
    assert info["counts"]["gyro_x"]["mean"] == pytest.approx(62.01, abs=0.005)


@pytest.mark.slow
def test_cli_errors_are_clean(tmp_path):
    r = _cli("info", str(tmp_path / "missing.txt"))
    assert r.returncode == 1 and "Traceback" not in r.stderr and "no such file" in r.stderr
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(bytes(range(256)) * 20)
    r = _cli("info", str(garbage))
    assert r.returncode == 1 and "Traceback" not in r.stderr and ":1:" in r.stderr
    r = _cli("info", str(garbage), "--skip-bad-lines")  # not a recording: the formats are listed
    assert r.returncode == 1 and "supported formats" in r.stderr
    r = _cli("info")
    assert r.returncode == 2


def test_razor_bytes_damages_the_lines_its_stream_marks():
    """The writer applies ImuStream.line_faults: the strict reader names the first damaged line,
    the lenient one keeps exactly the clean lines and counts the damage by reason."""
    from imusim.core.types import LINE_BAD_CHECKSUM, LINE_OK, LINE_TRUNCATED, ImuStream
    from imusim.formats.razor import razor_bytes

    n = 40
    t = 1.7e9 + 0.01 * np.arange(n)
    acc = np.tile([1, -250, 3], (n, 1)) + np.arange(n)[:, None]
    gyro = np.tile([-4, 5, 6], (n, 1)) * np.arange(n)[:, None]
    faults = np.full(n, LINE_OK, np.uint8)
    faults[[5, 17]] = LINE_BAD_CHECKSUM
    faults[[9, 30, 31]] = LINE_TRUNCATED
    s = ImuStream(t, acc * ACC_M_S2_PER_COUNT, gyro * GYRO_RAD_S_PER_COUNT, acc, gyro, line_faults=faults)
    clean = razor_bytes(ImuStream(t, s.acc_m_s2, s.gyro_rad_s, acc, gyro))
    assert clean == format_lines(t, acc, gyro)  # no faults: the plain lines
    data = razor_bytes(s)
    lines, good = data.splitlines(keepends=True), clean.splitlines(keepends=True)
    assert [i for i in range(n) if lines[i] != good[i]] == [5, 9, 17, 30, 31]
    with pytest.raises(FormatError, match=":6: checksum mismatch"):
        read_razor_bytes(data)
    back = read_razor_bytes(data, skip_bad_lines=True)
    ok = faults == LINE_OK
    np.testing.assert_array_equal(back.acc_counts, acc[ok])
    assert back.meta["bad_lines"]["checksum"] == 2
    assert sum(back.meta["bad_lines"].values()) == 5
