"""Units of a recording: the ``--units`` option, each unit checked against its quantity, and the
plausibility checks every read makes (imusim/formats/units.py, imusim/formats/plausibility.py;
docs/conventions.md, "Names and units").

The files are the real recordings (which must read without a warning) and a headed CSV made
from them in ms / g / deg/s: read right with the units given, warned about without.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from imusim.core.errors import UsageError, UserError
from imusim.core.types import GroundTruth, ImuStream
from imusim.formats.plausibility import ImplausibleUnitsWarning, findings
from imusim.formats.recording import read_recording
from imusim.formats.units import parse_units
from helpers.cli import cli

G = 9.80665
CUSTOM = {"time": "ms", "acc": "g", "gyro": "deg/s"}


def _run_cli(*argv):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc, out = cli(*argv)
    return rc, out, err.getvalue()


def _write_custom_csv(path, stream, *, header_units: bool, truth=None):
    """``stream`` as a CSV in ms / g / deg/s; the units in the header or not at all."""
    u = (" [ms]", " [g]", " [deg/s]") if header_units else ("", "", "")
    cols = [f"time{u[0]}"] + [f"a{a}{u[1]}" for a in "xyz"] + [f"g{a}{u[2]}" for a in "xyz"]
    table = [1e3 * stream.t_s, *(stream.acc_m_s2 / G).T, *np.degrees(stream.gyro_rad_s).T]
    if truth is not None:
        cols += ["qw", "qx", "qy", "qz"]
        table += list(truth.q_world_sensor.T)
    rows = np.column_stack(table).tolist()
    path.write_text(",".join(cols) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return path


def _read_quietly(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ImplausibleUnitsWarning)
        return read_recording(path, **kw)


# ------------------------------------------------------------------ the real recordings


def test_real_razor_recordings_raise_no_warning(real_razor_files):
    for path in real_razor_files.values():
        rec = _read_quietly(path)
        assert findings(rec.stream) == []


def test_real_broad_trials_raise_no_warning(broad_dir):
    for path in sorted(broad_dir.glob("*.mat")):
        rec = _read_quietly(path)
        assert findings(rec.stream) == []


# ------------------------------------------------------------------ a CSV in ms / g / deg/s


def test_csv_in_ms_g_deg_s_read_right_with_units_given(tmp_path, real_pitch):
    si = read_recording(real_pitch).stream
    plain = _write_custom_csv(tmp_path / "plain.csv", si, header_units=False)
    headed = _write_custom_csv(tmp_path / "headed.csv", si, header_units=True)
    for rec in (_read_quietly(plain, units=CUSTOM), _read_quietly(headed)):
        # the conversion there and back costs at most a few ulp
        np.testing.assert_allclose(rec.stream.t_s, si.t_s, rtol=1e-15, atol=0)
        np.testing.assert_allclose(rec.stream.acc_m_s2, si.acc_m_s2, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(rec.stream.gyro_rad_s, si.gyro_rad_s, rtol=1e-14, atol=1e-16)


def test_csv_in_ms_g_deg_s_warned_about_without_units(tmp_path, real_pitch):
    si = read_recording(real_pitch).stream
    plain = _write_custom_csv(tmp_path / "plain.csv", si, header_units=False)
    with pytest.warns(ImplausibleUnitsWarning) as caught:
        rec = read_recording(plain)
    assert len(caught) == 1
    text = str(caught[0].message)
    assert text.startswith(str(plain))
    assert "--units time=ms,acc=g,gyro=deg/s" in text and "--strict" in text
    seen = {q: likely for q, _, likely in findings(rec.stream)}
    assert seen == {"time": "ms", "acc": "g", "gyro": "deg/s"}
    with pytest.raises(UserError, match="units look wrong") as exc:
        read_recording(plain, strict=True)
    assert str(plain) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "given, quantity, likely",
    [
        ({"acc": "g", "gyro": "deg/s"}, "time", "ms"),
        ({"time": "ms", "gyro": "deg/s"}, "acc", "g"),
        ({"time": "ms", "acc": "g"}, "gyro", "deg/s"),
    ],
)
def test_each_wrong_unit_is_named_alone(tmp_path, real_pitch, given, quantity, likely):
    si = read_recording(real_pitch).stream
    plain = _write_custom_csv(tmp_path / "plain.csv", si, header_units=False)
    with pytest.warns(ImplausibleUnitsWarning, match=f"--units {quantity}={likely}"):
        rec = read_recording(plain, units=given)
    assert [(q, u) for q, _, u in findings(rec.stream)] == [(quantity, likely)]


def test_time_in_microseconds_is_recognised(tmp_path, real_static):
    si = read_recording(real_static).stream
    k = 500
    rows = np.column_stack([1e6 * (si.t_s[:k] - si.t_s[0]), si.acc_m_s2[:k], si.gyro_rad_s[:k]])
    p = tmp_path / "us.csv"
    p.write_text("t,ax,ay,az,gx,gy,gz\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows.tolist()))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ImplausibleUnitsWarning)
        rec = read_recording(p, units={"time": "us"})
    assert findings(rec.stream) == []
    with pytest.warns(ImplausibleUnitsWarning, match="likely us"):
        read_recording(p)


# ------------------------------------------------------------------ units of the wrong quantity


def test_header_unit_of_another_quantity_is_refused(tmp_path):
    p = tmp_path / "wrong.csv"
    p.write_text("t,ax,ay,az,gx [m/s^2],gy,gz\n0,0,0,9.81,0,0,0\n0.01,0,0,9.81,0,0,0\n")
    with pytest.raises(UserError) as exc:
        read_recording(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}:1: column 'gx [m/s^2]': 'm/s^2' is a unit of acceleration")
    assert "\n" not in msg


def test_option_unit_of_another_quantity_is_refused():
    with pytest.raises(UsageError, match="'deg/s' is a unit of angular rate, not of acceleration"):
        parse_units("acc=deg/s")
    with pytest.raises(UsageError, match="unknown quantity 'speed'"):
        parse_units("speed=m/s")
    with pytest.raises(UsageError, match="not QUANTITY=UNIT"):
        parse_units("ms")
    with pytest.raises(UsageError, match="time given twice"):
        parse_units(["time=ms", "time=s"])
    assert parse_units(["time=ms", "acc=g,gyro=deg/s"]) == CUSTOM


def test_units_for_a_format_that_fixes_its_own_are_refused(real_static):
    with pytest.raises(UserError, match="the razor format fixes its own units"):
        read_recording(real_static, units={"acc": "g"})


# ------------------------------------------------------------------ the command line


def test_info_warns_then_reads_right_with_units(tmp_path, real_pitch):
    si = read_recording(real_pitch).stream
    plain = _write_custom_csv(tmp_path / "plain.csv", si, header_units=False)
    rc, out, err = _run_cli("info", plain, "--json")
    assert rc == 0 and "warning:" in err and "--units time=ms,acc=g,gyro=deg/s" in err
    rc, out, err = _run_cli("info", plain, "--json", "--units", "time=ms,acc=g", "--units", "gyro=deg/s")
    assert rc == 0 and err == ""
    assert f"{len(si)}" in out
    rc, out, err = _run_cli("info", plain, "--strict")
    assert rc == 1 and "error:" in err and "units look wrong" in err
    rc, out, err = _run_cli("info", plain, "--units", "gyro=g")
    assert rc == 2 and "not of angular rate" in err


def test_score_of_a_csv_in_g_is_not_silently_wrong(tmp_path, broad_dir):
    """The issue's case: a headed CSV in ms / g / deg/s declared without units."""
    rec = read_recording(broad_dir / "02_undisturbed_slow_rotation_B.mat")
    # 30 s from the start of the movement phase (before it, the board lies still)
    a = int(np.argmax(rec.truth.valid))
    b = a + int(np.searchsorted(rec.stream.t_s[a:], rec.stream.t_s[a] + 30.0))
    stream = ImuStream(rec.stream.t_s[a:b], rec.stream.acc_m_s2[a:b], rec.stream.gyro_rad_s[a:b])
    truth = GroundTruth(rec.truth.t_s[a:b], rec.truth.q_world_sensor[a:b])
    plain = _write_custom_csv(tmp_path / "plain.csv", stream, header_units=False, truth=truth)
    rc, out_wrong, err = _run_cli("score", plain, "-e", "madgwick", "--json")
    assert rc == 0 and "--units time=ms,acc=g,gyro=deg/s" in err
    rc, _, err = _run_cli("score", plain, "-e", "madgwick", "--strict")
    assert rc == 1 and "units look wrong" in err
    rc, out, err = _run_cli("score", plain, "-e", "madgwick", "--json", "--units", "time=ms,acc=g,gyro=deg/s")
    assert rc == 0 and "units look wrong" not in err
    import json

    right, wrong = json.loads(out), json.loads(out_wrong)
    # read right, madgwick tracks the slow rotation's tilt to a few degrees; read as SI it does not
    assert right["inclination_rmse_deg"] < 10.0 < wrong["inclination_rmse_deg"]
    assert not math.isnan(right["inclination_rmse_deg"])


@pytest.mark.parametrize("profile", ["razor", "ideal"])
def test_a_vibrating_hover_is_not_taken_for_wrong_units(profile):
    """A bad propeller shakes the accelerometer (on the ideal sensor, unfiltered, |acc| swings by
    twice g) without turning it: the window means see gravity and a still gyro, no finding."""
    from imusim.formats.plausibility import findings
    from imusim.pipeline.memory import simulate

    stream, _ = simulate("hover_bad_prop", profile, seed=1, duration_s=20.0)
    assert np.percentile(np.linalg.norm(stream.acc_m_s2, axis=1), 95) > 12.0  # it does vibrate
    assert findings(stream) == []
