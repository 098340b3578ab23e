"""The in-memory run (imusim.pipeline.memory) is, bit for bit, what ``generate`` writes and the
project's readers read back, for every shipped scenario.

Each scenario is cut to 1.5 s (the vibration flights run 16 kHz physics) and generated with the
razor profile; the magnetometer scenarios also with razor9, and two runs in the csv format. The
in-memory stream in the dataset's format must equal the file read by
:func:`imusim.formats.recording.read_with_truth` array by array (values, dtypes, counts); the
sensor model's own stream must format to the very bytes of the samples files, and its truth to
the bytes of ``NAME.truth.csv``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import json

import pytest

from imusim.core.errors import UserError
from imusim.core.paths import scenarios_dir
from imusim.formats.dataset import dataset_paths, format_truth_rows
from imusim.formats.razor import razor_bytes
from imusim.formats.razor_ahrs import stream_frames
from imusim.formats.recording import read_recording, read_with_truth
from imusim.pipeline import memory
from imusim.pipeline.generate import generate
from imusim.sim.scenario import load_scenario

DURATION_S = 1.5
SEED = 3
SCENARIOS = sorted(p.stem for p in scenarios_dir().glob("*.toml"))
CASES = (
    [(name, "razor", "razor") for name in SCENARIOS]
    + [(name, "razor9", "razor") for name in SCENARIOS if name.startswith("mag_")]
    + [("static", "razor", "csv"), ("mag_tumble", "razor9", "csv")]
)
ARRAYS = ("t_s", "acc_m_s2", "gyro_rad_s", "acc_counts", "gyro_counts", "mag_uT")


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def test_every_shipped_scenario_is_covered():
    assert len(SCENARIOS) >= 19
    assert {"hover_vibration", "figure8_vibration", "mag_tumble", "razor_pitch55_twin"} <= set(SCENARIOS)


@pytest.mark.parametrize("name, profile, fmt", CASES)
def test_memory_run_is_what_generate_writes(tmp_path, name, profile, fmt):
    sc = load_scenario(name).with_duration(DURATION_S)
    meta = generate(sc, profile, seed=SEED, out_dir=tmp_path, format=fmt)
    paths = dataset_paths(tmp_path, sc.name)
    rec = read_with_truth(paths[fmt], skip_bad_lines=True)

    as_file = memory.run(sc, profile, seed=SEED, format=fmt)
    for key in ARRAYS:
        assert _same(getattr(rec.stream, key), getattr(as_file.stream, key)), key
    assert len(as_file.stream) == meta["samples"] > 0.9 * DURATION_S * 100

    raw = memory.run(sc, profile, seed=SEED)  # the sensor model's stream, its counts unread
    header, rows = paths["truth"].read_bytes().split(b"\n", 1)
    assert rows == format_truth_rows(raw.truth) == format_truth_rows(as_file.truth)
    assert len(rec.truth) == len(raw.truth)
    assert raw.model.lines_dropped == meta["lines_dropped"]
    np.testing.assert_array_equal(raw.model.acc_turn_on_bias_m_s2, meta["acc_turn_on_bias_m_s2"])
    if fmt == "razor":
        assert paths["razor"].read_bytes() == razor_bytes(raw.stream)
    if profile == "razor9":
        assert raw.stream.mag_uT is not None
        if fmt == "razor":
            assert paths["ahrs"].read_bytes() == stream_frames(raw.stream)
            nine = read_recording(paths["ahrs"]).stream
            assert _same(nine.mag_uT, raw.stream.mag_uT)
            np.testing.assert_array_equal(nine.meta["mag_counts"], raw.stream.meta["mag_counts"])
            # the 9-axis file read back in memory (what a Monte Carlo run of NAME.9dof.txt scores)
            nine_mem = memory.run(sc, profile, seed=SEED, format="razor_ahrs").stream
            for key in ARRAYS:
                assert _same(getattr(nine, key), getattr(nine_mem, key)), key
        else:
            assert _same(rec.stream.mag_uT, raw.stream.mag_uT)


def test_cached_physics_gives_the_same_run():
    """The Monte Carlo's cache changes nothing: a second seed on cached physics equals the
    uncached run, and chunk sizes do not matter."""
    sc = load_scenario("pitch55").with_duration(DURATION_S)
    memory.clear_physics_cache()
    first = memory.run(sc, "razor", seed=1, format="razor", cache_physics=True)
    cached = memory.run(sc, "razor", seed=2, format="razor", cache_physics=True)
    fresh = memory.run(sc, "razor", seed=2, format="razor", chunk_steps=333)
    assert memory.physics(sc, first.model.profile).chunks[0].t_s[0] == 0.0
    for key in ARRAYS:
        assert _same(getattr(cached.stream, key), getattr(fresh.stream, key)), key
    assert format_truth_rows(cached.truth) == format_truth_rows(fresh.truth)
    assert not np.array_equal(first.stream.acc_counts, cached.stream.acc_counts)  # seeds differ


def test_every_in_memory_path_refuses_a_chip_rate_the_physics_cannot_feed():
    """4 kHz physics cannot feed the ADXL345's 3200 Hz internal samples with rotor vibration in
    the band: the scenario's UserError, on generate's path and on the Monte Carlo's and the Kalman
    theory's (which built their sensor model without the vibration band before)."""
    from imusim.analysis.studies import kalman_theory
    from imusim.sensor.profile import load_profile

    base = load_scenario("hover_vibration").with_duration(0.3)
    sc = dataclasses.replace(base, model=dataclasses.replace(base.model, timestep_s=2.5e-4))
    for kwargs in ({}, {"format": "razor", "cache_physics": True}, {"format": "csv"}):
        with pytest.raises(UserError, match="internal_rate_hz") as exc:
            memory.run(sc, "razor", seed=0, **kwargs)
        assert "model.timestep_s" in str(exc.value)
    with pytest.raises(UserError, match="internal_rate_hz"):
        kalman_theory._simulate_in_memory(sc, load_profile("razor"), 0, None)


def test_a_monte_carlo_of_the_9_axis_file_keeps_the_magnetometer(tmp_path):
    """``score NAME.9dof.txt -e vqf9d --runs N``: each run reads back the 9-axis text, so a
    9-axis estimator has its magnetometer (it was refused: the runs were read as NAME.txt)."""
    from helpers.cli import cli

    generate(load_scenario("mag_tumble").with_duration(DURATION_S), "razor9", seed=SEED, out_dir=tmp_path)
    nine = dataset_paths(tmp_path, "mag_tumble")["ahrs"]
    rc, out = cli("score", nine, "-e", "vqf9d", "--runs", "2", "--json")
    assert rc == 0, out
    doc = json.loads(out)
    assert doc["runs"] == 2 and doc["samples"] == "9dof"  # the twin: its 9-axis file read back
