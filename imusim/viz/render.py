"""Offscreen MuJoCo rendering of a run: a video (mp4) or one frame (PNG), on a machine without a
screen.

The run is re-simulated from its scenario (the physics is deterministic; the sensor profile and
seed do not change it), and the frames are drawn with :class:`mujoco.Renderer` from the poses the
simulator reports: for a flight the IMU site's ``framepos``/``framequat`` give the airframe's pose
(the site's fixed placement on the airframe removed), for the stand the gimbal's joint angles.
The camera follows the quadrotor (it looks at the airframe's centre from a fixed direction and
distance). A checker floor, a sky gradient and, for the stand, a floor below the post are added
to the rendering copy of the model only, so that motion is visible.

OpenGL backends: MuJoCo picks its backend from ``MUJOCO_GL`` once, when ``mujoco`` is first
imported, and this process has imported it already. So the drawing runs in a child Python process
(``python -m imusim.viz.render REQUEST_JSON RESULT_FILE``) with ``MUJOCO_GL=egl``, then, if EGL
cannot make a context, ``MUJOCO_GL=osmesa`` (Debian: ``libosmesa6``). A ``MUJOCO_GL`` set by the
user is the only backend tried. When none works the error says what each backend reported. The
child writes its result as JSON to ``RESULT_FILE``, a temporary file the parent made and reads
back (library code does not print).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from imusim.core.atomic import check_replaceable, create_temp_dir, publish
from imusim.core.errors import UserError
from imusim.core.rotations import matrix_from_quat, quat_from_matrix

BACKENDS = ("egl", "osmesa")
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")
_GL_FAILED = 3
MAX_SIZE = 4096


@dataclass
class RenderRequest:
    """What to render.

    Attributes
    ----------
    source : str
        Scenario name or ``.toml`` path, or a dataset's ``NAME.txt`` / ``NAME.json`` (its
        scenario and duration are re-run).
    out : str
        ``.mp4`` (or ``.mkv``, ``.mov``, ``.avi``) for a video; ``.png`` with ``frame_t_s``.
    fps : float
        Video frame rate [1/s]; frames at ``k / fps`` of simulated time (real-time playback).
    width, height : int
        Image size [pixels], even (the video codec's yuv420p needs it).
    frame_t_s : float or None
        Render only the instant ``t`` [s] to a PNG.
    distance_m : float or None
        Camera distance from the airframe [m] (default 1.3 flight, 1.6 stand).
    azimuth_deg, elevation_deg : float
        Camera direction (MuJoCo convention: azimuth 90 looks along +y, the nose at zero yaw).
    duration_s : float or None
        Simulated seconds (default: the scenario's or dataset's).
    """

    source: str
    out: str
    fps: float = 30.0
    width: int = 640
    height: int = 480
    frame_t_s: float | None = None
    distance_m: float | None = None
    azimuth_deg: float = 60.0
    elevation_deg: float = -15.0
    duration_s: float | None = None

    def check(self) -> None:
        """Raise :class:`UserError` for values no rendering can use."""
        out = Path(self.out)
        if self.frame_t_s is not None:
            if out.suffix.lower() != ".png":
                raise UserError("--frame writes a PNG: give --out FILE.png", path=out)
            if not (np.isfinite(self.frame_t_s) and self.frame_t_s >= 0):
                raise UserError(f"--frame must be a time >= 0 s, got {self.frame_t_s}")
        elif out.suffix.lower() not in VIDEO_SUFFIXES:
            raise UserError(
                f"a video needs one of {', '.join(VIDEO_SUFFIXES)} (or --frame T with a .png)", path=out
            )
        if not (np.isfinite(self.fps) and 0 < self.fps <= 240):
            raise UserError(f"--fps must be in (0, 240], got {self.fps}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (16 <= v <= MAX_SIZE and v % 2 == 0):
                raise UserError(f"--{name} must be an even number of pixels in 16..{MAX_SIZE}, got {v}")
        if self.distance_m is not None and not (0.1 <= self.distance_m <= 100):
            raise UserError(f"--distance must be in 0.1..100 m, got {self.distance_m}")
        if self.duration_s is not None and not (self.duration_s > 0):
            raise UserError(f"--duration must be > 0 s, got {self.duration_s}")


# ----------------------------------------------------------------------------- parent side


def render(request: RenderRequest, *, backends: tuple[str, ...] | None = None) -> dict:
    """Render ``request`` in a child process, trying the OpenGL backends in turn.

    Parameters
    ----------
    request : RenderRequest
    backends : tuple of str, optional
        Backends to try in order; default ``MUJOCO_GL`` if set, else ``('egl', 'osmesa')``.

    Returns
    -------
    dict
        ``out``, ``frames``, ``backend``, ``t_s`` (first and last frame time), ``scenario``.

    Raises
    ------
    UserError
        Bad request, unknown scenario or dataset, no working OpenGL backend, missing
        imageio/ffmpeg for a video.
    """
    request.check()
    scenario = resolve_source(request.source, request.duration_s)  # errors before any GL work
    if request.frame_t_s is not None and request.frame_t_s > scenario.duration_s:
        raise UserError(
            f"--frame {request.frame_t_s:g} s is after the end of the run ({scenario.duration_s:g} s)"
        )
    if backends is None:
        backends = _backends_to_try()
    failures = []
    for backend in backends:
        proc, result = _run_child(json.dumps(asdict(request)), backend)
        if proc.returncode == 0 and result is not None:
            return result
        if result is not None and result.get("error") == "user":
            raise UserError(result["message"])
        if proc.returncode == _GL_FAILED and result is not None:
            failures.append(f"{backend}: {result['message']}")
            continue
        raise RuntimeError(
            f"rendering child (MUJOCO_GL={backend}) failed with exit code "
            f"{proc.returncode}; see its traceback above"
        )
    raise UserError(
        "no OpenGL backend works for offscreen rendering ("
        + "; ".join(failures)
        + "). Install EGL (Debian: libegl1 libgl1) or OSMesa (Debian: libosmesa6), "
        "or set MUJOCO_GL to a backend that works here"
    )


def gl_backend_available() -> str | None:
    """The first backend that can make an offscreen context here, or None (for test skips)."""
    try:
        backends = _backends_to_try()
    except UserError:
        return None
    for backend in backends:
        proc = subprocess.run(
            [sys.executable, "-m", "imusim.viz.render", "--probe"],
            env=_child_env(backend),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        if proc.returncode == 0:
            return backend
    return None


def _child_env(backend: str) -> dict:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    if backend in ("egl", "osmesa"):
        env["PYOPENGL_PLATFORM"] = backend
    return env


def _backends_to_try() -> tuple[str, ...]:
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not user:
        return BACKENDS
    if user not in ("egl", "osmesa", "glfw", "glx"):
        raise UserError(
            f"MUJOCO_GL={user!r} is not an OpenGL backend for rendering; use egl or "
            "osmesa (or unset it to try both)"
        )
    return (user,)


def _run_child(request_json: str, backend: str) -> tuple[subprocess.CompletedProcess, dict | None]:
    """Run the rendering child with ``MUJOCO_GL=backend``: its process and the result it wrote
    (None if it wrote none, e.g. it crashed)."""
    fd, name = tempfile.mkstemp(prefix="imusim-render-", suffix=".json")
    os.close(fd)
    result_path = Path(name)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "imusim.viz.render", request_json, name],
            env=_child_env(backend),
            stdout=subprocess.DEVNULL,
        )
        text = result_path.read_text()
        return proc, (json.loads(text) if text else None)
    finally:
        result_path.unlink(missing_ok=True)


# ----------------------------------------------------------------------------- poses


def resolve_source(source: str, duration_s: float | None = None):
    """Scenario to re-run for ``source`` (a scenario, or a dataset's NAME.txt / NAME.json)."""
    from imusim.formats.dataset import DATASET_SUFFIXES, DatasetRef
    from imusim.sim.scenario import load_scenario

    p = Path(source)
    if p.name.endswith(DATASET_SUFFIXES):
        scenario = DatasetRef.open(p).load_scenario()
    else:
        scenario = load_scenario(source)
    if scenario.kind == "replay":
        from imusim.core.errors import UserError

        raise UserError(
            "a replay scenario runs a user's own MJCF model, which render and view "
            "do not draw (they draw the quadrotor and the stand); open the model in "
            "MuJoCo's own viewer: python -m mujoco.viewer --mjcf FILE",
            path=scenario.path,
        )
    if duration_s is not None:
        scenario = scenario.with_duration(duration_s)
    return scenario


def frame_times(duration_s: float, fps: float) -> np.ndarray:
    """(F,) frame instants ``k / fps`` from 0 to ``duration_s`` inclusive [s]."""
    return np.arange(int(np.floor(duration_s * fps + 1e-9)) + 1) / fps


def airframe_qpos(scenario, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-run ``scenario`` and return the airframe's configuration at the times ``t_s``.

    Parameters
    ----------
    scenario : Scenario
    t_s : (F,) float
        Times within the run [s], non-decreasing; each takes the nearest physics row.

    Returns
    -------
    qpos : (F, nq) float
        ``qpos`` of the scenario's model: flight ``[x y z qw qx qy qz]`` of the free joint (world
        ENU [m], body-to-world quaternion); stand the ``yaw, pitch, roll`` joint angles [rad].
    t_row_s : (F,) float
        The physics row times actually used [s].
    """
    from imusim.sim.model import STAND_JOINTS
    from imusim.sim.simulate import Simulation

    sim = Simulation(scenario)
    m = sim.model
    rows = np.minimum(np.round(np.asarray(t_s) / sim.dt_s).astype(np.int64), sim.n_steps - 1)
    out = np.empty((len(rows), m.nq))
    if scenario.kind == "flight":
        site = m.site("imu")
        p_site_body = site.pos.copy()
        R_site_body = matrix_from_quat(site.quat)
    for first, sens in sim.sensordata_blocks():
        sel = np.nonzero((rows >= first) & (rows < first + len(sens)))[0]
        if len(sel) == 0:
            continue
        block = sens[rows[sel] - first]
        if scenario.kind == "stand":
            for joint in STAND_JOINTS:
                out[sel, m.joint(joint).qposadr[0]] = block[:, sim.layout[f"q_{joint}"]][:, 0]
        else:
            R_world_site = matrix_from_quat(block[:, sim.layout["imu_quat"]])
            R_world_body = R_world_site @ R_site_body.T
            pos = block[:, sim.layout["imu_pos"]] - R_world_body @ p_site_body
            out[sel, 0:3] = pos
            out[sel, 3:7] = quat_from_matrix(R_world_body)
        if sel[-1] == len(rows) - 1:
            break
    return out, rows * sim.dt_s


# ----------------------------------------------------------------------------- child side


def replay_in_viewer(scenario, fps: float) -> None:
    """Replay ``scenario``'s airframe motion in real time in MuJoCo's interactive viewer at ``fps``
    frames per second [1/s], the camera following the airframe, looping until the window is
    closed. Needs a screen; simulates the scenario first (its whole duration)."""
    import time

    import mujoco
    import mujoco.viewer

    times = frame_times(scenario.duration_s, fps)
    qpos, _ = airframe_qpos(scenario, times)
    model = render_model(scenario.kind, 640, 480)
    data = mujoco.MjData(model)
    body = model.body("quad").id
    with mujoco.viewer.launch_passive(model, data) as viewer:
        viewer.cam.distance = 1.6 if scenario.kind == "stand" else 1.3
        viewer.cam.azimuth, viewer.cam.elevation = 60.0, -15.0
        while viewer.is_running():
            start = time.perf_counter()
            for t, q in zip(times, qpos):
                if not viewer.is_running():
                    break
                data.qpos[:] = q
                data.time = t
                mujoco.mj_kinematics(model, data)
                with viewer.lock():
                    viewer.cam.lookat[:] = data.xpos[body]
                viewer.sync()
                delay = start + t - time.perf_counter()  # real time: wait for the frame's moment
                if delay > 0:
                    time.sleep(delay)


def render_model(kind: str, width: int, height: int):
    """The model used for drawing: the scenario kind's MJCF plus visual aids, offscreen buffer
    ``width`` x ``height``. Its physics settings are irrelevant (only poses are set)."""
    import mujoco

    from imusim.sim.model import model_path

    spec = mujoco.MjSpec.from_file(str(model_path(kind)))
    spec.visual.global_.offwidth = max(width, 64)
    spec.visual.global_.offheight = max(height, 64)
    spec.add_texture(
        name="imusim_sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.05, 0.08, 0.15],
        width=256,
        height=256,
    )
    spec.add_texture(
        name="imusim_checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.55, 0.62, 0.55],
        rgb2=[0.38, 0.45, 0.38],
        width=256,
        height=256,
    )
    # one checker tile (2 x 2 squares of 0.5 m) per metre
    mat = spec.add_material(name="imusim_floor", texrepeat=[1, 1], texuniform=True, reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "imusim_checker"
    floors = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    if not floors:  # the stand: a floor below its post, for looks only
        floors = [
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[0, 0, -1.2], contype=0, conaffinity=0
            )
        ]
    for g in floors:
        g.material = "imusim_floor"
        g.rgba = [1, 1, 1, 1]
        g.size = [60, 60, 0.1]
    # sun from above and a little to the side: the quadrotor's shadow on the floor shows height
    spec.worldbody.add_light(
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, 20],
        dir=[0.25, 0.15, -1.0],
        castshadow=True,
        diffuse=[0.6, 0.6, 0.6],
        specular=[0.2, 0.2, 0.2],
    )
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.visual.quality.shadowsize = 4096
    spec.visual.map.shadowclip = 0.1
    return spec.compile()


def _camera(model, kind: str, req: RenderRequest):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance = req.distance_m or (1.6 if kind == "stand" else 1.3)
    cam.azimuth = req.azimuth_deg
    cam.elevation = req.elevation_deg
    return cam


def _child(req: RenderRequest) -> dict:
    import mujoco

    try:
        scenario = resolve_source(req.source, req.duration_s)
    except UserError as exc:
        return {"error": "user", "message": str(exc)}
    model = render_model(scenario.kind, req.width, req.height)
    try:
        renderer = mujoco.Renderer(model, req.height, req.width)
    except Exception as exc:  # noqa: BLE001 - any GL failure: try the next backend
        return {"error": "gl", "message": f"{type(exc).__name__}: {exc}"}
    if req.frame_t_s is not None:
        times = np.array([req.frame_t_s])
        scenario = scenario.with_duration(max(req.frame_t_s, 1e-3))
    else:
        times = frame_times(scenario.duration_s, req.fps)
    qpos, t_rows = airframe_qpos(scenario, times)
    data = mujoco.MjData(model)
    cam = _camera(model, scenario.kind, req)
    body = model.body("quad").id
    scene_opt = mujoco.MjvOption()
    scene_opt.sitegroup[:] = 0  # sites (IMU, rotor points) are not part of the airframe's looks

    def frames():
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            cam.lookat[:] = data.xpos[body]
            renderer.update_scene(data, cam, scene_opt)
            yield renderer.render()

    out = Path(req.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # the encoder writes by name: into a private folder beside the output, then one rename
    # (an existing output is replaced, as before, but only if it is a file or a link to one)
    check_replaceable(out, force=True)
    private = create_temp_dir(out)
    tmp = private / out.name
    try:
        if req.frame_t_s is not None:
            import matplotlib.image

            matplotlib.image.imsave(tmp, next(frames()), format="png")
        else:
            try:
                import imageio.v2 as imageio
            except ImportError:
                return {
                    "error": "user",
                    "message": "a video needs imageio and imageio-ffmpeg: "
                    "pip install 'imu-testbench[video]' (or use --frame T with a .png)",
                }
            with imageio.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=req.fps,
                codec="libx264",
                pixelformat="yuv420p",
                quality=7,
                macro_block_size=2,
            ) as writer:
                for img in frames():
                    writer.append_data(img)
        publish(tmp, out, force=True)
    finally:
        shutil.rmtree(private, ignore_errors=True)
        renderer.close()
    return {
        "out": str(out),
        "frames": int(len(times)),
        "scenario": scenario.name,
        "t_s": [float(t_rows[0]), float(t_rows[-1])],
        "backend": os.environ.get("MUJOCO_GL", ""),
    }


def _probe() -> int:
    import mujoco

    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    try:
        with mujoco.Renderer(model, 32, 32) as r:
            r.update_scene(mujoco.MjData(model))
            r.render()
    except Exception:  # noqa: BLE001
        return 1
    return 0


def _main(argv: list[str]) -> int:
    if argv == ["--probe"]:
        return _probe()
    req = RenderRequest(**json.loads(argv[0]))
    result = _child(req)
    Path(argv[1]).write_text(json.dumps(result))
    if "error" in result:
        return _GL_FAILED if result["error"] == "gl" else 1
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))


__all__ = [
    "BACKENDS",
    "RenderRequest",
    "airframe_qpos",
    "frame_times",
    "gl_backend_available",
    "render",
    "render_model",
    "resolve_source",
]
