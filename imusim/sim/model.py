"""Build the MuJoCo models (free-flying quadrotor, test stand) with the run's settings.

The MJCF files live in :func:`imusim.core.paths.models_dir`: ``quadrotor.xml`` (free flight above a
floor) and ``stand.xml`` (the same airframe, ``airframe.xml``, on a Z-X-Y gimbal). Settings that a
scenario may change are applied through :class:`mujoco.MjSpec` before compiling:

* the physics timestep (default 1 ms) and gravity (default 9.81 m/s^2 down);
* the IMU pose on the airframe: offset of the ``imu`` site from the centre of mass (body frame,
  metres) and the board's rotation relative to the body (Z-X-Y yaw, pitch, roll in degrees), for
  lever-arm and misalignment studies. Default: at the centre of mass, board frame = body frame
  (y forward, x right, z up).
* rotor vibration and the IMU mount (:class:`VibrationSettings`, docs/vibration.md): with a soft
  mount the ``imu`` site moves onto its own body ``imu_mount`` joined to the airframe by three
  damped slide springs, and a site ``imu_base`` with accelerometer ``imu_base_acc`` marks the
  mount's attachment point on the airframe. Default: no vibration, rigid mount, the MJCF as is.

:class:`SensorLayout` maps the model's named sensors to column slices of ``sensordata``, so rows
returned by :func:`mujoco.rollout.rollout` can be split without per-step Python calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from imusim.core.paths import models_dir
from imusim.core.rotations import matrix_from_quat, quat_from_rotation, rotation_from_euler_zxy

MODEL_FILES = {"flight": "quadrotor.xml", "stand": "stand.xml"}
IMU_SITE = "imu"
BODY = "quad"
STAND_JOINTS = ("yaw", "pitch", "roll")
ROTORS = ("rotor_fr", "rotor_fl", "rotor_bl", "rotor_br")
MOUNT_BODY = "imu_mount"
MOUNT_BASE_SITE = "imu_base"
MOUNT_BASE_SENSOR = "imu_base_acc"
MOUNTS = ("rigid", "soft")
THRUST_COEFF_NUMERIC = "rotor_thrust_coeff"


def _per_rotor(name: str, value) -> tuple[float, float, float, float]:
    v = (
        np.broadcast_to(np.asarray(value, dtype=np.float64), (4,))
        if np.ndim(value) == 0
        else np.asarray(value, dtype=np.float64)
    )
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be one number or 4 finite numbers (fr, fl, bl, br), got {value!r}")
    return tuple(float(x) for x in v)


@dataclass
class VibrationSettings:
    """Rotor vibration sources (per rotor fr, fl, bl, br) and the IMU mount.

    All defaults are zero / rigid: the model is then exactly the MJCF file and the stepping is
    today's. See docs/vibration.md for the physics.

    Attributes
    ----------
    imbalance_g_mm : (4,) float
        Static imbalance m r of each rotor [g mm] (balancing grade unit): a radial force
        ``m r w^2`` rotating with the rotor, at the rotor hub.
    imbalance_phase_deg : (4,) float
        Angle of the heavy spot at rotor angle 0 [deg].
    dynamic_imbalance_g_mm2 : (4,) float
        Couple (dynamic) imbalance [g mm^2]: a moment ``U_c w^2`` about an in-plane axis rotating
        with the rotor.
    dynamic_phase_deg : (4,) float
    blades : int
        Blades per rotor (blade-pass frequency = blades x rotor speed).
    blade_pass_ratio : (4,) float
        Amplitude of the thrust ripple at the blade-pass frequency, as a fraction of the
        rotor's thrust [1].
    blade_pass_phase_deg : (4,) float
    mount : {'rigid', 'soft'}
    mount_mass_kg : float
        Mass of the IMU board on a soft mount (taken from the airframe's, so the total stays).
    mount_stiffness_n_m : (3,) float
        Spring stiffness along body x, y, z [N/m] (soft mount).
    mount_damping_n_s_m : (3,) float
        Viscous damping along body x, y, z [N s/m] (soft mount).
    controller_lowpass_hz : float
        With rotor vibration, the flight controller reads its velocities and body rates through a
        second-order Butterworth low-pass at this cut-off, as autopilots filter their gyro
        (PX4's IMU_GYRO_CUTOFF, default 40 Hz): without it the rate loop would chase the
        rotor-synchronous vibration and modulate the rotors at the rotor frequency.
    """

    imbalance_g_mm: tuple = (0.0, 0.0, 0.0, 0.0)
    imbalance_phase_deg: tuple = (0.0, 0.0, 0.0, 0.0)
    dynamic_imbalance_g_mm2: tuple = (0.0, 0.0, 0.0, 0.0)
    dynamic_phase_deg: tuple = (0.0, 0.0, 0.0, 0.0)
    blades: int = 2
    blade_pass_ratio: tuple = (0.0, 0.0, 0.0, 0.0)
    blade_pass_phase_deg: tuple = (0.0, 0.0, 0.0, 0.0)
    mount: str = "rigid"
    mount_mass_kg: float = 0.02
    mount_stiffness_n_m: tuple = (3000.0, 3000.0, 3000.0)
    mount_damping_n_s_m: tuple = (1.5, 1.5, 1.5)
    controller_lowpass_hz: float = 30.0

    def __post_init__(self) -> None:
        for name in (
            "imbalance_g_mm",
            "imbalance_phase_deg",
            "dynamic_imbalance_g_mm2",
            "dynamic_phase_deg",
            "blade_pass_ratio",
            "blade_pass_phase_deg",
        ):
            setattr(self, name, _per_rotor(name, getattr(self, name)))
        for name in ("imbalance_g_mm", "dynamic_imbalance_g_mm2", "blade_pass_ratio"):
            if min(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if max(self.blade_pass_ratio) >= 1:
            raise ValueError(
                f"blade_pass_ratio must be < 1 (a fraction of the thrust), got {self.blade_pass_ratio}"
            )
        if isinstance(self.blades, bool) or int(self.blades) != self.blades or not 1 <= int(self.blades) <= 8:
            raise ValueError(f"blades must be a whole number 1..8, got {self.blades!r}")
        self.blades = int(self.blades)
        if self.mount not in MOUNTS:
            raise ValueError(f"mount must be one of {', '.join(MOUNTS)}, got {self.mount!r}")
        m = float(self.mount_mass_kg)
        if not (np.isfinite(m) and 0 < m < 0.5):
            raise ValueError(f"mount_mass_kg must be in (0, 0.5) kg, got {self.mount_mass_kg}")
        self.mount_mass_kg = m
        fc = float(self.controller_lowpass_hz)
        if not (np.isfinite(fc) and 5 <= fc <= 200):
            raise ValueError(
                f"controller_lowpass_hz must be in [5, 200] Hz, got {self.controller_lowpass_hz}"
            )
        self.controller_lowpass_hz = fc
        for name in ("mount_stiffness_n_m", "mount_damping_n_s_m"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=np.float64), (3,))
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"{name} must be one or 3 finite numbers > 0, got {getattr(self, name)!r}")
            setattr(self, name, tuple(float(x) for x in v))

    @property
    def soft_mount(self) -> bool:
        return self.mount == "soft"

    @property
    def has_sources(self) -> bool:
        """Whether any rotor excitation is non-zero."""
        return any(
            max(getattr(self, k)) > 0
            for k in ("imbalance_g_mm", "dynamic_imbalance_g_mm2", "blade_pass_ratio")
        )

    @property
    def enabled(self) -> bool:
        """Whether anything differs from the plain MJCF model (a source or a soft mount)."""
        return self.has_sources or self.soft_mount

    def mount_natural_hz(self) -> np.ndarray:
        """(3,) undamped natural frequency of the soft mount along x, y, z [Hz]."""
        return np.sqrt(np.asarray(self.mount_stiffness_n_m) / self.mount_mass_kg) / (2 * np.pi)

    def mount_damping_ratio(self) -> np.ndarray:
        """(3,) damping ratio zeta = c / (2 sqrt(k m)) of the soft mount [1]."""
        k, c = np.asarray(self.mount_stiffness_n_m), np.asarray(self.mount_damping_n_s_m)
        return c / (2 * np.sqrt(k * self.mount_mass_kg))

    def as_dict(self) -> dict:
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}
        if not self.soft_mount:
            for k in ("mount_mass_kg", "mount_stiffness_n_m", "mount_damping_n_s_m"):
                d.pop(k)
        return d


@dataclass
class ModelSettings:
    """Physics settings applied on top of the MJCF file.

    Attributes
    ----------
    timestep_s : float
        Physics step [s], > 0 (default 1e-3).
    gravity_m_s2 : (3,) float
        Gravitational acceleration in the world frame (ENU) [m/s^2] (default [0, 0, -9.81]).
    imu_offset_m : (3,) float
        Position of the IMU site relative to the airframe's centre of mass, body frame [m].
    imu_rotation_deg : (3,) float
        Board orientation relative to the body, intrinsic Z-X-Y [yaw, pitch, roll] [deg].
    vibration : VibrationSettings
        Rotor vibration sources and the IMU mount (default: none, rigid).
    """

    timestep_s: float = 1e-3
    gravity_m_s2: tuple[float, float, float] = (0.0, 0.0, -9.81)
    imu_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu_rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration: VibrationSettings = field(default_factory=VibrationSettings)

    def __post_init__(self) -> None:
        ts = float(self.timestep_s)
        if not np.isfinite(ts) or ts <= 0 or ts > 0.01:
            raise ValueError(f"timestep_s must be in (0, 0.01] s, got {self.timestep_s}")
        self.timestep_s = ts
        for name in ("gravity_m_s2", "imu_offset_m", "imu_rotation_deg"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 3 finite numbers, got {getattr(self, name)!r}")
            setattr(self, name, tuple(float(x) for x in v))

    def as_dict(self) -> dict:
        d = {
            "timestep_s": self.timestep_s,
            "gravity_m_s2": list(self.gravity_m_s2),
            "imu_offset_m": list(self.imu_offset_m),
            "imu_rotation_deg": list(self.imu_rotation_deg),
        }
        if self.vibration.enabled:  # absent when off: today's metadata unchanged
            d["vibration"] = self.vibration.as_dict()
        return d


def model_path(kind: str):
    """Path of the MJCF file for ``kind`` ('flight' or 'stand')."""
    if kind not in MODEL_FILES:
        raise ValueError(f"kind must be one of {sorted(MODEL_FILES)}, got {kind!r}")
    return models_dir() / MODEL_FILES[kind]


def build_model(
    kind: str, settings: ModelSettings | None = None, magnetic_field_enu_uT=None
) -> mujoco.MjModel:
    """Compile the model for ``kind`` with ``settings``.

    Parameters
    ----------
    kind : {'flight', 'stand'}
        Free-flying quadrotor or the quadrotor on the test stand.
    settings : ModelSettings, optional
        Defaults to :class:`ModelSettings` ().
    magnetic_field_enu_uT : (3,) float, optional
        The uniform Earth field ``opt.magnetic`` that the ``imu_mag`` magnetometer reads, world
        ENU [uT]; default the MJCF file's (Odense, WMM2015v2 on 2015-03-16).

    Returns
    -------
    mujoco.MjModel
    """
    settings = settings or ModelSettings()
    spec = mujoco.MjSpec.from_file(str(model_path(kind)))
    spec.option.timestep = settings.timestep_s
    spec.option.gravity = np.asarray(settings.gravity_m_s2)
    if magnetic_field_enu_uT is not None:
        spec.option.magnetic = np.asarray(magnetic_field_enu_uT, dtype=np.float64)
    site = spec.site(IMU_SITE)
    site.pos = np.asarray(settings.imu_offset_m)
    q_body_board = rotation_from_euler_zxy(np.radians(settings.imu_rotation_deg))
    site.quat = quat_from_rotation(q_body_board)
    if settings.vibration.soft_mount:
        _add_soft_mount(spec, settings, site)
    return spec.compile()


def _add_soft_mount(spec: mujoco.MjSpec, settings: ModelSettings, site) -> None:
    """Move the IMU site onto its own body joined to the airframe by three damped slide springs.

    The board's mass is taken from the airframe body, so the vehicle's total mass is unchanged;
    its own rotational inertia is that of a 30 mm square board (it does not rotate relative to
    the airframe: slides only).
    """
    vib = settings.vibration
    quad = spec.body(BODY)
    quad.mass = quad.mass - vib.mount_mass_kg
    pos = np.asarray(settings.imu_offset_m)
    quat = np.array(site.quat)
    spec.delete(site)
    quad.add_site(name=MOUNT_BASE_SITE, pos=pos, quat=quat, size=[0.005, 0, 0])
    mount = quad.add_body(
        name=MOUNT_BODY,
        pos=pos,
        quat=quat,
        mass=vib.mount_mass_kg,
        ipos=[0, 0, 0],
        iquat=[1, 0, 0, 0],
        inertia=[vib.mount_mass_kg * 0.03**2 / 6] * 3,
        explicitinertial=True,
    )
    # spring axes along body x, y, z: expressed in the board frame the mount body carries
    R_board_body = matrix_from_quat(quat).T
    for axis, k, c, name in zip(R_board_body.T, vib.mount_stiffness_n_m, vib.mount_damping_n_s_m, "xyz"):
        mount.add_joint(
            name=f"imu_mount_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, stiffness=k, damping=c
        )
    mount.add_site(name=IMU_SITE, pos=[0, 0, 0], quat=[1, 0, 0, 0], size=[0.01, 0, 0])
    spec.add_sensor(
        name=MOUNT_BASE_SENSOR,
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=MOUNT_BASE_SITE,
    )


@dataclass
class SensorLayout:
    """Column slices of ``sensordata`` by sensor name.

    Attributes
    ----------
    slices : dict[str, slice]
        ``sensordata[..., slices[name]]`` is that sensor's value.
    """

    slices: dict[str, slice] = field(default_factory=dict)

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "SensorLayout":
        out = {}
        for i in range(model.nsensor):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)
            adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
            out[name] = slice(adr, adr + dim)
        return cls(out)

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __contains__(self, name: str) -> bool:
        return name in self.slices


def airframe_mass_kg(model: mujoco.MjModel) -> float:
    """Mass of the quadrotor [kg]: the airframe body and what rides on it (a soft-mounted IMU),
    without any gimbal ring."""
    return float(model.body_subtreemass[model.body(BODY).id])


def rotor_thrust_coeff(model: mujoco.MjModel) -> float:
    """k_T of thrust = k_T w^2 [N/(rad/s)^2], from the model's ``rotor_thrust_coeff`` numeric."""
    return float(model.numeric(THRUST_COEFF_NUMERIC).data[0])


def airframe_inertia_kg_m2(model: mujoco.MjModel) -> np.ndarray:
    """(3,) principal moments of inertia of the airframe about its centre of mass [kg m^2]."""
    return model.body_inertia[model.body(BODY).id].copy()


def rotor_geometry(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotor positions, yaw-torque coefficients and thrust limits of the flight model.

    Returns
    -------
    pos_body_m : (4, 3) float
        Rotor thrust points in the body frame (relative to the centre of mass) [m].
    yaw_coeff_m : (4,) float
        Reaction torque about body z per newton of thrust [N m / N] (sign = spin direction).
    thrust_range_n : (4, 2) float
        [min, max] commanded thrust of each rotor [N].
    """
    pos = np.array([model.site(name).pos for name in ROTORS])
    ids = [model.actuator(name).id for name in ROTORS]
    yaw = model.actuator_gear[ids, 5].copy()
    rng = model.actuator_ctrlrange[ids].copy()
    return pos, yaw, rng
