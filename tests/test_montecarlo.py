"""Monte Carlo: N seeds, mean and std of each metric, identical whatever --jobs is."""

from __future__ import annotations

import json

import numpy as np
import pytest

from imusim.analysis.studies import montecarlo as mc
from imusim.formats.dataset import DatasetRef
from helpers.cli import cli, write_white_profile


@pytest.fixture(scope="module")
def noisy_dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("mc")
    prof = write_white_profile(d / "white.toml")
    assert cli("generate", "pitch55", "--profile", prof, "--seed", 7, "--out", d)[0] == 0
    return d / "pitch55.txt", prof


def test_summarise_mean_and_sample_std():
    runs = [
        {"a": 1.0, "b": {"x": 2.0, "y": None}, "s": "k"},
        {"a": 3.0, "b": {"x": 6.0, "y": 1.0}, "s": "k"},
        {"a": 5.0, "b": {"x": 4.0, "y": 2.0}, "s": "k"},
    ]
    mean, std = mc.summarise(runs)
    assert mean["a"] == 3.0 and std["a"] == pytest.approx(np.std([1, 3, 5], ddof=1))
    assert mean["b"]["x"] == 4.0 and std["b"]["x"] == pytest.approx(2.0)
    assert mean["b"]["y"] is None  # missing in one run: no made-up mean
    assert mean["s"] == "k" and std["s"] is None
    one_mean, one_std = mc.summarise(runs[:1])
    assert one_mean["a"] == 1.0 and one_std["a"] is None


def test_one_run_reproduces_the_generated_file(noisy_dataset):
    """simulate(twin, seed) is what generate writes: same counts, same timestamps."""
    from imusim.formats.readers import read_imu_file

    path, prof = noisy_dataset
    stream, truth = mc.simulate(DatasetRef.beside(path).twin(str(prof)), 7)
    ref = read_imu_file(path)
    assert np.array_equal(stream.acc_counts, ref.acc_counts)
    assert np.array_equal(stream.gyro_counts, ref.gyro_counts)
    assert np.array_equal(stream.t_s, ref.t_s)
    assert len(truth) == len(ref)


@pytest.mark.slow
def test_score_runs_identical_for_jobs_1_and_2(noisy_dataset):
    path, prof = noisy_dataset
    base = [
        "score",
        path,
        "-e",
        "kalman",
        "-p",
        "gyro_var=3e-8",
        "-p",
        "acc_var=3e-5",
        "--runs",
        3,
        "--seed",
        11,
        "--profile",
        prof,
        "--json",
    ]
    rc1, out1 = cli(*base, "--jobs", 1)
    rc2, out2 = cli(*base, "--jobs", 2)
    assert rc1 == 0 and rc2 == 0
    assert out1 == out2  # byte-identical
    doc = json.loads(out1)
    assert doc["runs"] == 3 and len(set(doc["seeds"])) == 3
    per = [r["rmse_deg"]["pitch"] for r in doc["per_run"]]
    assert len(set(per)) == 3  # other seeds, other noise
    assert doc["mean"]["rmse_deg"]["pitch"] == pytest.approx(np.mean(per), rel=1e-12)
    assert doc["std"]["rmse_deg"]["pitch"] == pytest.approx(np.std(per, ddof=1), rel=1e-12)


@pytest.mark.slow
def test_sweep_runs_identical_for_jobs_1_and_2(noisy_dataset, tmp_path):
    path, prof = noisy_dataset
    base = [
        "sweep",
        path,
        "-e",
        "kalman",
        "--grid",
        "gyro_var=1e-9:1e-5:5:log",
        "--grid",
        "acc_var=1e-6:1e-3:4:log",
        "--runs",
        2,
        "--seed",
        5,
        "--profile",
        prof,
    ]
    assert cli(*base, "--jobs", 1, "--out", tmp_path / "j1")[0] == 0
    assert cli(*base, "--jobs", 2, "--out", tmp_path / "j2")[0] == 0
    for name in ("sweep.csv", "sweep.json"):
        assert (tmp_path / "j1" / name).read_bytes() == (tmp_path / "j2" / name).read_bytes()
    head = (tmp_path / "j1" / "sweep.csv").read_text().splitlines()[0]
    assert "pitch_rmse_deg_std" in head


def test_runs_need_a_generated_dataset(real_pitch):
    assert cli("score", real_pitch, "-e", "tilt", "--runs", 2)[0] == 1


@pytest.mark.slow
def test_eight_runs_identical_on_process_pool_and_dask(noisy_dataset):
    """Issue 10: a Monte Carlo of 8 runs gives identical metrics on the local process pool and on
    a Dask LocalCluster (each run carries its own seed, nothing depends on the worker)."""
    pytest.importorskip("distributed", reason="dask.distributed not installed (extra 'dask')")
    path, prof = noisy_dataset
    base = [
        "score",
        path,
        "-e",
        "madgwick",
        "--runs",
        8,
        "--seed",
        3,
        "--profile",
        prof,
        "--json",
        "--jobs",
        2,
    ]
    rc_p, out_p = cli(*base, "--executor", "process")
    rc_d, out_d = cli(*base, "--executor", "dask")
    assert rc_p == 0 and rc_d == 0
    assert out_p == out_d
    assert json.loads(out_p)["runs"] == 8


def test_physics_cache_tells_modified_scenarios_apart():
    """Regression: the per-process physics cache was keyed on the scenario's path, duration and
    keyframes only, so a Scenario with other model settings (here gravity) reused the physics
    of the file's own settings. The key is now the whole scenario value."""
    from imusim.pipeline import memory
    from imusim.sensor.profile import load_profile
    from imusim.sim.model import ModelSettings
    from imusim.sim.scenario import load_scenario

    ideal = load_profile("ideal")
    plain = load_scenario("static").with_duration(0.2)
    heavy = load_scenario("static").with_duration(0.2)
    heavy.model = ModelSettings(gravity_m_s2=(0.0, 0.0, -9.5))
    a = memory.physics(plain, ideal).chunks
    b = memory.physics(heavy, ideal).chunks
    np.testing.assert_allclose(a[0].acc_m_s2[:, 2], 9.81, atol=1e-6)
    np.testing.assert_allclose(b[0].acc_m_s2[:, 2], 9.5, atol=1e-6)
    # an equal value (another object) is a hit; a third scenario pushes the oldest out
    assert memory.physics(load_scenario("static").with_duration(0.2), ideal).chunks is a
    for k in range(memory.PHYSICS_CACHE_SIZE):
        memory.physics(plain.with_duration(0.1 + 0.01 * k), ideal)
    assert memory.physics(plain, ideal).chunks is not a


def test_unreadable_recorded_seed_falls_back_to_zero(tmp_path):
    """A metadata seed that is null or not a number is 'none readable': seed 0, not a crash."""
    ref = DatasetRef.beside(tmp_path / "x.txt")
    assert mc.base_seed(ref, None) == 0  # no metadata at all
    for value in (None, "abc", [1]):
        (tmp_path / "x.json").write_text(json.dumps({"seed": value}))
        assert mc.base_seed(DatasetRef.beside(tmp_path / "x.txt"), None) == 0
    (tmp_path / "x.json").write_text(json.dumps({"seed": 9}))
    ref = DatasetRef.beside(tmp_path / "x.txt")
    assert mc.base_seed(ref, None) == 9
    assert mc.base_seed(ref, 4) == 4
    (tmp_path / "x.json").write_text("{not json")
    assert mc.base_seed(DatasetRef.beside(tmp_path / "x.txt"), None) == 0


def test_plan_runs_checks_the_dataset_before_any_run(noisy_dataset, real_pitch):
    """The plan names the twin (the profile given), the base seed recorded and one seed per
    run; a real recording (no metadata) cannot be run again."""
    from imusim.core.errors import UserError
    from imusim.core.executors import seeds_for_runs

    path, prof = noisy_dataset
    plan = mc.plan_runs(DatasetRef.beside(path), 3, profile=prof)
    assert plan.twin.profile == str(prof) and plan.base_seed == 7
    assert plan.seeds == list(seeds_for_runs(7, 3)) and plan.runs == 3
    with pytest.raises(UserError, match="real recordings cannot be run again"):
        mc.plan_runs(DatasetRef.beside(real_pitch), 2)
    with pytest.raises(UserError, match="--runs"):
        mc.plan_runs(DatasetRef.beside(path), 0)


def test_generate_runs_byte_identical_for_jobs_1_and_2(tmp_path):
    """``generate --runs``: the same files, byte for byte, in this process and on a pool of 2
    (which starts its forkserver before the command's own imports, and where this process runs
    some runs itself while the workers start); each run's seed is its own."""
    base = ["generate", "pitch55", "--profile", "razor", "--duration", "3", "--runs", 5, "--seed", 4]
    out = {}
    for jobs in (1, 2):
        assert cli(*base, "--jobs", jobs, "--out", tmp_path / f"j{jobs}")[0] == 0
        out[jobs] = {p.name: p.read_bytes() for p in sorted((tmp_path / f"j{jobs}").iterdir())}
    assert sorted(out[1]) == sorted(out[2])
    assert len([n for n in out[1] if n.endswith(".txt")]) == 5
    assert out[1] == out[2]
    texts = [out[1][f"pitch55_run{i:03d}.txt"] for i in range(5)]
    assert len(set(texts)) == 5  # five seeds, five different noise draws
