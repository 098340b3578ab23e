"""Flight health (imusim.sim.health): plans the quadrotor cannot fly are flagged with numbers from
the physics, the shipped flights pass, ``generate`` records, warns and (``--strict``) refuses."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from imusim.cli import main
from imusim.core.errors import UserError
from imusim.sim.health import HealthLimits
from imusim.sim.scenario import list_scenarios, load_scenario
from imusim.sim.simulate import Simulation

TILT_MAX_DEG = 40.0
T_ROLL_S = 2.5  # the drift scenario's 40 deg roll
SETTLE_S = 0.5  # an attitude step settles within this (test_scenarios, attitude_steps)

# The issue's failure: an attitude segment (horizontal position free) long enough to carry the
# quadrotor far away, then a position hold that has to fly it back at the tilt limit.
DRIFT = f"""kind = "flight"
description = "take off to 2 m; roll 40 deg for {T_ROLL_S} s (flies off sideways); hold"
duration_s = 16.0

[[segment]]
type = "move"
until_s = 3.0
pos_m = [0.0, 0.0, 2.0]

[[segment]]
type = "attitude"
until_s = {3.0 + T_ROLL_S}
roll_deg = {TILT_MAX_DEG}

[[segment]]
type = "hold"
until_s = 16.0
"""


def _fly(scenario) -> Simulation:
    sim = Simulation(scenario)
    for _ in sim.sensordata_blocks():
        pass
    return sim


def _g(scenario) -> float:
    return float(np.linalg.norm(scenario.model.gravity_m_s2))


@pytest.fixture(scope="module")
def drift_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("drift") / "drift.toml"
    p.write_text(DRIFT)
    return p


@pytest.fixture(scope="module")
def drift_health(drift_path):
    sc = load_scenario(drift_path)
    return sc, _fly(sc).flight_health()


def _files(folder):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


# ------------------------------------------------------------------ the physics


@pytest.mark.slow
def test_shipped_flights_pass_their_health_limits():
    flights = [p.stem for p in list_scenarios() if load_scenario(p.stem).kind == "flight"]
    assert len(flights) >= 10
    for name in flights:
        sc = load_scenario(name)
        health = _fly(sc).flight_health()
        assert health.problems(sc.health_limits) == [], name
        assert health.ticks == round(sc.duration_s * sc.controller_rate_hz) + 1


def test_the_attitude_drift_of_the_issue_is_flagged(drift_health):
    sc, h = drift_health
    # Rolled by theta with the altitude held, the horizontal acceleration is g tan(theta); after
    # the step settles it acts for T - settle, giving speed v and distance v^2 / (2 a). The hold
    # may decelerate at most g tan(40 deg) (the tilt limit): another v^2 / (2 a) before it stops.
    a = _g(sc) * math.tan(math.radians(TILT_MAX_DEG))
    v = a * (T_ROLL_S - SETTLE_S)
    assert h.position_error_max_m >= v**2 / a
    # While it still moves away, position and velocity errors both point back (the demand is at
    # least kp |e| >> a): the tilt stays clipped for at least the stopping time v / a.
    assert h.longest_saturated_s >= v / a
    assert h.tilt_clipped_s >= h.longest_saturated_s - h.motor_at_limit_s
    names = [p.name for p in h.problems(sc.health_limits)]
    assert names[:2] == ["longest_saturated_s", "position_error_max_m"]
    assert load_scenario(sc.path).health_limits == HealthLimits()  # valid: 'scenarios' says ok


def test_a_move_asking_more_than_the_tilt_limit_gives_saturates(tmp_path):
    # Horizontal acceleration at the tilt limit with the altitude held: g tan(40 deg) = 8.23
    # m/s^2. A min-jerk move of d in T peaks at 5.7735 d / T^2; one asking 12 m/s^2 cannot be
    # followed. The scenario checks refuse such a move (4 m/s^2), so it is set after loading.
    p = tmp_path / "fast.toml"
    p.write_text(
        'kind = "flight"\nduration_s = 12.0\n'
        '[[segment]]\ntype = "move"\nuntil_s = 3.0\npos_m = [0.0, 0.0, 2.0]\n'
        '[[segment]]\ntype = "hold"\nuntil_s = 4.0\n'
        '[[segment]]\ntype = "hold"\nuntil_s = 12.0\n'
    )
    sc = load_scenario(p)
    t_move = 2.0
    dist = 12.0 * t_move**2 / 5.7735
    hold = sc.segments[2]
    move = replace(hold, type="move", t_end_s=4.0 + t_move, pos_m=np.array([dist, 0.0, 2.0]), yaw_rad=0.0)
    sc = replace(
        sc, segments=[*sc.segments[:2], move, replace(hold, t_start_s=4.0 + t_move, pos_m=move.pos_m)]
    )
    sim = _fly(sc)
    h = sim.flight_health()
    a_max = _g(sc) * math.tan(math.radians(TILT_MAX_DEG))
    assert a_max == pytest.approx(8.23, abs=0.005)
    t = np.arange(0.0, sc.duration_s, 0.002)
    acc = sim.plan.reference(t)[:, 7:9]
    a_h = np.hypot(acc[:, 0], acc[:, 1])
    assert a_h.max() == pytest.approx(12.0, rel=1e-3)
    over_s = np.count_nonzero(a_h > a_max) * 0.002
    # where the plan alone asks more than the limit, the tilt must be clipped (the lag that
    # builds up only adds to the demand)
    assert h.tilt_clipped_s >= over_s > 0.5
    assert h.longest_saturated_s > sc.health_limits.max_saturated_s
    assert "longest_saturated_s" in [p.name for p in h.problems(sc.health_limits)]


def test_python_fallback_stepper_gathers_the_same_health(drift_path, drift_health, monkeypatch):
    import imusim.sim.stepper as stepper

    sc = load_scenario(drift_path).with_duration(9.0)
    native = _fly(sc).health_totals
    monkeypatch.setattr(stepper, "NATIVE", False)
    np.testing.assert_array_equal(_fly(sc).health_totals, native)


def test_chunking_does_not_change_the_health(drift_path):
    sc = load_scenario(drift_path).with_duration(9.0)
    whole = _fly(sc).flight_health()
    sim = Simulation(sc, chunk_steps=777)
    for _ in sim.sensordata_blocks():
        pass
    assert sim.flight_health() == whole


# ------------------------------------------------------------------ scenario settings


def test_health_limits_are_a_scenario_setting(tmp_path, drift_health):
    _, h = drift_health
    p = tmp_path / "drift_allowed.toml"
    p.write_text(DRIFT + "\n[health]\nmax_saturated_s = 10.0\nmax_position_error_m = 100.0\n")
    sc = load_scenario(p)
    assert sc.health_limits == HealthLimits(max_saturated_s=10.0, max_position_error_m=100.0)
    assert h.problems(sc.health_limits) == []


@pytest.mark.parametrize(
    "table, key",
    [("max_saturated_s = -1.0", "health.max_saturated_s"), ("max_saturated = 1.0", "health.max_saturated")],
)
def test_bad_health_limits_name_the_key(tmp_path, table, key):
    p = tmp_path / "bad.toml"
    p.write_text(DRIFT + f"\n[health]\n{table}\n")
    with pytest.raises(UserError) as info:
        load_scenario(p)
    assert key in str(info.value) and "bad.toml" in str(info.value)


# ------------------------------------------------------------------ generate


def test_generate_records_and_warns(drift_path, drift_health, tmp_path, capsys):
    _, h = drift_health
    out = tmp_path / "out"
    assert main(["generate", str(drift_path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: scenario 'drift'" in err
    assert f"longest_saturated_s = {h.longest_saturated_s:.3g} s > limit 0.5 s" in err
    assert f"position_error_max_m = {h.position_error_max_m:.3g} m > limit 3 m" in err
    doc = json.loads((out / "drift.json").read_text())["flight_health"]
    assert doc["ok"] is False and len(doc["problems"]) == 2
    assert doc["limits"] == HealthLimits().as_dict()
    assert doc["position_error_max_m"] == h.position_error_max_m
    assert doc["longest_saturated_s"] == h.longest_saturated_s
    numbers = [v for v in doc.values() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    assert len(numbers) == 12 and all(math.isfinite(v) for v in numbers)


def test_strict_fails_and_leaves_no_dataset(drift_path, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", str(drift_path), "--out", str(out), "--strict"]) == 1
    err = capsys.readouterr().err
    assert "error:" in err and "drift.toml" in err and "longest_saturated_s" in err
    assert "nothing was written" in err and "Traceback" not in err
    assert _files(out) == []
    # an existing dataset of that name is not replaced by a failing strict run either
    assert main(["generate", str(drift_path), "--out", str(out)]) == 0
    before = {n: (out / n).read_bytes() for n in _files(out)}
    assert main(["generate", str(drift_path), "--out", str(out), "--strict", "--force"]) == 1
    assert {n: (out / n).read_bytes() for n in _files(out)} == before


def test_strict_passes_a_healthy_flight_and_stands_have_no_flight_health(tmp_path):
    out = tmp_path / "out"
    assert main(["generate", "hover", "--duration", "4", "--out", str(out), "--strict"]) == 0
    assert json.loads((out / "hover.json").read_text())["flight_health"]["ok"] is True
    assert main(["generate", "static", "--duration", "1", "--out", str(out), "--strict"]) == 0
    assert "flight_health" not in json.loads((out / "static.json").read_text())


@pytest.mark.slow
def test_monte_carlo_runs_carry_health_and_the_warning_summarises(drift_path, tmp_path, capsys):
    base = ["generate", str(drift_path), "--duration", "9", "--runs", "2"]
    assert main(base + ["--out", str(tmp_path / "j1"), "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning:") == 1 and "(2 of 2 runs)" in err
    assert main(base + ["--out", str(tmp_path / "j2"), "--jobs", "2"]) == 0
    for i in range(2):
        name = f"drift_run{i:03d}.json"
        j1, j2 = (tmp_path / "j1" / name).read_bytes(), (tmp_path / "j2" / name).read_bytes()
        assert j1 == j2
        assert json.loads(j1)["flight_health"]["ok"] is False
    assert main(base + ["--out", str(tmp_path / "s"), "--strict"]) == 1
    assert _files(tmp_path / "s") == []


def test_scenarios_says_ok_means_valid(drift_path, capsys):
    assert main(["scenarios", str(drift_path)]) == 0
    assert "ok (valid; flight health is checked by generate)" in capsys.readouterr().out


def test_python_api_generate_is_strict_on_request(drift_path, tmp_path):
    import imusim.api as im

    ds = im.generate(drift_path, out_dir=tmp_path / "a", duration_s=9.0)
    assert ds.meta["flight_health"]["ok"] is False
    with pytest.raises(UserError, match="longest_saturated_s"):
        im.generate(drift_path, out_dir=tmp_path / "b", duration_s=9.0, strict=True)
    assert _files(tmp_path / "b") == []
