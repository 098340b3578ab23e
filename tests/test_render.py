"""render / view: poses for drawing come from the physics exactly; offscreen frames and videos."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from imusim.cli import main
from imusim.core.errors import UserError
from imusim.sim.model import build_model
from imusim.core.paths import scenarios_dir
from imusim.viz.render import RenderRequest, airframe_qpos, gl_backend_available, render, resolve_source
from imusim.sim.scenario import load_scenario
from imusim.sim.simulate import run_all

MOUNTED_HOVER = """
kind = "flight"
description = "hover test with a rotated, offset IMU"
duration_s = 2.5
[model]
imu_offset_m = [0.03, -0.02, 0.01]
imu_rotation_deg = [10.0, 20.0, 30.0]
[[segment]]
type = "move"
until_s = 2.5
pos_m = [0.2, 0.1, 0.8]
"""


@pytest.fixture(scope="module")
def gl():
    backend = gl_backend_available()
    if backend is None:
        pytest.skip(
            "no OpenGL backend for offscreen rendering (MUJOCO_GL=egl needs libegl1 and "
            "libgl1, MUJOCO_GL=osmesa needs libosmesa6)"
        )
    return backend


def test_flight_pose_reproduces_the_imu_site_exactly(tmp_path):
    """The airframe pose rebuilt from the IMU's framepos/framequat, put back into the model,
    gives the same IMU site pose: the drawing shows what the IMU measured."""
    path = tmp_path / "mounted_hover.toml"
    path.write_text(MOUNTED_HOVER)
    sc = load_scenario(path)
    times = np.array([0.0, 0.5, 1.25, 2.5])
    qpos, t_rows = airframe_qpos(sc, times)
    np.testing.assert_array_equal(t_rows, times)
    chunk, _ = run_all(sc)
    model = build_model("flight", sc.model)
    data = mujoco.MjData(model)
    site = model.site("imu").id
    for q, t in zip(qpos, times):
        k = int(round(t / chunk.dt_s))
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site_xpos[site], chunk.pos_world_m[k], atol=1e-12)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[site])
        assert abs(abs(quat @ chunk.q_world_sensor[k]) - 1) < 1e-12
    assert qpos[-1, 2] > 0.5  # climbed: the frames are not all at rest


def test_stand_pose_is_the_gimbal_angles():
    sc = load_scenario("pitch55").with_duration(4.0)
    qpos, _ = airframe_qpos(sc, np.array([0.0, 4.0]))
    chunk, extras = run_all(sc)
    np.testing.assert_array_equal(qpos[1], [extras["q_yaw"][-1], extras["q_pitch"][-1], extras["q_roll"][-1]])
    assert np.degrees(qpos[1, 1]) < -30  # nose down at 4 s


def test_dataset_source_reruns_its_scenario(tmp_path):
    sc = load_scenario("pitch55")
    meta = {
        "scenario": {
            "name": "pitch55",
            "file": "pitch55.toml",
            "duration_s": 2.0,
            "model": sc.model.as_dict(),
        },
        "profile": "ideal",
        "seed": 0,
    }
    for suffix in (".txt", ".truth.csv"):
        (tmp_path / f"run{suffix}").write_text("")
    (tmp_path / "run.json").write_text(json.dumps(meta))
    got = resolve_source(str(tmp_path / "run.txt"))
    assert got.name == "pitch55" and got.duration_s == 2.0
    meta["scenario"]["model"]["timestep_s"] = 0.002
    (tmp_path / "run.json").write_text(json.dumps(meta))
    with pytest.raises(UserError, match="scenario.model"):
        resolve_source(str(tmp_path / "run.json"))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--out", "x.gif"], "a video needs one of .mp4"),
        (["--out", "x.mp4", "--frame", "1"], "--frame writes a PNG"),
        (["--out", "x.mp4", "--width", "641"], "--width must be an even number"),
        (["--out", "x.mp4", "--fps", "0"], "--fps must be in"),
    ],
)
def test_bad_options_are_user_errors(args, message, capsys):
    assert main(["render", "pitch55", *args]) == 1
    assert message in capsys.readouterr().err


def test_no_backend_is_a_clear_user_error(monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    req = RenderRequest("pitch55", str(tmp_path / "f.png"), frame_t_s=0.0, width=64, height=48)
    with pytest.raises(UserError, match="no OpenGL backend works .*glfw: "):
        render(req, backends=("glfw",))
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(UserError, match="MUJOCO_GL='vulkan' is not an OpenGL backend"):
        render(req)


def test_view_without_screen_says_so(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "flip"]) == 1
    assert "no screen" in capsys.readouterr().err


@pytest.mark.slow
def test_frame_png(gl, tmp_path, capsys):
    import matplotlib.image

    out = tmp_path / "pitched.png"
    assert (
        main(["render", "pitch55", "--frame", "4.5", "--out", str(out), "--width", "160", "--height", "120"])
        == 0
    )
    img = matplotlib.image.imread(out)
    assert img.shape[:2] == (120, 160)
    assert img.std() > 0.05  # not a blank image
    assert main(["render", "pitch55", "--frame", "99", "--out", str(out)]) == 1
    assert "after the end of the run" in capsys.readouterr().err


@pytest.mark.slow
def test_video_has_one_frame_per_tick_and_shows_the_motion(gl, tmp_path):
    imageio = pytest.importorskip(
        "imageio.v2",
        reason="imageio not installed (optional extra 'video': pip install 'imu-testbench[video]')",
    )
    pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg not installed (extra 'video')")
    out = tmp_path / "run.mp4"
    assert (
        main(
            [
                "render",
                "pitch55",
                "--duration",
                "5",
                "--fps",
                "1",
                "--out",
                str(out),
                "--width",
                "96",
                "--height",
                "64",
            ]
        )
        == 0
    )
    with imageio.get_reader(out, format="FFMPEG") as reader:
        frames = [np.asarray(f, dtype=float) for f in reader]
    assert len(frames) == 6 and frames[0].shape == (64, 96, 3)
    # level at 0-1 s, nose down by 5 s: the first two frames agree, the last differs
    assert np.abs(frames[1] - frames[0]).mean() < 0.3
    assert np.abs(frames[5] - frames[0]).mean() > 1.0


def test_shipped_flip_exists_for_the_report():
    assert (scenarios_dir() / "flip.toml").is_file()
