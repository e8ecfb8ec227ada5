"""The synthetic rig's world: its own MuJoCo model of the rig, with physics the clone does not know.

The world is built with the clone's scene assembly (:func:`vibeact.clone.scene.build_scene`: same robot,
same objects), then made into a different world per session:

* **friction** — every object, surface, table and fingertip geom gets its sliding friction scaled (±30 %);
* **mass** — every free object and every hand link gets its mass and inertia scaled (±20 %);
* **poses** — objects stand at a random offset from their nominal place; the fixed surface rig is a static
  body (no joint) at its true pose, which its recording states with a small calibration error;
* **servos** — position gains ``kp`` scaled per joint (damping kept at the same ratio), partial gravity
  compensation of the arm, a command latency (integer physics steps) and noise on every applied target;
* **fingertip pads** — soft contacts (solref / solimp of every fingertip contact drawn per session): the
  clone's default stiff contacts make a lightly pressed, dragged fingertip hop and chatter.

Two liberties for speed, not for realism: the hand's joint friction (0.001 N m in the asset) is left out (it
adds 16 constraint rows to every step), and MuJoCo's sleeping is on, so free objects at rest cost nothing
until something awake touches them.

It steps with ``mj_step`` at 1 kHz (``timestep`` 1 ms), the position servos driven by the scripted commands
(:meth:`vibeact.clone.scene.Scene.set_ctrl`), and after every step reads the **true** per-finger contact state
from the dynamics, with the clone's one contact reader (:mod:`vibeact.clone.contacts`): a tip is in
contact while one of its contacts with something other than its own hand has ``dist <= 0``; its normal force
is the sum of the contacts' normal ``efc_force`` rows; its slip speed the largest norm of a contact's two
friction rows of ``efc_vel`` (elliptic cones: the relative tangential velocity); its approach speed the
largest closing speed along a contact normal (``-efc_vel`` of the normal row); its texture the spatial
frequency of the surface of its fastest-slipping contact (:data:`TEXTURE_CYCLES_PER_M`).

What the real rig would log is recorded by :class:`RigRecorder` on the world's own clock: joint states at
the robot's rate with timestamp jitter and encoder quantisation, mocap poses at ~120 Hz with noise and
occasional dropped frames. Audio is synthesised from the per-step truth elsewhere (``vibeact.synth.session``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.contacts import ContactRecords, FingertipContactReader
from vibeact.clone.scene import TABLE_TOP_Z, ObjectHandle, ObjectPlacement, RigConfig, Scene, build_scene

#: Physics step of the world [s] and steps per control (command) period.
TIMESTEP = 1.0 / schema.SIM_PHYSICS_HZ
CONTROL_STEPS = schema.SIM_SUBSTEPS

KINDS = ("fixed-object", "moving-object")
#: The fixture of fixed-object sessions and its three surfaces (geom names inside the asset).
RIG_NAME = "surface_rig"
SURFACES = ("low_friction", "mid_friction", "high_friction")
#: The free objects of moving-object sessions (all three stand on the table in every such session).
FREE_OBJECTS = ("cube", "can", "cracker_box")
#: Half heights of the free objects standing upright [m] (asset sizes).
OBJECT_HALF_HEIGHT = {"cube": 0.025, "can": 0.07, "cracker_box": 0.105}

#: Spatial frequency [cycles/m] of each surface's texture: what a fingertip sliding on it excites at
#: ``slip speed x frequency`` Hz. Keys are model geom names; unknown geoms get DEFAULT_TEXTURE.
TEXTURE_CYCLES_PER_M: dict[str, float] = {
    f"{RIG_NAME}/low_friction": 200.0,
    f"{RIG_NAME}/mid_friction": 800.0,
    f"{RIG_NAME}/high_friction": 2000.0,
    f"{RIG_NAME}/plate": 120.0,
    "table/top": 450.0,
    "cube/cube": 300.0,
    "can/can": 250.0,
    "cracker_box/box": 350.0,
}
DEFAULT_TEXTURE = 300.0
#: Texture of another fingertip's pad (tip-tip contacts).
FINGERTIP_TEXTURE = 150.0

#: Nominal world pose of the surface rig (bottom face on the table) and nominal places of the free objects.
RIG_NOMINAL_POSE = (0.50, 0.0, TABLE_TOP_Z, 1.0, 0.0, 0.0, 0.0)
OBJECT_NOMINAL_XY = {"cube": (0.50, 0.0), "can": (0.50, -0.24), "cracker_box": (0.52, 0.24)}
#: Nominal yaw of the free objects: the cracker box stands with its thin side toward the robot.
OBJECT_NOMINAL_YAW = {"cube": 0.0, "can": 0.0, "cracker_box": np.pi / 2}


# ── quaternion helpers (w, x, y, z) ────────────────────────────────────────────────────────────────


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3) [rad]."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), v * scale], axis=-1)


def quat_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions (..., 4) [rad]."""
    dot = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))


# ── parameters ─────────────────────────────────────────────────────────────────────────────────────


def _r(x: float, n: int = 6) -> float:
    return round(float(x), n)


@dataclass
class PhysicsParams:
    """The world's physics: what makes it differ from the clone (the clone never reads these)."""

    kind: str
    #: model geom name -> factor on its sliding friction
    friction_scale: dict[str, float]
    #: model body name -> factor on its mass and inertia
    mass_scale: dict[str, float]
    #: factor on each joint's position gain kp, (23,) in schema.JOINTS order
    kp_scale: list[float]
    #: fraction of the arm's (and palm's) weight its controller compensates
    arm_gravcomp: float
    #: command latency of the arm and the hand servos [s] (whole physics steps, < one control period)
    arm_lag_s: float
    hand_lag_s: float
    #: standard deviation of the noise on each applied servo target [rad]
    arm_target_noise: float
    hand_target_noise: float
    #: true world pose of every object at the start (x y z qw qx qy qz); the rig's stays there
    object_poses: dict[str, list[float]]
    #: the fingertip pads' softness: MuJoCo solref (time constant [s], damping ratio) and the solimp
    #: (d0, dwidth, width [m]) of every fingertip contact (the rig's surfaces carry it too: they have priority)
    pad_solref: list[float] = field(default_factory=lambda: [0.04, 1.0])
    pad_solimp: list[float] = field(default_factory=lambda: [0.4, 0.95, 0.0035])

    @classmethod
    def sample(cls, rng: np.random.Generator, kind: str) -> PhysicsParams:
        if kind not in KINDS:
            raise ValueError(f"world kind {kind!r}: expected one of {KINDS}")
        friction = {f"hand/{f}_tip": 1.0 for f in schema.FINGERS}
        tip_scale = rng.uniform(0.7, 1.3)  # one pad material for all four tips
        friction = {k: _r(tip_scale) for k in friction}
        friction["table/top"] = _r(rng.uniform(0.7, 1.3))
        mass: dict[str, float] = {}
        for body in ("palm", *(f"{p}_{s}" for p in ("if", "mf", "rf") for s in ("bs", "px", "md", "ds")),
                     "th_mp", "th_bs", "th_px", "th_ds"):
            mass[f"hand/{body}"] = _r(rng.uniform(0.8, 1.2))
        poses: dict[str, list[float]] = {}
        if kind == "fixed-object":
            for s in (*SURFACES, "plate"):
                friction[f"{RIG_NAME}/{s}"] = _r(rng.uniform(0.7, 1.3))
            x, y, z = RIG_NOMINAL_POSE[:3]
            q = quat_yaw(rng.uniform(-np.radians(4), np.radians(4)))
            poses[RIG_NAME] = [_r(x + rng.uniform(-0.02, 0.02)), _r(y + rng.uniform(-0.015, 0.015)), _r(z),
                               *map(_r, q)]
        else:
            geoms = {"cube": "cube/cube", "can": "can/can", "cracker_box": "cracker_box/box"}
            for name in FREE_OBJECTS:
                friction[geoms[name]] = _r(rng.uniform(0.7, 1.3))
                mass[f"{name}/{name}"] = _r(rng.uniform(0.8, 1.2))
                x, y = OBJECT_NOMINAL_XY[name]
                q = quat_yaw(OBJECT_NOMINAL_YAW[name] + rng.uniform(-np.radians(20), np.radians(20)))
                poses[name] = [_r(x + rng.uniform(-0.02, 0.02)), _r(y + rng.uniform(-0.015, 0.015)),
                               _r(TABLE_TOP_Z + OBJECT_HALF_HEIGHT[name] + 0.0005), *map(_r, q)]
        kp = np.r_[rng.uniform(0.9, 1.1, schema.NUM_ARM_JOINTS), rng.uniform(0.8, 1.2, schema.NUM_HAND_JOINTS)]
        return cls(
            kind=kind, friction_scale=friction, mass_scale=mass, kp_scale=[_r(k) for k in kp],
            arm_gravcomp=_r(rng.uniform(0.95, 1.0)),
            arm_lag_s=int(rng.integers(1, 6)) * TIMESTEP, hand_lag_s=int(rng.integers(2, 12)) * TIMESTEP,
            arm_target_noise=_r(rng.uniform(0.0, 2e-4), 8), hand_target_noise=_r(rng.uniform(2e-4, 1e-3), 8),
            object_poses=poses,
            pad_solref=[_r(rng.uniform(0.03, 0.045)), _r(rng.uniform(0.9, 1.2))],
            pad_solimp=[_r(rng.uniform(0.3, 0.5)), 0.95, _r(rng.uniform(0.003, 0.004), 7)],
        )

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class SensorParams:
    """The recording devices: their rates, clocks, noise and calibration errors."""

    #: robot-state log rate [Hz] and the standard deviation of its timestamp error [s]
    robot_hz: float
    robot_time_jitter_s: float
    #: encoder noise of the arm [rad], hand encoder ticks per revolution (Dynamixel: 4096; 0: no quantisation),
    #: velocity noise [rad/s]
    arm_pos_noise: float
    hand_ticks_per_rev: int
    vel_noise: float
    #: mocap rate [Hz], noise per axis of position [m] and orientation [rad], fraction of frames it drops
    mocap_hz: float
    mocap_pos_noise: float
    mocap_rot_noise: float
    mocap_dropout: float
    #: fixed objects: error of their calibrated pose, translation [m] (3) and rotation vector [rad] (3)
    calibration_error: dict[str, list[float]]
    #: audio clock: audio_time = robot_time * (1 + drift * 1e-6) + offset
    audio_offset_s: float
    audio_drift_ppm: float

    @classmethod
    def sample(cls, rng: np.random.Generator, kind: str) -> SensorParams:
        calib: dict[str, list[float]] = {}
        if kind == "fixed-object":
            dp = rng.normal(0.0, 1e-3 / np.sqrt(3), 3)
            dr = rng.normal(0.0, np.radians(0.2) / np.sqrt(3), 3)
            calib[RIG_NAME] = [_r(v, 7) for v in (*dp, *dr)]
        drift = rng.uniform(20.0, 50.0) * rng.choice([-1.0, 1.0])
        return cls(
            robot_hz=_r(rng.uniform(200.0, 250.0), 3), robot_time_jitter_s=_r(rng.uniform(5e-5, 3e-4), 7),
            arm_pos_noise=_r(rng.uniform(1e-5, 5e-5), 8), hand_ticks_per_rev=4096,
            vel_noise=_r(rng.uniform(0.005, 0.02)),
            mocap_hz=_r(rng.uniform(118.0, 122.0), 3), mocap_pos_noise=_r(rng.uniform(0.3e-3, 0.6e-3), 7),
            mocap_rot_noise=_r(np.radians(rng.uniform(0.2, 0.4)), 7), mocap_dropout=_r(rng.uniform(0.0, 0.01)),
            calibration_error=calib,
            audio_offset_s=_r(rng.uniform(0.01, 0.08)), audio_drift_ppm=_r(drift, 3),
        )

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


#: The world's perturbations that an error budget can switch off one at a time (:func:`switch_off`).
PERTURBATIONS: dict[str, str] = {
    "calibration": "calibration error of the fixed rig's recorded pose",
    "mocap": "mocap position / orientation noise and dropped frames",
    "pads": "soft fingertip pads (the world gets the clone's stiff contacts)",
    "servo": "servo gain errors, partial gravity compensation, command latency and target noise",
    "encoder": "arm encoder noise, hand encoder quantisation and velocity noise",
    "jitter": "robot-log timestamp jitter",
    "audio_clock": "audio clock offset and drift",
}
#: MuJoCo's default contact softness: what the clone's fingertips have (pads switched off).
CLONE_SOLREF = (0.02, 1.0)
CLONE_SOLIMP = (0.9, 0.95, 0.001)


def switch_off(physics: PhysicsParams, sensors: SensorParams,
               sources: tuple[str, ...] | list[str]) -> tuple[PhysicsParams, SensorParams]:
    """Copies of sampled parameters with the named perturbations set to their ideal values.

    Applied after sampling, so every other random draw of the session (and so the session) stays the same
    as far as the physics lets it.
    """
    unknown = sorted(set(sources) - set(PERTURBATIONS))
    if unknown:
        raise ValueError(f"perturbation(s) {unknown}: expected some of {sorted(PERTURBATIONS)}")
    ph, se = dataclasses.replace(physics), dataclasses.replace(sensors)
    if "calibration" in sources:
        se.calibration_error = {k: [0.0] * 6 for k in se.calibration_error}
    if "mocap" in sources:
        se.mocap_pos_noise = se.mocap_rot_noise = se.mocap_dropout = 0.0
    if "pads" in sources:
        ph.pad_solref, ph.pad_solimp = list(CLONE_SOLREF), list(CLONE_SOLIMP)
    if "servo" in sources:
        ph.kp_scale = [1.0] * len(ph.kp_scale)
        ph.arm_gravcomp, ph.arm_lag_s, ph.hand_lag_s = 1.0, 0.0, 0.0
        ph.arm_target_noise = ph.hand_target_noise = 0.0
    if "encoder" in sources:
        se.arm_pos_noise, se.vel_noise, se.hand_ticks_per_rev = 0.0, 0.0, 0
    if "jitter" in sources:
        se.robot_time_jitter_s = 0.0
    if "audio_clock" in sources:
        se.audio_offset_s, se.audio_drift_ppm = 0.0, 0.0
    return ph, se


def objects_of_kind(kind: str) -> tuple[str, ...]:
    """Object names a session of ``kind`` records, in their order."""
    if kind not in KINDS:
        raise ValueError(f"session kind {kind!r}: expected one of {KINDS}")
    return (RIG_NAME,) if kind == "fixed-object" else FREE_OBJECTS


# ── the world ──────────────────────────────────────────────────────────────────────────────────────


@dataclass
class StepTruth:
    """Per-physics-step, per-finger truth of a stretch of steps (steps, 4), plus joint speeds (steps, 23)."""

    contact: np.ndarray
    normal_force: np.ndarray
    slip_speed: np.ndarray
    approach_speed: np.ndarray
    texture_freq: np.ndarray
    joint_speed: np.ndarray

    @classmethod
    def zeros(cls, steps: int) -> StepTruth:
        f = schema.NUM_FINGERS
        return cls(np.zeros((steps, f), dtype=bool), np.zeros((steps, f)), np.zeros((steps, f)),
                   np.zeros((steps, f)), np.full((steps, f), DEFAULT_TEXTURE), np.zeros((steps, schema.NUM_JOINTS)))

    def clear(self) -> None:
        self.contact[:] = False
        self.normal_force[:] = 0.0
        self.slip_speed[:] = 0.0
        self.approach_speed[:] = 0.0
        self.texture_freq[:] = DEFAULT_TEXTURE
        self.joint_speed[:] = 0.0


class TipTruth:
    """Per-finger truth of a scene's physics states, by the clone's contact rule (:mod:`vibeact.clone.contacts`:
    contacts with ``dist <= 0`` of a fingertip with anything but its own hand, summed normal force, largest
    slip speed) plus what the synthesizer needs: the largest closing speed along a contact normal and the
    texture of the fastest-slipping contact's surface."""

    def __init__(self, scene: Scene) -> None:
        self.reader = FingertipContactReader.of_scene(scene)
        m = scene.model
        names = [m.geom(g).name for g in range(m.ngeom)]
        self.texture = np.array([FINGERTIP_TEXTURE if f >= 0 else TEXTURE_CYCLES_PER_M.get(n, DEFAULT_TEXTURE)
                                 for n, f in zip(names, self.reader.finger_of_geom.tolist(), strict=True)])

    def write(self, records: ContactRecords, truth: StepTruth, offset: int, steps: int) -> None:
        """Reduce records of states ``0 .. steps-1`` into rows ``offset ...`` of ``truth`` (clear there)."""
        if not len(records):
            return
        per = records.per_finger(steps)
        rows = slice(offset, offset + steps)
        truth.contact[rows], truth.normal_force[rows] = per.contact, per.normal_force
        truth.slip_speed[rows], truth.approach_speed[rows] = per.slip_speed, per.closing_speed
        s, f = np.nonzero(per.fastest >= 0)
        truth.texture_freq[offset + s, f] = self.texture[records.other[per.fastest[s, f]]]

    def read(self, data: mujoco.MjData) -> dict[int, list[float]]:
        """finger index -> [normal force, slip speed, approach speed (>= 0), texture] of touching tips."""
        records = self.reader.read(data)
        if not len(records):
            return {}
        per = records.per_finger(1)
        return {int(f): [float(per.normal_force[0, f]), float(per.slip_speed[0, f]),
                         float(per.closing_speed[0, f]), float(self.texture[records.other[per.fastest[0, f]]])]
                for f in np.flatnonzero(per.contact[0])}


class World:
    """A perturbed MuJoCo world of the rig, stepped at 1 kHz by position-servo commands."""

    def __init__(self, physics: PhysicsParams, rig: RigConfig | None = None) -> None:
        self.params = physics
        self.kind = physics.kind
        rig = rig or RigConfig()
        free = [n for n in objects_of_kind(self.kind) if n != RIG_NAME]
        placements = [ObjectPlacement(n, pose=tuple(physics.object_poses[n])) for n in objects_of_kind(self.kind)]
        scene = build_scene(rig, placements)
        spec = scene.spec
        # the fixed rig becomes a static body: no joint, no contact with the table it stands on
        self.fixed_poses: dict[str, np.ndarray] = {}
        if RIG_NAME in physics.object_poses and self.kind == "fixed-object":
            body = spec.body(f"{RIG_NAME}/{RIG_NAME}")
            for j in list(body.joints):
                spec.delete(j)
            self.fixed_poses[RIG_NAME] = np.asarray(physics.object_poses[RIG_NAME], dtype=np.float64)
        for name in (*(f"link{i}" for i in range(1, 8)), rig.hand_prefix + rig.hand_root_body):
            spec.body(name).gravcomp = physics.arm_gravcomp
        model = spec.compile()
        model.opt.timestep = TIMESTEP
        # speed: the hand's joint friction (0.001 N m in the asset, negligible) would add 16 constraint rows to
        # every step; free objects at rest sleep until something awake touches them
        model.dof_frictionloss[scene.hand_dof_adr] = 0.0
        model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
        self._perturb(model, scene)
        handles = {}
        for name in free:
            bid = int(model.body(f"{name}/{name}").id)
            jid = int(model.body_jntadr[bid])
            qa, da = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
            handles[name] = ObjectHandle(name=name, body_id=bid, joint_id=jid, qpos_adr=np.arange(qa, qa + 7),
                                         dof_adr=np.arange(da, da + 6),
                                         geom_ids=np.flatnonzero(model.geom_bodyid == bid))
        self.scene: Scene = dataclasses.replace(scene, model=model, objects=handles)
        self.model = model
        self.data = mujoco.MjData(model)
        mujoco.mj_setConst(model, self.data)
        self.fixed_body = {n: int(model.body(f"{n}/{n}").id) for n in self.fixed_poses}
        self.qpos_adr = self.scene.qpos_adr
        self.dof_adr = self.scene.dof_adr
        self._qvel = self.data.qvel  # a view: MjData never reallocates
        n = len(self.dof_adr)
        contiguous = bool((self.dof_adr == np.arange(self.dof_adr[0], self.dof_adr[0] + n)).all())
        self._dof_index = slice(int(self.dof_adr[0]), int(self.dof_adr[0]) + n) if contiguous else self.dof_adr
        self.actuators = np.concatenate([self.scene.arm_actuators, self.scene.hand_actuators])
        self.arm_lag = int(round(physics.arm_lag_s / TIMESTEP))
        self.hand_lag = int(round(physics.hand_lag_s / TIMESTEP))
        self.tips = TipTruth(self.scene)
        self.tip_sites = np.array([self.scene.fingertip_sites[f] for f in schema.FINGERS])
        self.steps = 0  # physics steps since the start of the recording
        self._applied = np.zeros(schema.NUM_JOINTS)
        self._rng = np.random.default_rng(0)

    # ── construction ──
    def _perturb(self, model: mujoco.MjModel, scene: Scene) -> None:
        p = self.params
        for name, s in p.friction_scale.items():
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid < 0:
                raise ValueError(f"world: no geom {name!r} to perturb")
            model.geom_friction[gid, 0] *= s
        for name, s in p.mass_scale.items():
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise ValueError(f"world: no body {name!r} to perturb")
            model.body_mass[bid] *= s
            model.body_inertia[bid] *= s
        # soft fingertip pads: the tips' contact parameters win every mix (solmix), and the rig's surfaces,
        # whose priority makes their parameters the contact's, carry the pad's too
        pads = np.concatenate([np.asarray(g, dtype=np.int64) for g in scene.fingertip_geoms.values()])
        pads = np.union1d(pads, np.flatnonzero(model.geom_priority > 0))
        model.geom_solref[pads] = p.pad_solref
        model.geom_solimp[pads, :3] = p.pad_solimp
        model.geom_solmix[pads] = 100.0
        act = np.concatenate([scene.arm_actuators, scene.hand_actuators])
        for a, s in zip(act, p.kp_scale, strict=True):
            model.actuator_gainprm[a, 0] *= s
            model.actuator_biasprm[a, 1] *= s
            model.actuator_biasprm[a, 2] *= np.sqrt(s)  # same damping ratio

    # ── state ──
    def reset(self, q: np.ndarray, seed: int, settle_steps: int = 300) -> None:
        """Robot at ``q`` (23,) at rest, objects at their initial poses; let the objects settle; clock to 0."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.qpos_adr] = q
        for name, h in self.scene.objects.items():
            pose = np.asarray(self.params.object_poses[name], dtype=np.float64)
            d.qpos[h.qpos_adr] = pose
        self._applied[:] = q
        self.scene.set_ctrl(d, q)
        for _ in range(settle_steps):
            mujoco.mj_step(m, d)
        d.time = 0.0
        self.steps = 0
        self._rng = np.random.default_rng(seed)

    @property
    def time(self) -> float:
        """World (robot-clock) time of the current state [s]."""
        return self.steps * TIMESTEP

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.dof_adr].copy()

    def object_pose(self, name: str) -> np.ndarray:
        """True world pose (7,) of an object's body frame."""
        if name in self.fixed_poses:
            return self.fixed_poses[name].copy()
        h = self.scene.objects[name]
        return self.data.qpos[h.qpos_adr].copy()

    def object_velocity(self, name: str) -> np.ndarray:
        if name in self.fixed_poses:
            return np.zeros(6)
        return self.data.qvel[self.scene.objects[name].dof_adr].copy()

    def place_object(self, name: str, pose: np.ndarray) -> None:
        """Put a free object at ``pose`` at rest (a person resetting it between episodes)."""
        h = self.scene.objects[name]
        self.data.qpos[h.qpos_adr] = pose
        self.data.qvel[h.dof_adr] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def tip_positions(self) -> np.ndarray:
        """World positions (4, 3) of the fingertip sites."""
        return self.data.site_xpos[self.tip_sites].copy()

    # ── stepping ──
    def run(self, command: np.ndarray, truth: StepTruth, offset: int = 0, steps: int = CONTROL_STEPS,
            recorder: RigRecorder | None = None) -> None:
        """Send ``command`` (23 joint targets) and step ``steps`` times; per-step truth goes to rows
        ``offset ...`` of ``truth`` (which must be clear there)."""
        m, d = self.model, self.data
        applied = self._applied
        na = schema.NUM_ARM_JOINTS
        cmd = np.asarray(command, dtype=np.float64)
        arm_new = cmd[:na] + self._rng.normal(0.0, self.params.arm_target_noise, na)
        hand_new = cmd[na:] + self._rng.normal(0.0, self.params.hand_target_noise, schema.NUM_HAND_JOINTS)
        ctrl = d.ctrl
        act = self.actuators
        log_tips = self.tips.reader.log
        self.tips.reader.flush()
        jspeed = truth.joint_speed
        qvel, dof = self._qvel, self._dof_index
        step_fn = mujoco.mj_step
        steps_done = self.steps
        next_rec = min(recorder.next_robot, recorder.next_mocap) if recorder is not None else 1 << 62
        for k in range(steps):
            if k == self.arm_lag or k == self.hand_lag:
                if k == self.arm_lag:
                    applied[:na] = arm_new
                if k == self.hand_lag:
                    applied[na:] = hand_new
                ctrl[act] = applied
            step_fn(m, d)
            steps_done += 1
            row = offset + k
            jspeed[row] = qvel[dof]
            if d.ncon:
                log_tips(d, k)
            if steps_done >= next_rec:
                self.steps = steps_done
                recorder.sample(self, cmd)
                next_rec = min(recorder.next_robot, recorder.next_mocap)
        self.steps = steps_done
        self.tips.write(self.tips.reader.flush(), truth, offset, steps)


# ── what the real rig's devices log ────────────────────────────────────────────────────────────────


class RigRecorder:
    """Robot-state and mocap logs of a world, sampled on the devices' schedules (at physics-step resolution).

    While the world runs, each due sample stores the true values (cheap copies); the devices' errors are
    applied when the logs are made: timestamp jitter, arm encoder noise, hand encoder quantisation
    (Dynamixel ticks), velocity noise, mocap position and orientation noise and dropped mocap frames.
    """

    def __init__(self, sensors: SensorParams, objects: tuple[str, ...], seed: int, world: World,
                 capacity_s: float) -> None:
        self.sensors, self.objects, self.seed = sensors, tuple(objects), seed
        self.world = world
        n_robot = int(capacity_s * sensors.robot_hz) + 2
        n_mocap = int(capacity_s * sensors.mocap_hz) + 2 if objects else 0
        self._robot_steps = np.maximum(1, np.round(np.arange(n_robot) * schema.SIM_PHYSICS_HZ
                                                   / sensors.robot_hz)).astype(np.int64)
        self._mocap_steps = np.maximum(1, np.round(np.arange(n_mocap) * schema.SIM_PHYSICS_HZ
                                                   / sensors.mocap_hz)).astype(np.int64)
        self._robot = np.zeros((n_robot, 3 * schema.NUM_JOINTS))
        self._robot_at = np.zeros(n_robot, dtype=np.int64)
        self._mocap = np.zeros((n_mocap, 7 * len(self.objects)))
        self._mocap_at = np.zeros(n_mocap, dtype=np.int64)
        self.n_robot = self.n_mocap = 0
        self.next_robot = int(self._robot_steps[0])
        self.next_mocap = int(self._mocap_steps[0]) if n_mocap else 1 << 62
        self._qpos_adr, self._dof_adr = world.qpos_adr, world.dof_adr
        self._obj_adr = [world.scene.objects[n].qpos_adr for n in self.objects]

    def sample(self, world: World, command: np.ndarray) -> None:
        step = world.steps
        d = world.data
        if step >= self.next_robot:
            k = self.n_robot
            row = self._robot[k]
            nj = schema.NUM_JOINTS
            row[:nj] = d.qpos[self._qpos_adr]
            row[nj:2 * nj] = d.qvel[self._dof_adr]
            row[2 * nj:] = command
            self._robot_at[k] = step
            self.n_robot = k + 1
            self.next_robot = int(self._robot_steps[k + 1]) if k + 1 < len(self._robot_steps) else 1 << 62
        if step >= self.next_mocap:
            k = self.n_mocap
            row = self._mocap[k]
            for i, adr in enumerate(self._obj_adr):
                row[7 * i:7 * i + 7] = d.qpos[adr]
            self._mocap_at[k] = step
            self.n_mocap = k + 1
            self.next_mocap = int(self._mocap_steps[k + 1]) if k + 1 < len(self._mocap_steps) else 1 << 62

    def robot_log(self) -> dict[str, np.ndarray]:
        """Columns of the robot-state log, with the devices' errors (timestamps strictly increasing)."""
        s, n, nj, na = self.sensors, self.n_robot, schema.NUM_JOINTS, schema.NUM_ARM_JOINTS
        rng = np.random.default_rng([self.seed, 1])
        rows = self._robot[:n].copy()
        t = self._robot_at[:n] * TIMESTEP + rng.normal(0.0, s.robot_time_jitter_s, n)
        rows[:, :na] += rng.normal(0.0, s.arm_pos_noise, (n, na))
        if s.hand_ticks_per_rev > 0:
            tick = 2 * np.pi / s.hand_ticks_per_rev
            rows[:, na:nj] = np.round(rows[:, na:nj] / tick) * tick
        rows[:, nj:2 * nj] += rng.normal(0.0, s.vel_noise, (n, nj))
        cols: dict[str, np.ndarray] = {schema.RAW_TIME_COLUMN: _increasing(t)}
        for i, q in enumerate(("pos", "vel", "target")):
            cols.update(dict(zip(schema.raw_joint_columns(q), rows[:, i * nj:(i + 1) * nj].T, strict=True)))
        return cols

    def true_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (n,) and true poses (n, objects, 7) at the mocap samples (before noise and dropouts)."""
        n = self.n_mocap
        return self._mocap_at[:n] * TIMESTEP, self._mocap[:n].reshape(n, len(self.objects), 7).copy()

    def mocap_log(self) -> dict[str, np.ndarray]:
        """Columns of the mocap log: noisy poses, some frames dropped."""
        s = self.sensors
        rng = np.random.default_rng([self.seed, 2])
        t, poses = self.true_poses()
        n, m = poses.shape[:2]
        pos = poses[..., :3] + rng.normal(0.0, s.mocap_pos_noise, (n, m, 3))
        quat = quat_mul(poses[..., 3:], quat_from_rotvec(rng.normal(0.0, s.mocap_rot_noise, (n, m, 3))))
        quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
        quat *= np.where(quat[..., :1] < 0, -1.0, 1.0)
        keep = rng.random(n) >= s.mocap_dropout
        keep[[0, -1]] = True  # the log spans the whole session
        out = np.concatenate([pos, quat], axis=-1)[keep]
        cols: dict[str, np.ndarray] = {schema.RAW_TIME_COLUMN: t[keep]}
        for i, name in enumerate(self.objects):
            cols.update(dict(zip(schema.raw_pose_columns(name), out[:, i].T, strict=True)))
        return cols

    def fixed_pose(self, world: World, name: str) -> list[float]:
        """The calibrated (recorded) pose of a fixed object: its true pose with the calibration error."""
        true = world.fixed_poses[name]
        err = np.asarray(self.sensors.calibration_error[name])
        q = quat_mul(quat_from_rotvec(err[3:]), true[3:])
        return [_r(v, 7) for v in (*(true[:3] + err[:3]), *(q / np.linalg.norm(q)))]


def _increasing(t: np.ndarray) -> np.ndarray:
    """Jittered timestamps made strictly increasing (a sample never overtakes the previous one)."""
    out = np.asarray(t, dtype=np.float64).copy()
    for i in np.flatnonzero(np.diff(out) <= 0) + 1:
        out[i] = max(out[i], out[i - 1] + 1e-6)
    return np.maximum.accumulate(out + np.arange(len(out)) * 1e-12)
