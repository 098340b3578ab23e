"""The one rule for a dataset's files, scenario, profile and truth (imusim.formats.dataset.DatasetRef),
as every command uses it: a dataset generated with a custom profile FILE is found again by
``score --runs``, ``sweep`` (with and without --runs) and ``export`` alike."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from imusim.analysis.studies.sweep import theoretical_optimum
from imusim.core.errors import UserError
from imusim.core.paths import profiles_dir
from imusim.formats.dataset import DatasetRef, dataset_name
from imusim.sensor.profile import load_profile
from helpers.cli import cli

GRID = ["-e", "kalman", "--grid", "gyro_var=1e-8:1e-4:3:log", "--grid", "acc_var=1e-5:1e-2:3:log"]


@pytest.fixture(scope="module")
def custom(tmp_path_factory):
    """pitch55 (3 s) generated with a copy of the razor profile named mpu6050, in its own file."""
    d = tmp_path_factory.mktemp("custom")
    text = (profiles_dir() / "razor.toml").read_text()
    lines = [('name = "mpu6050"' if line.startswith("name") else line) for line in text.splitlines()]
    assert 'name = "mpu6050"' in lines
    prof = d / "profiles" / "mpu6050.toml"
    prof.parent.mkdir()
    prof.write_text("\n".join(lines) + "\n")
    assert load_profile(prof).name == "mpu6050"
    assert (
        cli("generate", "pitch55", "--profile", prof, "--seed", 3, "--duration", 3, "--out", d / "data")[0]
        == 0
    )
    return d / "data" / "pitch55.txt", prof


def test_names_and_paths():
    for f in ("d/x.txt", "d/x.json", "d/x.truth.csv"):
        ref = DatasetRef.beside(f)
        assert (ref.name, ref.imu_path, ref.truth_path, ref.meta_path) == (
            "x",
            Path("d/x.txt"),
            Path("d/x.truth.csv"),
            Path("d/x.json"),
        )
    vn = DatasetRef.beside("d/rec.vn.csv")  # another format holds its own samples
    assert (vn.name, vn.imu_path, vn.truth_path) == (
        "rec.vn",
        Path("d/rec.vn.csv"),
        Path("d/rec.vn.truth.csv"),
    )
    assert dataset_name("d/plain") == "plain"
    with pytest.raises(UserError, match="NAME.txt, NAME.imu.csv or NAME.json"):
        DatasetRef.open("d/rec.vn.csv")


@pytest.mark.slow
def test_custom_profile_file_is_found_by_every_command(custom, tmp_path):
    data, prof = custom
    ref = DatasetRef.beside(data)
    assert ref.meta_value("profile") == "mpu6050"  # not a shipped name: only the file finds it
    assert ref.profile_source() == str(prof.resolve())
    assert ref.load_profile().name == "mpu6050"
    expected = theoretical_optimum(load_profile(prof), "pitch")

    # sweep without --runs: the theoretical optimum from the dataset's own profile
    rc, text = cli("sweep", data, *GRID, "--out", tmp_path / "sw")
    assert rc == 0 and "theory (mpu6050, pitch)" in text
    doc = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert doc["theory"]["gyro_var_rad2_s"] == pytest.approx(expected["gyro_var_rad2_s"], rel=1e-12)
    assert doc["theory"]["acc_var_rad2"] == pytest.approx(expected["acc_var_rad2"], rel=1e-12)

    # sweep --runs and score --runs: the same twin, the same profile file
    rc, _ = cli("sweep", data, *GRID, "--runs", 2, "--jobs", 1, "--out", tmp_path / "swr")
    assert rc == 0
    doc = json.loads((tmp_path / "swr" / "sweep.json").read_text())
    assert doc["source"]["profile"] == str(prof.resolve())
    rc, text = cli("score", data, "-e", "tilt", "--runs", 2, "--jobs", 1, "--json")
    assert rc == 0 and json.loads(text)["profile"] == str(prof.resolve())

    # export: the noise values of the dataset's own profile
    rc, _ = cli("export", data.with_suffix(".json"), "--format", "euroc", "--out", tmp_path / "ex")
    assert rc == 0
    info = json.loads((tmp_path / "ex" / "export_info.json").read_text())
    assert info["source"]["profile"] == "mpu6050"


def test_profile_file_gone_needs_profile_again(custom, tmp_path):
    """Without the recorded file the recorded name is all there is: a clear error that says
    how to give the profile again."""
    data, prof = custom
    copy = tmp_path / "data"
    shutil.copytree(data.parent, copy)
    meta = json.loads((copy / "pitch55.json").read_text())
    meta["profile_path"] = str(tmp_path / "gone.toml")
    (copy / "pitch55.json").write_text(json.dumps(meta))
    ref = DatasetRef.beside(copy / "pitch55.txt")
    with pytest.raises(UserError, match="--profile FILE"):
        ref.load_profile()
    assert ref.load_profile(prof).name == "mpu6050"
    rc, _ = cli("sweep", copy / "pitch55.txt", *GRID, "--profile", prof, "--out", tmp_path / "s")
    assert rc == 0


def test_scenario_beside_the_dataset_first_and_model_checked(custom, tmp_path):
    """The scenario file beside the dataset wins over the recorded path and the shipped name;
    one whose model settings differ from the recorded ones is refused."""
    data, _ = custom
    copy = tmp_path / "data"
    shutil.copytree(data.parent, copy)
    ref = DatasetRef.beside(copy / "pitch55.txt")
    meta = ref.meta
    assert ref.scenario_source() == meta["scenario"]["path"]  # nothing beside: the recorded file
    beside = copy / meta["scenario"]["file"]
    shutil.copy(meta["scenario"]["path"], beside)
    ref = DatasetRef.beside(copy / "pitch55.txt")
    assert ref.scenario_source() == str(beside)
    assert ref.twin().scenario == str(beside)
    assert ref.load_scenario().duration_s == pytest.approx(3.0)
    beside.write_text(beside.read_text() + "\n[model]\ngravity_m_s2 = [0.0, 0.0, -9.5]\n")
    with pytest.raises(UserError, match="model settings"):
        DatasetRef.beside(copy / "pitch55.txt").twin()
