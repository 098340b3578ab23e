"""Fuzz suite for the IMU file readers: Razor ``$SFIMU`` and VectorNav ``$VNQMR`` against an
oracle of the format spec (below), and every reader of imusim/formats through the command line
(the last section: Razor, VectorNav, Razor AHRS, CSV, EuRoC, ROS 2, ULog, BROAD, a dataset's
truth CSV and metadata; a correct read or one error line naming the file, nothing else).

Files are built from real recorded lines and from lines the project writes (``format_lines``,
``format_vnqmr``), then damaged: truncated lines, wrong checksums, non-numeric fields, huge
integers, missing and extra fields, NUL and non-UTF-8 bytes, mixed line endings, a byte-order
mark, timestamps that go backwards or repeat, empty files, single lines, files cut mid-line.

The oracle is a small pure-Python validator of one line written here from the format spec
(docs/conventions.md, "The Razor format"), independent of the readers' code:

* a file is split at LF; one CR before the LF is the CR LF ending; a UTF-8 byte-order mark at the
  very start is ignored; a last line without LF is still a line;
* a line is good when it is ``t,$SFIMU,ax,ay,az,gx,gy,gz*CS``: ``t`` decimal seconds
  (``[0-9]+(.[0-9]+)?``, finite), six integer counts ``-?[0-9]+`` with |count| < 2^31, ``CS`` two
  hex digits equal to the XOR of the characters strictly between ``$`` and ``*``, only printable
  ASCII, and ``t`` not below the previous GOOD line's;
* for a bad line the oracle gives the set of reasons that truly apply (a line can have several
  defects; the reader must name one of them).

Strict mode must raise exactly one :class:`FormatError` naming ``file:line`` of the oracle's first
bad line and one of its reasons; lenient mode must return every good line with exact values
(timestamps ``== float(text)``, counts ``== int(text)``) and count every bad one (by reason where
the reason is unambiguous). Nothing but :class:`UserError` / :class:`FormatError` may escape.

Size: ``IMU_FUZZ_EXAMPLES`` (examples per fuzz test; default 250) -- e.g. ``IMU_FUZZ_EXAMPLES=5000``
for a long run. The number of cases run is printed at the end of the module (``pytest -s``) and
written to ``$IMU_FUZZ_REPORT`` if that is set.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import re
import shutil
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, note, settings
from hypothesis import strategies as st

from imusim.core.errors import FormatError, UserError
from imusim.core.paths import REAL_RAZOR_FILES, razor_data_dir
from imusim.formats.razor import (
    ACC_M_S2_PER_COUNT,
    GYRO_RAD_S_PER_COUNT,
    format_lines,
    iter_razor_chunks,
    read_razor,
    ReadStats,
)
from imusim.formats.readers import read_imu_file
from imusim.formats.vectornav import QUAT_NORM_TOL, format_vnqmr, read_vnqmr

N_EXAMPLES = int(os.environ.get("IMU_FUZZ_EXAMPLES", "250"))
FUZZ = settings(
    settings.default,
    max_examples=N_EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
CASES: Counter = Counter()

BOM = b"\xef\xbb\xbf"
HEX = "0123456789ABCDEFabcdef"


# ----------------------------------------------------------------------------- the oracle


def _xor(text: str) -> int:
    x = 0
    for ch in text:
        x ^= ord(ch)
    return x


def _is_decimal_seconds(s: str) -> bool:
    """``[0-9]+(.[0-9]+)?`` with a finite value."""
    if s.count(".") > 1 or s.startswith(".") or s.endswith("."):
        return False
    if not s or any(c not in "0123456789." for c in s):
        return False
    return math.isfinite(float(s))


def _is_count(s: str) -> bool:
    body = s[1:] if s.startswith("-") else s
    return body != "" and all(c in "0123456789" for c in body)


def _is_number(s: str) -> bool:
    """A finite decimal number: only digits, sign, point and exponent letters, and float() takes it."""
    if not s or any(c not in "0123456789+-.eE" for c in s):
        return False
    try:
        return math.isfinite(float(s))
    except ValueError:
        return False


def _checksum_wrong(text: str) -> bool | None:
    """NMEA check: None when there is no ``$`` before a ``*``; else True when the text after the
    last ``*`` is not the two-hex-digit XOR of what lies between the first ``$`` and that ``*``."""
    d, s = text.find("$"), text.rfind("*")
    if d < 0 or s < d:
        return None
    tail = text[s + 1 :]
    if len(tail) != 2 or any(c not in HEX for c in tail):
        return True
    return int(tail, 16) != _xor(text[d + 1 : s])


@dataclass
class Ref:
    good: bool
    t: float | None = None
    values: tuple = ()
    reasons: set = field(default_factory=set)


def _byte_reasons(line: bytes):
    if line == b"":
        return {"empty_line"}
    if any(b < 32 or b > 126 for b in line):
        return {"bad_bytes"}
    return None


def _sentence_reasons(text: str, shape: str) -> set:
    """'malformed' unless ``text`` has the sentence's shape; 'checksum' unless its NMEA checksum
    verifies."""
    reasons = set()
    if not re.fullmatch(shape, text):
        reasons.add("malformed")
    cs = _checksum_wrong(text)
    if cs is None:
        reasons.add("malformed")
    elif cs:
        reasons.add("checksum")
    return reasons


def ref_sfimu_line(line: bytes) -> Ref:
    r = _byte_reasons(line)
    if r:
        return Ref(False, reasons=r)
    text = line.decode("ascii")
    reasons = _sentence_reasons(text, r"[^,*]*,\$SFIMU(,[^,*]*){6}\*[^,*]{2}")
    parts = text.split(",")
    if not _is_decimal_seconds(parts[0]):
        reasons.add("bad_timestamp")
    if len(parts) >= 3 and parts[1] == "$SFIMU":
        fields = text.split(",", 2)[2].split("*", 1)[0].split(",")[:6]
        if any(not _is_count(f) for f in fields):
            reasons.add("non_numeric")
        if any(_is_count(f) and abs(int(f)) >= 2**31 for f in fields):
            reasons.add("out_of_range")
    if reasons:
        return Ref(False, reasons=reasons)
    counts = tuple(int(f) for f in text.split("*")[0].split(",")[2:8])
    return Ref(True, t=float(parts[0]), values=counts)


def ref_vnqmr_line(line: bytes) -> Ref:
    r = _byte_reasons(line)
    if r:
        return Ref(False, reasons=r)
    text = line.decode("ascii")
    reasons = _sentence_reasons(text, r"[^,*]*,\$VNQMR(,[^,*]*){13}\*[^,*]{2}")
    items = text.replace("*", ",").split(",")
    if not _is_number(items[0]):
        reasons.add("bad_timestamp")
    if any(not _is_number(x) for x in items[2:-1]):
        reasons.add("non_numeric")
    if reasons:
        return Ref(False, reasons=reasons)
    vals = tuple(float(x) for x in items[2:15])
    if abs(math.sqrt(sum(v * v for v in vals[:4])) - 1.0) > QUAT_NORM_TOL:
        return Ref(False, reasons={"bad_quaternion"})
    return Ref(True, t=float(items[0]), values=vals)


END_JUMP_S = 3600.0  # the spec's bound for the first and the last line's one neighbour
MAX_LINE = {"razor": 256, "vnqmr": 512}  # longest line [bytes] (razor: CR excluded, vnqmr: included)


def ref_file(data: bytes, ref_line, kind: str = "razor") -> tuple[list[Ref], int | None]:
    """The oracle of a whole file: each line's Ref, and the line strict mode stops at.

    Timestamps lie outside the checksum, so the spec judges each against its neighbours, in file
    order, when the next good line ``c`` arrives (``a``: the last kept timestamp, ``b``: the
    line waiting for its judgement): the first line is bad (time_jump) when more than an hour
    lies between it and ``c``; else ``c >= b`` keeps ``b``; ``a <= c < b`` makes ``b`` bad
    (time_jump); ``c < a`` (or ``c < b`` for a first ``b``) makes ``c`` bad (time_backwards). At the end, the waiting line is bad when more than an hour
    after ``a``. Strict mode stops at the first bad line found in that order (a line found bad
    when its successor is read counts when the successor is read).
    """
    if data.startswith(BOM):
        data = data[len(BOM) :]
    lines = data.split(b"\n")
    if lines[-1] == b"":
        lines.pop()
    out: list[Ref] = []
    strict_first = None
    a, wait = -math.inf, None

    def bad(i: int, reason: str) -> None:
        nonlocal strict_first
        out[i] = Ref(False, reasons={reason})
        if strict_first is None:
            strict_first = i

    for i, raw in enumerate(lines):
        if kind == "vnqmr" and len(raw) > MAX_LINE[kind]:
            out.append(Ref(False, reasons={"line_too_long"}))
        else:
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            out.append(
                Ref(False, reasons={"line_too_long"})
                if kind == "razor" and len(raw) > MAX_LINE[kind]
                else ref_line(raw)
            )
        r = out[i]
        if not r.good:
            if strict_first is None:
                strict_first = i
            continue
        if wait is None:
            wait = i
            continue
        b, c = out[wait].t, r.t
        if a == -math.inf and abs(c - b) > END_JUMP_S:
            bad(wait, "time_jump")
            wait = i
        elif c >= b:
            a = b
            wait = i
        elif a > -math.inf and c >= a:
            bad(wait, "time_jump")
            wait = i
        else:
            bad(i, "time_backwards")
    if wait is not None and a > -math.inf and out[wait].t - a > END_JUMP_S:
        bad(wait, "time_jump")
    return out, strict_first


# ----------------------------------------------------------------------------- checking a reader


def _tmpfile(data: bytes) -> Path:
    d = Path(tempfile.mkdtemp(prefix="fuzz-", dir=_TMP_ROOT))
    p = d / "rec.txt"
    p.write_bytes(data)
    return p


_TMP_ROOT = tempfile.mkdtemp(prefix="imu-fuzz-")
# removed when the process ends, not when the module's fixtures end: under xdist's worksteal a
# worker may run this module's tests in several stretches, and the cached seed files live here
atexit.register(shutil.rmtree, _TMP_ROOT, ignore_errors=True)


def _expected_values(kind: str, good: list[Ref]):
    if kind == "razor":
        c = np.array([r.values for r in good], dtype=np.int64).reshape(-1, 6)
        return {
            "acc_counts": c[:, :3],
            "gyro_counts": c[:, 3:],
            "acc_m_s2": c[:, :3].astype(np.int32) * ACC_M_S2_PER_COUNT,
            "gyro_rad_s": c[:, 3:].astype(np.int32) * GYRO_RAD_S_PER_COUNT,
        }
    v = np.array([r.values for r in good], dtype=np.float64).reshape(-1, 13)
    acc, gyro = v[:, 7:10], v[:, 10:13]
    # VN-100 body (x fwd, y right, z down) -> sensor (x right, y fwd, z up): (y, x, -z)
    return {
        "acc_m_s2": np.column_stack([acc[:, 1], acc[:, 0], -acc[:, 2]]),
        "gyro_rad_s": np.column_stack([gyro[:, 1], gyro[:, 0], -gyro[:, 2]]),
    }


def _assert_values(kind, stream, good: list[Ref]):
    t = np.array([r.t for r in good], dtype=np.float64)
    assert stream.t_s.dtype == np.float64
    assert np.array_equal(stream.t_s, t), "timestamps differ from float() of the text"
    for name, want in _expected_values(kind, good).items():
        got = getattr(stream, name)
        assert got.shape == want.shape, name
        assert np.array_equal(got, want), f"{name} differs from the text's values"
    if kind == "vnqmr":
        q = stream.meta["q_world_sensor_device"]
        assert q.shape == (len(good), 4) and np.all(np.isfinite(q))
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-12)


def _note(msg: str) -> None:
    try:
        note(msg)
    except Exception:  # outside a hypothesis test (the catalogue)
        pass


def check_file(kind: str, data: bytes, reader, **kw) -> tuple[list[Ref], object]:
    """Run ``reader`` strict and lenient on ``data`` and hold it to the oracle."""
    ref, strict_first = ref_file(data, ref_sfimu_line if kind == "razor" else ref_vnqmr_line, kind)
    p = _tmpfile(data)
    bad = [i for i, r in enumerate(ref) if not r.good]
    good = [r for r in ref if r.good]
    _note(f"lines {len(ref)}, bad at {bad[:10]}, reasons {[sorted(ref[i].reasons) for i in bad[:5]]}")

    # strict
    try:
        s = reader(p, **kw)
    except FormatError as exc:
        assert bad, f"FormatError on a file the oracle finds clean: {exc}"
        first = strict_first
        assert exc.line == first + 1, f"error names line {exc.line}, first bad line is {first + 1}"
        assert exc.reason_code in ref[first].reasons, (exc.reason_code, ref[first].reasons)
        assert f"{p}:{first + 1}: " in str(exc)
        strict = ("error", exc.line, exc.reason_code)
    except UserError as exc:
        assert not ref, f"UserError on a file with lines: {exc}"
        assert "empty" in str(exc) and str(p) in str(exc)
        strict = ("empty",)
    else:
        assert ref and not bad, "strict read accepted a file with bad lines"
        _assert_values(kind, s, good)
        assert s.meta["bad_lines"] == {}
        strict = ("ok", len(s))

    # lenient
    try:
        s = reader(p, skip_bad_lines=True, **kw)
    except UserError as exc:
        assert type(exc) is UserError, f"lenient mode raised {type(exc).__name__}: {exc}"
        assert not good, f"lenient read refused a file with {len(good)} good lines: {exc}"
        assert str(p) in str(exc)
        assert ("empty" in str(exc)) if not ref else ("no valid" in str(exc))
        return ref, (strict, None)
    assert good, "lenient read returned samples from a file without a good line"
    _assert_values(kind, s, good)
    counted = s.meta["bad_lines"]
    assert sum(counted.values()) == len(bad), (counted, len(bad))
    assert s.meta["lines"] == len(ref)
    for reason, n in counted.items():
        sure = sum(1 for i in bad if ref[i].reasons == {reason})
        possible = sum(1 for i in bad if reason in ref[i].reasons)
        assert sure <= n <= possible, (reason, n, sure, possible)
    for i in bad:
        if len(ref[i].reasons) == 1:
            (reason,) = ref[i].reasons
            assert counted.get(reason, 0) >= 1
    return ref, (strict, (s.t_s, counted))


# ----------------------------------------------------------------------------- seeds


def _real_lines() -> list[list[bytes]]:
    out = []
    for name in REAL_RAZOR_FILES.values():
        p = razor_data_dir() / name
        if p.is_file():
            out.append(p.read_bytes().split(b"\r\n")[:-1])
    return out


REAL = _real_lines()
counts_st = st.integers(-32768, 32767)


@st.composite
def sfimu_seed(draw) -> list[bytes]:
    """Consecutive good lines: a slice of a real recording, or lines format_lines writes."""
    n = draw(st.integers(0, 25))
    if REAL and draw(st.booleans()):
        lines = draw(st.sampled_from(REAL))
        i = draw(st.integers(0, len(lines) - 1))
        return lines[i : i + n]
    t0 = draw(st.integers(0, 4_102_444_800_000_000))
    steps = draw(st.lists(st.integers(0, 50_000), min_size=n, max_size=n))
    t_us = t0 + np.cumsum(steps, dtype=np.int64) if n else np.zeros(0, dtype=np.int64)
    c = np.array(draw(st.lists(st.tuples(*[counts_st] * 6), min_size=n, max_size=n)), dtype=np.int64).reshape(
        n, 6
    )
    data = format_lines(t_us / 1e6, c[:, :3], c[:, 3:])
    return data.split(b"\r\n")[:-1]


@st.composite
def vnqmr_seed(draw) -> list[bytes]:
    n = draw(st.integers(0, 15))
    t0 = draw(st.floats(0, 2e9))
    dt = draw(st.lists(st.floats(0, 0.05), min_size=n, max_size=n))
    t = t0 + np.cumsum(dt) if n else np.zeros(0)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    vals = rng.normal(scale=draw(st.sampled_from([0.01, 1.0, 20.0])), size=(n, 9))
    text = format_vnqmr(t, q, vals[:, :3], vals[:, 3:6], vals[:, 6:])
    return text.encode("ascii").split(b"\r\n")[:-1]


# ----------------------------------------------------------------------------- damage

_SPECIAL = [
    b"\x00",
    b"\xff",
    b"\xc3\xa9",
    b"\x80",
    b"\r",
    b"\t",
    b" ",
    b",",
    b"*",
    b"$",
    b".",
    b"-",
    b"+",
    b"e",
    b"x",
    BOM,
    b"\x7f",
    b"0",
]

token_st = st.one_of(
    st.integers(-(10**25), 10**25).map(lambda v: str(v).encode()),
    st.sampled_from([2**31 - 1, 2**31, -(2**31), -(2**31) + 1, 2**63, 10**10, -(10**10)]).map(
        lambda v: str(v).encode()
    ),
    st.tuples(st.integers(1, 25), st.integers(-999, 999)).map(lambda a: b"0" * a[0] + str(a[1]).encode()),
    st.text(alphabet="0123456789-+.eExX_ ,*$naif", max_size=8).map(str.encode),
    st.sampled_from(
        [
            b"",
            b"-",
            b"nan",
            b"inf",
            b"1e3",
            b"1_0",
            b" 5",
            b"5 ",
            b"0x1F",
            b"1.5",
            b"9" * 40,
            b"+7",
            b"-0",
            b"00",
            b"1e400",
        ]
    ),
)


def _refix_checksum(line: bytes) -> bytes:
    d, s = line.find(b"$"), line.rfind(b"*")
    if d < 0 or s < d:
        return line
    x = 0
    for b in line[d + 1 : s]:
        x ^= b
    return line[: s + 1] + b"%02X" % x


@st.composite
def damage(draw, line: bytes, prev_t: bytes | None) -> bytes:
    kind = draw(
        st.sampled_from(
            [
                "truncate",
                "checksum",
                "field",
                "delete",
                "insert",
                "byte",
                "replace_byte",
                "time",
                "time_digits",
                "case",
                "blank",
                "cut_start",
                "time_digit",
            ]
        )
    )
    fields = line.split(b",")
    if kind == "truncate":
        return line[: draw(st.integers(0, max(len(line) - 1, 0)))]
    if kind == "checksum":
        s = line.rfind(b"*")
        if s < 0:
            return line + b"*00"
        new = draw(
            st.sampled_from(
                [b"00", b"FF", b"7", b"", b"ABC", b"G1", b"zz", b"**"]
                + [b"%02X" % v for v in range(0, 256, 37)]
            )
        )
        return line[: s + 1] + new
    if kind == "cut_start":  # the line's start lost (a pipe read twice, a cut file)
        return line[draw(st.integers(1, max(len(line) - 1, 1))) :]
    if kind == "time_digit":  # one digit of the timestamp changed: the checksum cannot see it
        ts = fields[0]
        digits = [i for i, c in enumerate(ts) if 48 <= c <= 57]
        if digits:
            i = draw(st.sampled_from(digits))
            ts = ts[:i] + bytes([48 + draw(st.integers(0, 9))]) + ts[i + 1 :]
        return b",".join([ts] + fields[1:])
    if kind == "case":
        return line.lower()  # lower-case hex checksum (and '$sfimu': a different sentence)
    if kind == "blank":
        return b""
    if kind in ("field", "delete", "insert"):
        j = draw(st.integers(0, len(fields) - 1))
        tok = draw(token_st)
        if kind == "field":
            tail = b""
            if b"*" in fields[j] and j == len(fields) - 1:
                tail = b"*" + fields[j].split(b"*", 1)[1]
            fields[j] = tok + tail
        elif kind == "delete" and len(fields) > 1:
            del fields[j]
        else:
            fields.insert(j, tok)
        out = b",".join(fields)
        return _refix_checksum(out) if draw(st.booleans()) else out
    if kind in ("byte", "replace_byte"):
        i = draw(st.integers(0, len(line)))
        b = draw(st.sampled_from(_SPECIAL) | st.binary(min_size=1, max_size=2))
        out = line[:i] + b + line[i + (kind == "replace_byte") :]
        return _refix_checksum(out) if draw(st.booleans()) else out
    if kind == "time":
        ts = fields[0]
        choice = draw(st.sampled_from(["repeat", "back", "forward", "zero"]))
        if choice == "repeat" and prev_t is not None:
            ts = prev_t
        elif choice == "back" and prev_t is not None and _is_number(prev_t.decode("latin-1")):
            ts = b"%.6f" % max(float(prev_t) - draw(st.sampled_from([1e-6, 0.01, 1.0, 1e6])), 0.0)
        elif choice == "forward" and _is_number(ts.decode("latin-1")):
            ts = b"%.6f" % (float(ts) + draw(st.sampled_from([1e-6, 10.0, 1e9])))
        else:
            ts = b"0.000000"
        return b",".join([ts] + fields[1:])
    # time_digits: the same time written with more, fewer or leading-zero digits
    ts = fields[0]
    new = draw(
        st.sampled_from(
            [
                b"%s0000000000000" % ts,
                b"00000000000000000000" + ts,
                ts.split(b".")[0],
                b"." + ts.split(b".")[-1],
                ts + b".",
                b"9" * 400,
                b"1" * 17,
                b"1" * 16 + b".5",
                b"+" + ts,
                b"-" + ts,
                ts.replace(b".", b","),
            ]
        )
    )
    return b",".join([new] + fields[1:])


@st.composite
def damaged_file(draw, seed_st) -> bytes:
    lines = draw(seed_st)
    if lines and draw(st.booleans()):
        for _ in range(draw(st.integers(1, 4))):
            k = draw(st.integers(0, len(lines) - 1))
            prev = lines[k - 1].split(b",")[0] if k > 0 else None
            lines[k] = draw(damage(lines[k], prev))
    if draw(st.integers(0, 5)) == 0:
        lines.insert(draw(st.integers(0, len(lines))), draw(st.binary(max_size=30)))
    endings = [b"\r\n", b"\n", b"\r\r\n", b"\r", b"\n\n", b"\r\n\r\n"]
    mixed = draw(st.integers(0, 3)) == 0
    out = []
    for ln in lines:
        out.append(ln + (draw(st.sampled_from(endings)) if mixed else b"\r\n"))
    data = b"".join(out)
    if draw(st.integers(0, 4)) == 0:
        data = BOM + data
    if data and draw(st.integers(0, 4)) == 0:
        data = data[: draw(st.integers(0, len(data) - 1))]  # cut off, usually mid-line
    return data


# ----------------------------------------------------------------------------- the fuzz tests


@pytest.mark.slow
@FUZZ
@given(damaged_file(sfimu_seed()))
@example(b"")
@example(BOM)
@example(b"\r\n")
@example(b"1426506350.034857,$SFIMU,14,10,203,61,33,3*45")  # one line, no ending
@example(b"1426506350.034857,$SFIMU,14,10,203,61,33,3*45\r\n1426506350.047842,$SFIMU,12,9,2")
def test_fuzz_razor(data):
    CASES["razor"] += 1
    check_file("razor", data, read_razor)


@FUZZ
@given(damaged_file(sfimu_seed()), st.sampled_from([1, 2, 3, 7, 16, 61, 200, 4096]))
def test_fuzz_razor_block_boundaries(data, block):
    """Reading in tiny blocks gives the oracle's result too, identical to one big block."""
    CASES["razor_blocks"] += 1
    _, whole = check_file("razor", data, read_razor)
    _, small = check_file("razor", data, read_razor, block_bytes=block)
    assert whole[0] == small[0]
    if whole[1] is not None:
        assert np.array_equal(whole[1][0], small[1][0]) and whole[1][1] == small[1][1]
    # the streaming interface: chunks concatenate to the whole, stats agree
    p = _tmpfile(data)
    stats = ReadStats()
    try:
        chunks = list(iter_razor_chunks(p, skip_bad_lines=True, block_bytes=block, stats=stats))
    except UserError:
        assert whole[1] is None or len(whole[1][0]) == 0
        return
    t = np.concatenate([c.t_s for c in chunks]) if chunks else np.zeros(0)
    if whole[1] is not None:
        assert np.array_equal(t, whole[1][0]) and dict(stats.bad) == whole[1][1]


@FUZZ
@given(damaged_file(vnqmr_seed()))
@example(b"")
@example(
    BOM + b"1.000000,$VNQMR,+0.000000,+0.000000,+0.000000,+1.000000,+0.1,+0.2,+0.3,"
    b"+0.0,+0.0,-9.81,+0.01,+0.02,+0.03*00\r\n"
)
def test_fuzz_vnqmr(data):
    CASES["vnqmr"] += 1
    check_file("vnqmr", data, read_vnqmr)


@FUZZ
@given(st.one_of(damaged_file(sfimu_seed()), damaged_file(vnqmr_seed())))
def test_fuzz_read_imu_file_never_crashes(data):
    """The sniffing entry point: only UserError/FormatError, never another exception."""
    CASES["read_imu_file"] += 1
    p = _tmpfile(data)
    for lenient in (False, True):
        try:
            s = read_imu_file(p, skip_bad_lines=lenient)
        except UserError:
            continue
        assert np.all(np.isfinite(s.t_s)) and np.all(np.isfinite(s.acc_m_s2))
        assert np.all(np.isfinite(s.gyro_rad_s)) and np.all(np.diff(s.t_s) >= 0)


def _through_fifo(data: bytes, read):
    """``read(path)`` on a named pipe that a thread fills with ``data``: what a reader sees of
    ``cat FILE | imu-testbench ... /dev/stdin`` (one pass, pieces of any size, no seeking)."""
    import threading

    d = Path(tempfile.mkdtemp(prefix="fifo-", dir=_TMP_ROOT))
    fifo = d / "pipe.txt"
    os.mkfifo(fifo)

    def write():
        try:
            with open(fifo, "wb") as fh:  # blocks until the reader opens
                for i in range(0, len(data), 97):  # in pieces, like a pipe
                    fh.write(data[i : i + 97])
                    fh.flush()
        except BrokenPipeError:  # the reader stopped (strict mode), also seen on the close
            return

    th = threading.Thread(target=write, daemon=True)
    th.start()
    try:
        return read(fifo)
    finally:
        # unblock the writer if the reader never opened the pipe, then wait for it
        try:
            fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
            while th.is_alive():
                try:
                    os.read(fd, 1 << 16)
                except BlockingIOError:
                    pass
                th.join(0.01)
            os.close(fd)
        except OSError:
            pass


def _outcome(read, path):
    try:
        s = read(path)
    except UserError as exc:
        return ("error", type(exc).__name__, getattr(exc, "line", None), getattr(exc, "reason_code", None))
    return ("ok", s.t_s.tolist(), s.acc_m_s2.tolist(), s.gyro_rad_s.tolist(), s.meta.get("bad_lines"))


@settings(FUZZ, max_examples=max(10, N_EXAMPLES // 5))
@given(st.one_of(damaged_file(sfimu_seed()), damaged_file(vnqmr_seed())), st.booleans())
@example(b"1426506350.034857,$SFIMU,14,10,203,61,33,3*45\r\n" * 3000, True)  # > a pipe's buffer
def test_fuzz_pipe_reads_like_the_file(data, lenient):
    """Through a pipe, read_imu_file (sniffing included) and the chunked Razor reader give what
    they give on the file: the input is read once, nothing lost or read twice."""
    CASES["pipe"] += 1
    p = _tmpfile(data)

    def read(path):
        return read_imu_file(path, skip_bad_lines=lenient)

    want = _outcome(read, p)
    got = _through_fifo(data, lambda f: _outcome(read, f))
    assert got == want
    if not data.lstrip(BOM).startswith(b"$VNQMR") and b"$VNQMR" not in data[:1024]:

        def chunks(path):
            return [c.t_s for c in iter_razor_chunks(path, skip_bad_lines=True, block_bytes=61)]

        try:
            t_file = chunks(p)
        except UserError:
            return
        t_pipe = _through_fifo(data, chunks)
        assert np.array_equal(
            np.concatenate(t_file or [np.zeros(0)]), np.concatenate(t_pipe or [np.zeros(0)])
        )


def test_pipe_cut_first_line_is_not_accepted():
    """The reported case: a recording piped in; had its first line been cut (the sniffer
    reading the pipe before the reader), the truncated timestamp is a bad line, not a 1.4e9 s
    step."""
    lines = [_line(f"{1426506350 + 0.01 * k:.6f}") for k in range(3000)]  # > a pipe's buffer
    data = b"\r\n".join(lines) + b"\r\n"
    s = _through_fifo(data, lambda f: read_imu_file(f))
    assert len(s) == len(lines) and s.t_s[0] == 1426506350.0
    cut = data[4:]  # '506350.000000,$SFIMU,...': a valid line but for its timestamp
    with pytest.raises(FormatError) as ei:
        _through_fifo(cut, lambda f: read_imu_file(f))
    assert ei.value.line == 1 and ei.value.reason_code == "time_jump"
    s = _through_fifo(cut, lambda f: read_imu_file(f, skip_bad_lines=True))
    assert len(s) == len(lines) - 1 and s.meta["bad_lines"] == {"time_jump": 1}
    assert float(np.max(np.diff(s.t_s))) < 0.02


# ----------------------------------------------------------------------------- fixed cases

GOOD = b"1426506350.034857,$SFIMU,14,10,203,61,33,3*45"
GOOD2 = b"1426506350.047842,$SFIMU,12,9,205,64,32,2*78"


def _line(t: str, counts=(1, 2, 3, 4, 5, 6)) -> bytes:
    body = "SFIMU," + ",".join(str(c) for c in counts)
    return f"{t},${body}*{_xor(body):02X}".encode()


CATALOGUE = {
    # name: (file bytes, {line: reason} expected from the spec)
    "empty file": (b"", {}),
    "single line": (GOOD + b"\r\n", {}),
    "single line, no line end": (GOOD, {}),
    # cut after a comma: the field that follows is missing (empty), so either reason is true
    "cut mid-line": (GOOD + b"\r\n" + GOOD2[:30], {2: {"malformed", "non_numeric"}}),
    "cut mid-field": (GOOD + b"\r\n" + GOOD2[:32], {2: "malformed"}),
    "cut in the checksum": (GOOD + b"\r\n" + GOOD2[:-1], {2: {"malformed", "checksum"}}),
    "wrong checksum": (GOOD[:-2] + b"46\r\n", {1: "checksum"}),
    "lower-case checksum": (_line("1.0")[:-2] + _line("1.0")[-2:].lower() + b"\n", {}),
    "non-numeric count": (_line("1.0", (1, 2, "x", 4, 5, 6)) + b"\n", {1: "non_numeric"}),
    "empty count": (_line("1.0", (1, 2, "", 4, 5, 6)) + b"\n", {1: "non_numeric"}),
    "huge count": (_line("1.0", (1, 2, 10**30, 4, 5, 6)) + b"\n", {1: "out_of_range"}),
    "count 2^31": (_line("1.0", (1, 2, 2**31, 4, 5, 6)) + b"\n", {1: "out_of_range"}),
    "count 2^31-1": (_line("1.0", (1, 2, 2**31 - 1, -(2**31 - 1), 5, 6)) + b"\n", {}),
    "leading zeros": (_line("1.0", (1, 2, "0000000000000000003", "-007", 5, 6)) + b"\n", {}),
    "huge count then junk": (_line("1.0", (1, 2, "99999999999x", 4, 5, 6)) + b"\n", {1: "non_numeric"}),
    "missing field": (_line("1.0", (1, 2, 3, 4, 5)) + b"\n", {1: "malformed"}),
    "extra field": (_line("1.0", (1, 2, 3, 4, 5, 6, 7)) + b"\n", {1: "malformed"}),
    "NUL byte": (GOOD[:20] + b"\x00" + GOOD[20:] + b"\r\n", {1: "bad_bytes"}),
    "non-UTF-8 byte": (GOOD[:20] + b"\xff" + GOOD[20:] + b"\r\n", {1: "bad_bytes"}),
    "BOM at start": (BOM + GOOD + b"\r\n" + GOOD2 + b"\r\n", {}),
    "BOM mid-file": (GOOD + b"\r\n" + BOM + GOOD2 + b"\r\n", {2: "bad_bytes"}),
    "mixed endings": (GOOD + b"\n" + GOOD2 + b"\r\n", {}),
    "CR only endings": (GOOD + b"\r" + GOOD2 + b"\r", {1: "bad_bytes"}),
    "blank line": (GOOD + b"\r\n\r\n" + GOOD2 + b"\r\n", {2: "empty_line"}),
    "repeated timestamp": (_line("5.0") + b"\n" + _line("5.0") + b"\n", {}),
    "backwards": (_line("5.0") + b"\n" + _line("4.999999") + b"\n", {2: "time_backwards"}),
    "backwards vs last good": (
        _line("5.0") + b"\n" + _line("9.0", (1, 2)) + b"\n" + _line("6.0") + b"\n",
        {2: "malformed"},
    ),
    "dot without integer part": (_line(".5") + b"\n", {1: "bad_timestamp"}),
    "dot without fraction": (_line("5.") + b"\n", {1: "bad_timestamp"}),
    "400-digit timestamp": (_line("9" * 400) + b"\n", {1: "line_too_long"}),
    "line without an end, 1 MB": (b"1" * 10**6, {1: "line_too_long"}),
    "cut first line (truncated timestamp)": (
        _line("506350.900936")
        + b"\n"
        + _line("1426506350.910000")
        + b"\n"
        + _line("1426506350.920000")
        + b"\n",
        {1: "time_jump"},
    ),
    "damaged timestamp mid-file, forward": (
        b"".join(
            _line(t) + b"\n" for t in ("1426506350.0", "1426506350.01", "1926506350.02", "1426506350.03")
        ),
        {3: "time_jump"},
    ),
    "damaged last timestamp": (
        b"".join(_line(t) + b"\n" for t in ("1426506350.0", "1426506350.01", "2426506350.02")),
        {3: "time_jump"},
    ),
    "20-digit timestamp": (_line("1.0000000000000000001") + b"\n" + _line("1.5") + b"\n", {}),
    "long timestamp backwards": (
        _line("100.0") + b"\n" + _line("1.0000000000000000001") + b"\n",
        {2: "time_backwards"},
    ),
    "sign on timestamp": (_line("+5.0") + b"\n", {1: "bad_timestamp"}),
    "binary garbage": (
        bytes(range(256)) * 4,
        {1: "bad_bytes", 2: "bad_bytes", 3: "bad_bytes", 4: "bad_bytes", 5: "bad_bytes"},
    ),
}


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_catalogue(name):
    """Each damage named in the issue, with the reason the spec gives, held to the oracle too."""
    data, want = CATALOGUE[name]
    CASES["catalogue"] += 1
    ref, _ = ref_file(data, ref_sfimu_line)
    assert {i + 1: r.reasons for i, r in enumerate(ref) if not r.good} == {
        k: ({v} if isinstance(v, str) else v) for k, v in want.items()
    }, "the oracle disagrees with the spec's reason"
    check_file("razor", data, read_razor)
    for block in (1, 5, 64):
        check_file("razor", data, read_razor, block_bytes=block)


# regressions: bugs the fuzz suite found in imusim/formats/razor.py (each failed before the fix)


def test_regression_leading_zeros_are_not_out_of_range():
    p = _tmpfile(_line("1.0", (1, 2, "000000000007", 4, 5, 6)) + b"\r\n")
    assert read_razor(p).acc_counts.tolist() == [[1, 2, 7]]


def test_regression_timestamp_needs_integer_part():
    with pytest.raises(FormatError) as ei:
        read_razor(_tmpfile(_line(".5") + b"\r\n"))
    assert ei.value.reason_code == "bad_timestamp"


def test_regression_infinite_timestamp_rejected():
    # (an infinite double takes > 308 digits: such a line is over the line length limit now)
    with pytest.raises(FormatError) as ei:
        read_razor(_tmpfile(_line("9" * 400) + b"\r\n"))
    assert ei.value.reason_code == "line_too_long"


def test_regression_long_timestamp_backwards_across_blocks():
    data = _line("100.0") + b"\r\n" + _line("1.00000000000000000001") + b"\r\n"
    for block in (8, 1 << 20):
        s = read_razor(_tmpfile(data), skip_bad_lines=True, block_bytes=block)
        assert s.t_s.tolist() == [100.0] and s.meta["bad_lines"] == {"time_backwards": 1}


def test_regression_long_timestamp_with_backwards_line_in_block():
    # 4.0 goes back from the first line; 6.0... jumps away from both 5.0 and 5.5 (the spec's
    # neighbour rule): both bad, whichever path parsed the timestamp
    data = b"".join(_line(t) + b"\n" for t in ("5.0", "4.0", "6.00000000000000000001", "5.5"))
    s = read_razor(_tmpfile(data), skip_bad_lines=True)
    assert s.t_s.tolist() == [5.0, 5.5]
    assert s.meta["bad_lines"] == {"time_backwards": 1, "time_jump": 1}


def test_regression_junk_after_huge_count_is_non_numeric():
    with pytest.raises(FormatError) as ei:
        read_razor(_tmpfile(_line("1.0", (1, 2, "99999999999x", 4, 5, 6)) + b"\n"))
    assert ei.value.reason_code == "non_numeric"


def _vn(t="1.000000", q=(0, 0, 0, 1), rest=(0.1, 0.2, 0.3, 0, 0, -9.81, 0.01, 0.02, 0.03)):
    body = "VNQMR," + ",".join(str(v) for v in (*q, *rest))
    return f"{t},${body}*{_xor(body):02X}".encode()


def test_regression_vnqmr_zero_quaternion_is_a_bad_line_not_a_crash():
    # scipy raised ValueError (zero norm quaternion) out of read_vnqmr
    with pytest.raises(FormatError) as ei:
        read_vnqmr(_tmpfile(_vn(q=(0, 0, 0, 0)) + b"\r\n"))
    assert ei.value.reason_code == "bad_quaternion"


def test_regression_vnqmr_bom_and_python_only_numbers():
    s = read_vnqmr(_tmpfile(BOM + _vn() + b"\r\n"))
    assert len(s) == 1  # the BOM used to make line 1 'bad_bytes'
    for tok in ("1_0", "nan", " 5", "inf"):
        with pytest.raises(FormatError) as ei:
            read_vnqmr(_tmpfile(_vn(rest=(tok, 0.2, 0.3, 0, 0, -9.81, 0.01, 0.02, 0.03)) + b"\n"))
        assert ei.value.reason_code in ("non_numeric", "bad_bytes"), tok
    # a '*' in place of a ',' (the course parser's replace('*', ',') would take it)
    line = _vn().replace(b",0.2,", b"*0.2,", 1)
    with pytest.raises(FormatError) as ei:
        read_vnqmr(_tmpfile(_refix_checksum(line) + b"\n"))
    assert ei.value.reason_code == "malformed"


def test_real_recordings_pass_the_oracle():
    """The oracle itself: the four real recordings are clean and its values are the reader's."""
    if not REAL:
        pytest.skip(f"real recordings not found in {razor_data_dir()}")
    for name in REAL_RAZOR_FILES.values():
        p = razor_data_dir() / name
        ref, _ = ref_file(p.read_bytes(), ref_sfimu_line)
        assert all(r.good for r in ref)
        _assert_values("razor", read_razor(p), ref)


@pytest.fixture(scope="module", autouse=True)
def _report_cases():
    yield
    total = sum(CASES.values())
    msg = f"fuzz cases run: {total} ({dict(CASES)}), IMU_FUZZ_EXAMPLES={N_EXAMPLES}"
    print("\n" + msg, file=sys.stderr)
    out = os.environ.get("IMU_FUZZ_REPORT")
    if out:
        Path(out).write_text(json.dumps({"total": total, **CASES}) + "\n")


# ----------------------------------------------------------------------------- every reader, through the command line
#
# Each reader gets a valid seed recording (written by the project's writers or by the reference
# libraries), which is truncated and mutated byte-wise; ``imu-testbench info`` then runs on it in
# this process. The only outcomes accepted: exit 0 with a summary (a correct read), or exit 1
# with exactly one error line that names the file (or the folder holding it) and is not an
# "internal error". Nothing else: no traceback, no other exit code, no foreign exception.

SLOW_EXAMPLES = max(8, N_EXAMPLES // 20)  # readers that start a library per example
FAST_EXAMPLES = max(15, N_EXAMPLES // 8)


def _run_cli(*argv) -> tuple[int, str, str]:
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from imusim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def assert_read_or_one_line_error(
    rc: int, out: str, err: str, named, command: str = "info", ok: str = r"^samples\s+[1-9]"
) -> None:
    """The oracle of the command-line fuzz tests (see the section's comment). ``named``: the
    paths of which the error must name one; ``ok``: what the output of a success shows."""
    errors = [ln for ln in err.splitlines() if ln.startswith(f"imu-testbench {command}: error: ")]
    assert "Traceback" not in err, err
    if rc == 0:
        assert not errors, err
        assert re.search(ok, out, flags=re.M), out
        return
    assert rc == 1, (rc, err)
    assert len(errors) == 1 and err.strip().splitlines()[-1] == errors[0], err
    assert "internal error" not in errors[0], errors[0]
    assert any(str(p) in errors[0] for p in named), (errors[0], [str(p) for p in named])


@st.composite
def mutated(draw, data: bytes, *, keep: int = 0) -> bytes:
    """``data`` damaged 1 to 3 times: cut, bytes flipped, overwritten, inserted, deleted, zeroed,
    a run of bytes duplicated; ``keep`` leading bytes (a magic number) are left alone half the time."""
    lo = keep if draw(st.booleans()) else 0
    for _ in range(draw(st.integers(1, 3))):
        n = len(data)
        if n <= lo:
            break
        i = draw(st.integers(lo, n - 1))
        kind = draw(st.sampled_from(["cut", "flip", "overwrite", "insert", "delete", "zeros", "repeat"]))
        if kind == "cut":
            data = data[:i]
        elif kind == "flip":
            data = data[:i] + bytes([data[i] ^ (1 << draw(st.integers(0, 7)))]) + data[i + 1 :]
        elif kind == "overwrite":
            b = draw(st.binary(min_size=1, max_size=8))
            data = data[:i] + b + data[i + len(b) :]
        elif kind == "insert":
            data = data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i:]
        elif kind == "delete":
            data = data[:i] + data[i + draw(st.integers(1, 64)) :]
        elif kind == "zeros":
            data = data[:i] + bytes(min(draw(st.integers(1, 64)), n - i)) + data[i + 64 :]
        else:
            k = draw(st.integers(1, 64))
            data = data[:i] + data[i : i + k] * 2 + data[i + k :]
    return data


_SEEDS: dict = {}


def _seed(name: str, build):
    if name not in _SEEDS:
        _SEEDS[name] = build()
    return _SEEDS[name]


def _seed_signals(n: int = 40):
    rng = np.random.default_rng(3)
    t_us = 1_700_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000
    acc = rng.normal(0.0, 1.0, (n, 3)) + [0.0, 0.0, 9.81]
    gyro = rng.normal(0.0, 0.2, (n, 3))
    q = rng.normal(size=(n, 4))
    return t_us, acc, gyro, q / np.linalg.norm(q, axis=1, keepdims=True)


def _csv_seed() -> bytes:
    from imusim.core.types import GroundTruth, ImuStream
    from imusim.formats.csv_imu import format_csv

    t_us, acc, gyro, q = _seed_signals()
    stream = ImuStream(t_us / 1e6, acc, gyro)
    return format_csv(stream, GroundTruth(t_us / 1e6, q))


def _razor_ahrs_seed() -> bytes:
    from imusim.formats.razor_ahrs import format_frames

    t_us, acc, gyro, _ = _seed_signals()
    c = np.random.default_rng(4).integers(-300, 300, size=(len(t_us), 9))
    return format_frames(t_us, c[:, :3], c[:, 3:6], c[:, 6:])


def _text_seed(kind: str) -> bytes:
    if kind == "razor":
        lines = REAL[0][:40] if REAL else None
        if lines:
            return b"\r\n".join(lines) + b"\r\n"
        t_us, _, _, _ = _seed_signals()
        c = np.random.default_rng(5).integers(-500, 500, size=(len(t_us), 6))
        return format_lines(t_us / 1e6, c[:, :3], c[:, 3:])
    if kind == "vnqmr":
        t_us, acc, gyro, q = _seed_signals()
        return format_vnqmr(t_us / 1e6, q, np.full((len(t_us), 3), 0.3), acc, gyro).encode("ascii")
    if kind == "razor_ahrs":
        return _razor_ahrs_seed()
    return _csv_seed()


@settings(FUZZ, max_examples=FAST_EXAMPLES)
@given(st.sampled_from(["razor", "vnqmr", "razor_ahrs", "csv"]), st.data())
def test_fuzz_cli_text_readers(kind, data):
    """Razor, VectorNav, Razor AHRS and CSV text, damaged byte-wise, through ``info``."""
    CASES[f"cli_{kind}"] += 1
    seed = _seed(kind, lambda: _text_seed(kind))
    blob = data.draw(mutated(seed))
    p = _tmpfile(blob).with_name("rec.csv" if kind == "csv" else "rec.txt")
    p.write_bytes(blob)
    for lenient in ((), ("--skip-bad-lines",)):
        assert_read_or_one_line_error(*_run_cli("info", p, *lenient), [p])


def _euroc_seed_dir() -> Path:
    import sys as _sys

    _sys.path.insert(0, str(Path(__file__).parent))
    from test_recording_formats import _write_euroc

    t_us, acc, gyro, q = _seed_signals()
    d = Path(tempfile.mkdtemp(prefix="euroc-seed-", dir=_TMP_ROOT))
    n = len(t_us)
    _write_euroc(d, t_us * 1000, gyro, acc, t_us[::2] * 1000 + 1, np.zeros((n, 3)), q[::2], np.zeros((n, 3)))
    return d


@settings(FUZZ, max_examples=FAST_EXAMPLES)
@given(st.sampled_from(["mav0/imu0/data.csv", "mav0/state_groundtruth_estimate0/data.csv"]), st.data())
def test_fuzz_cli_euroc(member, data):
    """A EuRoC folder with its IMU or truth CSV damaged."""
    import shutil

    CASES["cli_euroc"] += 1
    seed = _seed("euroc", _euroc_seed_dir)
    d = Path(tempfile.mkdtemp(prefix="euroc-", dir=_TMP_ROOT)) / "run"
    shutil.copytree(seed, d)
    f = d / member
    f.write_bytes(data.draw(mutated(f.read_bytes())))
    assert_read_or_one_line_error(*_run_cli("info", d), [d])


def _bag_seed_dir(storage: str) -> Path:
    pytest.importorskip("rosbags", reason="rosbags is in the test extras")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    t_us, acc, gyro, q = _seed_signals(20)
    d = Path(tempfile.mkdtemp(prefix=f"bag-seed-{storage}-", dir=_TMP_ROOT)) / "bag"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(d, version=8, storage_plugin=plugin) as w:
        imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        pose = w.add_connection("/truth", "geometry_msgs/msg/PoseStamped", typestore=ts)
        for k, t in enumerate((t_us * 1000).tolist()):
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="imu"
            )
            V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
            msg = T["sensor_msgs/msg/Imu"](
                header=header,
                orientation=Q(x=0.0, y=0.0, z=0.0, w=0.0),
                orientation_covariance=np.array([-1.0] + [0.0] * 8),
                angular_velocity=V(x=gyro[k, 0], y=gyro[k, 1], z=gyro[k, 2]),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V(x=acc[k, 0], y=acc[k, 1], z=acc[k, 2]),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(imu, t, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
            p = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=Q(w=q[k, 0], x=q[k, 1], y=q[k, 2], z=q[k, 3]),
            )
            w.write(
                pose,
                t,
                ts.serialize_cdr(
                    T["geometry_msgs/msg/PoseStamped"](header=header, pose=p), "geometry_msgs/msg/PoseStamped"
                ),
            )
    return d


@settings(FUZZ, max_examples=SLOW_EXAMPLES)
@given(st.sampled_from(["sqlite3", "mcap"]), st.booleans(), st.data())
def test_fuzz_cli_ros2(storage, metadata, data):
    """A ROS 2 bag (sqlite3 or mcap storage) with its storage file or metadata.yaml damaged."""
    import shutil

    CASES["cli_ros2"] += 1
    seed = _seed(f"bag-{storage}", lambda: _bag_seed_dir(storage))
    d = Path(tempfile.mkdtemp(prefix="bag-", dir=_TMP_ROOT)) / "bag"
    shutil.copytree(seed, d)
    f = d / "metadata.yaml" if metadata else next(p for p in d.iterdir() if p.name != "metadata.yaml")
    f.write_bytes(data.draw(mutated(f.read_bytes(), keep=16)))
    assert_read_or_one_line_error(*_run_cli("info", d), [d])


def _ulog_seed() -> bytes:
    import sys as _sys

    _sys.path.insert(0, str(Path(__file__).parent))
    from test_recording_formats import _ulog_bytes

    pytest.importorskip("pyulog", reason="pyulog is in the test extras")
    t_us, acc, gyro, q = _seed_signals()
    q_ned = np.tile([1.0, 0.0, 0.0, 0.0], (4, 1)).astype(np.float32)
    return _ulog_bytes(
        t_us - t_us[0] + 1000,
        gyro.astype(np.float32),
        acc.astype(np.float32),
        t_us[:40:10] - t_us[0] + 1000,
        q_ned,
    )


def _mat_seed() -> bytes:
    import io

    import scipy.io

    t_us, acc, gyro, q = _seed_signals()
    n = len(t_us)
    buf = io.BytesIO()
    scipy.io.savemat(
        buf,
        {
            "imu_gyr": gyro,
            "imu_acc": acc,
            "imu_mag": np.tile([0.0, 20.0, -40.0], (n, 1)),
            "opt_quat": q,
            "opt_pos": np.zeros((n, 3)),
            "sampling_rate": np.array([[285.714]]),
            "movement": np.ones((n, 1), np.uint8),
            "info": "a seed trial",
        },
    )
    return buf.getvalue()


@settings(FUZZ, max_examples=FAST_EXAMPLES)
@given(st.sampled_from(["ulog", "broad"]), st.data())
def test_fuzz_cli_binary_readers(kind, data):
    """A PX4 ULog and a BROAD trial (.mat), damaged byte-wise (the magic kept half the time)."""
    CASES[f"cli_{kind}"] += 1
    seed = _seed(kind, _ulog_seed if kind == "ulog" else _mat_seed)
    p = Path(tempfile.mkdtemp(prefix=f"{kind}-", dir=_TMP_ROOT)) / (
        "log.ulg" if kind == "ulog" else "trial.mat"
    )
    p.write_bytes(data.draw(mutated(seed, keep=16 if kind == "ulog" else 128)))
    assert_read_or_one_line_error(*_run_cli("info", p), [p])


def _dataset_seed_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="ds-seed-", dir=_TMP_ROOT))
    rc, _, err = _run_cli("generate", "pitch55", "--seed", "2", "--duration", "1", "--out", d)
    assert rc == 0, err
    return d


@settings(FUZZ, max_examples=SLOW_EXAMPLES)
@given(st.sampled_from(["truth", "meta"]), st.data())
def test_fuzz_cli_dataset_files(member, data):
    """A generated dataset with its truth CSV (read by ``score``) or its metadata JSON (read by
    ``export``) damaged."""
    import shutil

    CASES[f"cli_dataset_{member}"] += 1
    seed = _seed("dataset", _dataset_seed_dir)
    d = Path(tempfile.mkdtemp(prefix="ds-", dir=_TMP_ROOT)) / "ds"
    shutil.copytree(seed, d)
    f = d / ("pitch55.truth.csv" if member == "truth" else "pitch55.json")
    f.write_bytes(data.draw(mutated(f.read_bytes())))
    if member == "truth":
        result = _run_cli("score", d / "pitch55.txt", "-e", "gyro")
        assert_read_or_one_line_error(*result, [f, d], command="score", ok=r"rmse|RMSE")
    else:
        result = _run_cli("export", f, "--format", "euroc", "--out", d / "out")
        assert_read_or_one_line_error(*result, [f, d], command="export", ok=r"IMU samples")
