"""One gymnasium base for every task on the xArm7 + LEAP rig.

:class:`RigEnv` builds its MuJoCo model with the clone's scene assembly (:func:`vibeact.clone.scene.build_scene`,
same robot files, same objects), steps it at 1 kHz with 15 physics substeps per action (schema.SIM_SUBSTEPS:
one action every 15 ms, schema.CONTROL_HZ), and runs fixed-length episodes (400 actions by default): the
episode ends by truncation only, ``info["success"]`` and ``info["dropped"]`` say how it is going.

Observation (``spaces.Dict``)
-----------------------------
``"proprio"`` (46,)
    the 23 joint positions and the 23 current joint targets (schema.JOINTS order), each mapped to [-1, 1] by
    the joint's range.
``"point_cloud"`` (N, 3)
    N points (256) from the task's fixed depth camera (:class:`~vibeact.envs.camera.DepthCamera`, rays) in
    the task frame: world axes, origin at the task origin, metres; a new frame every second action (33 Hz).
``"tactile"`` (k,)
    the observed components of the 12-D vector z that :class:`vibeact.tactile.TactileStream` computes from
    the fingertips' contacts at the end of each action (the extraction rule of the clone's labels,
    :class:`vibeact.clone.replay.ContactExtractor`). Variants (``tactile=``): ``none`` (no key), ``onset``
    (e, k = 4), ``onset+slip`` (b and e, 8), ``full`` (legacy ``[b, m, e]``, 12), ``dense`` and
    ``dense+smoother`` (12). Speeds (m and the dense EMAs of the speed v) are divided by ``m_max`` so every input is
    in [0, 1]; ``info["tactile"]`` holds the unscaled 12-D vector.

Domain randomisation (per episode, :class:`Randomization`)
----------------------------------------------------------
Object friction (every geom of the task's objects), object mass (baked into a model recompiled from the
MjSpec each episode, so every derived quantity follows), the task's pose randomisation (:meth:`RigEnv._randomize`),
hand servo noise (Gaussian on every hand target, every action), and the camera's extrinsics jitter, depth
noise, pixel dropout and lateral jitter. The paper's Table S.2 was not available to us; the ranges are ours
and live in one place (:data:`DEFAULT_RANDOMIZATION`).

Tasks
-----
A task subclass sets its objects, its task origin, camera and action size (and ``object_mass`` for pinned
fixtures), may edit the scene once (:meth:`_edit_spec`), and implements :meth:`_pregrasp` (the scripted
pre-grasp, run once per env instance: later resets restore its snapshot),
:meth:`_targets` (action → 23 joint targets), :meth:`_reward`, :meth:`_success` and :meth:`_dropped`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from vibeact import schema
from vibeact import tactile as tactile_rep
from vibeact.clone.replay import ContactExtractor, ReplayResult
from vibeact.clone.scene import ASSETS_DIR, TABLE_TOP_Z, ObjectPlacement, RigConfig, Scene, build_scene
from vibeact.envs.camera import NO_NOISE, CameraConfig, CameraNoise, DepthCamera
from vibeact.envs.observation import STREAM_FORM, ObservationSpec

TACTILE_VARIANTS = tuple(tactile_rep.OBSERVATION_VARIANTS)
PROPRIO_DIM = 2 * schema.NUM_JOINTS
EPISODE_STEPS = 400
#: Hand joint target change per action at |a| = 1 [rad] (1/24 rad per 15 ms step, as in-hand RL commonly uses).
HAND_DELTA = 1.0 / 24.0
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
#: Authored grasps of the tasks: ``assets/grasps/<task>.json``.
GRASPS_DIR = ASSETS_DIR / "grasps"


def load_grasp(path: str | Path, shapes: Mapping[str, tuple[int, ...]], author: str) -> dict:
    """An authored grasp JSON whose numeric fields ``shapes`` must have those shapes; ``author`` is the module
    whose ``python -m <author> --author`` writes it (named in the error when the file is missing)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: authored grasp not found; write it with `python -m {author} --author`")
    grasp = json.loads(path.read_text())
    for key, shape in shapes.items():
        value = np.asarray(grasp.get(key, []), dtype=np.float64)
        if value.shape != tuple(shape):
            raise ValueError(f"{path}: field {key!r} has shape {value.shape}: expected {tuple(shape)}")
    return grasp


@dataclass(frozen=True)
class Randomization:
    """Per-episode domain randomisation (uniform ranges; σ for the noises)."""

    friction_scale: tuple[float, float] = (0.7, 1.3)
    mass_scale: tuple[float, float] = (0.8, 1.2)
    #: Object position offset [m] (uniform ± per horizontal axis) and yaw offset [rad]; tasks apply them.
    pose_xy: float = 0.01
    pose_yaw: float = 0.1
    #: Hand servo noise: Gaussian σ [rad] added to every hand joint target at every action.
    servo_noise: float = 0.01
    camera: CameraNoise = field(default_factory=CameraNoise)

    def off(self) -> Randomization:
        return Randomization((1.0, 1.0), (1.0, 1.0), 0.0, 0.0, 0.0, NO_NOISE)


DEFAULT_RANDOMIZATION = Randomization()


@dataclass
class Snapshot:
    """Physics state after the pre-grasp, restored by every reset."""

    state: np.ndarray
    targets: np.ndarray


class RigEnv(gym.Env):
    """xArm7 + LEAP hand on the table, a task's objects, tactile + point-cloud + proprioception observations."""

    metadata = {"render_modes": []}

    #: The task's objects (nominal poses); the first one is the task object (friction/mass randomised, watched).
    objects: tuple[ObjectPlacement, ...] = ()
    #: Origin of the task frame (point cloud, crop box) in the world.
    task_origin: tuple[float, float, float] = (0.45, 0.0, TABLE_TOP_Z)
    camera: CameraConfig = CameraConfig()
    action_dim: int = schema.NUM_HAND_JOINTS
    #: Object name → total mass [kg] replacing the asset's (fixtures pinned by their weight, task-specific masses);
    #: the per-episode mass randomisation scales from it.
    object_mass: dict[str, float] = {}

    def __init__(self, tactile: str = "full", randomize: bool = True, episode_steps: int = EPISODE_STEPS,
                 n_points: int | None = None, randomization: Randomization | None = None,
                 render_mode: str | None = None) -> None:
        if tactile not in TACTILE_VARIANTS:
            raise ValueError(f"tactile variant {tactile!r}: expected one of {TACTILE_VARIANTS}")
        self.tactile_variant = tactile
        self.episode_steps = int(episode_steps)
        self.render_mode = render_mode
        dr = randomization or DEFAULT_RANDOMIZATION
        self.dr = dr if randomize else dr.off()
        cam = self.camera if n_points is None else dataclasses.replace(self.camera, n_points=n_points)
        self.scene: Scene = build_scene(RigConfig(), list(self.objects))
        self.mjspec = self.scene.spec
        self._object_geoms = {n: [g for g in self.mjspec.body(f"{n}/{n}").geoms] for n in self.scene.objects}
        self._nominal_mass = {n: [g.mass for g in gs] for n, gs in self._object_geoms.items()}
        for name, total in self.object_mass.items():
            scale = total / sum(self._nominal_mass[name])
            self._nominal_mass[name] = [m * scale for m in self._nominal_mass[name]]
        self._edit_spec()
        self._compile(mass_scale=1.0)
        self.cam = DepthCamera(cam, np.asarray(self.task_origin), self.dr.camera)
        self._stream = tactile_rep.TactileStream(STREAM_FORM[tactile], schema.CONTROL_HZ)
        self.obs_spec = ObservationSpec.for_variant(tactile, self.q_lo, self.q_hi)
        obs = {
            schema.OBS_PROPRIO_KEY: spaces.Box(-1.0, 1.0, (PROPRIO_DIM,), np.float32),
            schema.OBS_POINT_CLOUD_KEY: spaces.Box(-1.0, 1.0, (cam.n_points, 3), np.float32),
        }
        if self.obs_spec.has_tactile:
            obs[schema.OBS_TACTILE_KEY] = spaces.Box(0.0, 1.0, (self.obs_spec.tactile_dim,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self._snapshot: Snapshot | None = None
        self._cloud: np.ndarray | None = None
        self.targets = self.scene.home_q.copy()
        self.t = 0
        self.z = np.zeros(schema.TACTILE_DIM)
        self.contact = np.zeros(schema.NUM_FINGERS, dtype=bool)
        self.slip_speed = np.zeros(schema.NUM_FINGERS)
        self.normal_force = np.zeros(schema.NUM_FINGERS)

    # ── model ──
    def _compile(self, mass_scale: float) -> None:
        if getattr(self, "_mass_scale", None) == mass_scale:
            return  # the same masses: the compiled model stands (no mass randomisation, or a repeated draw)
        self._mass_scale = mass_scale
        for name, geoms in self._object_geoms.items():
            for g, m0 in zip(geoms, self._nominal_mass[name], strict=True):
                g.mass = m0 * mass_scale
        model = self.mjspec.compile()
        model.opt.timestep = 1.0 / schema.SIM_PHYSICS_HZ
        # the hand's joint friction (0.001 N m) adds 16 constraint rows to every step for nothing visible
        model.dof_frictionloss[self.scene.hand_dof_adr] = 0.0
        self.model = model
        self.data = mujoco.MjData(model)
        self.scene = dataclasses.replace(self.scene, model=model)
        self._extractor = ContactExtractor(self.scene)
        self._finger_of_geom = self._extractor.finger_of_geom
        self._geoms_of = {}
        for name, h in self.scene.objects.items():
            mask = np.zeros(model.ngeom, dtype=bool)
            mask[h.geom_ids] = True
            self._geoms_of[name] = mask
        self._frame = ReplayResult(*(np.zeros((1, schema.NUM_FINGERS), dtype=d) for d in (bool, float, float, float)),
                                   np.zeros(1, dtype=np.int64))
        self._act = np.concatenate([self.scene.arm_actuators, self.scene.hand_actuators])
        jids = [int(model.actuator_trnid[a, 0]) for a in self._act]
        self.q_lo = model.jnt_range[jids, 0].copy()
        self.q_hi = model.jnt_range[jids, 1].copy()
        unlimited = ~model.jnt_limited[jids].astype(bool)
        self.q_lo[unlimited], self.q_hi[unlimited] = -np.pi, np.pi
        self._nominal_friction = {n: model.geom_friction[h.geom_ids, 0].copy() for n, h in self.scene.objects.items()}
        self._state = np.zeros(mujoco.mj_stateSize(model, _STATE_SPEC))

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.objects)

    # ── physics ──
    def apply_targets(self, targets: np.ndarray, noise: np.ndarray | None = None) -> None:
        self.targets = np.clip(targets, self.q_lo, self.q_hi)
        ctrl = self.targets if noise is None else self.targets + noise
        self.data.ctrl[self._act] = ctrl

    def hold(self, targets: np.ndarray, actions: int) -> None:
        """Servo to ``targets`` (23,) for ``actions`` control periods (scripted phases)."""
        self.apply_targets(np.asarray(targets, dtype=np.float64))
        for _ in range(actions * schema.SIM_SUBSTEPS):
            mujoco.mj_step(self.model, self.data)

    def move(self, targets: np.ndarray, actions: int, settle: int = 0) -> None:
        """Ramp the targets linearly from the current ones to ``targets`` over ``actions`` control periods."""
        start = self.targets.copy()
        goal = np.asarray(targets, dtype=np.float64)
        for k in range(1, actions + 1):
            self.hold(start + (goal - start) * k / actions, 1)
        if settle:
            self.hold(goal, settle)

    def q(self) -> np.ndarray:
        return self.data.qpos[self.scene.qpos_adr].copy()

    def object_pose(self, name: str | None = None) -> np.ndarray:
        h = self.scene.objects[name or self.objects[0].name]
        return self.data.qpos[h.qpos_adr].copy()

    def set_object_pose(self, name: str, pose: Sequence[float]) -> None:
        h = self.scene.objects[name]
        self.data.qpos[h.qpos_adr] = pose
        self.data.qvel[h.dof_adr] = 0.0

    def tip_positions(self) -> np.ndarray:
        """(4, 3) world positions of the fingertip sites."""
        return np.stack([self.data.site_xpos[self.scene.fingertip_sites[f]] for f in schema.FINGERS])

    def tips_touching(self, name: str | None = None) -> np.ndarray:
        """(4,) bool: which fingertips touch object ``name`` (default: the task object) now (``dist <= 0``).

        ``self.contact`` counts a tip touching anything outside the hand (table, fixtures, other tips), as the
        labels do; task rewards usually want this narrower view."""
        out = np.zeros(schema.NUM_FINGERS, dtype=bool)
        n = self.data.ncon
        if n:
            con = self.data.contact
            g = con.geom[:n]
            ok = con.dist[:n] <= 0.0
            mask = self._geoms_of[name or self.objects[0].name]
            for a, b in ((0, 1), (1, 0)):
                f = self._finger_of_geom[g[:, a]]
                hit = ok & (f >= 0) & mask[g[:, b]]
                out[f[hit]] = True
        return out

    def _read_contacts(self) -> None:
        fr = self._frame
        fr.contact[:] = False
        fr.normal_force[:] = 0.0
        fr.slip_speed[:] = 0.0
        fr.penetration[:] = 0.0
        self._extractor.into(self.data, fr, 0)
        self.contact, self.slip_speed, self.normal_force = fr.contact[0].copy(), fr.slip_speed[0].copy(), \
            fr.normal_force[0].copy()

    # ── snapshot ──
    def snapshot(self) -> Snapshot:
        mujoco.mj_getState(self.model, self.data, self._state, _STATE_SPEC)
        return Snapshot(self._state.copy(), self.targets.copy())

    def restore(self, snap: Snapshot) -> None:
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, snap.state, _STATE_SPEC)
        self.targets = snap.targets.copy()
        mujoco.mj_forward(self.model, self.data)

    # ── gymnasium API ──
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        dr = self.dr
        mass_scale = float(rng.uniform(*dr.mass_scale))
        if self._snapshot is None:
            # the pre-grasp runs on the nominal masses: its snapshot must not depend on the first episode's draw
            # (the same seed then gives the same episode on a fresh env and on a used one)
            self._compile(mass_scale=1.0)
            mujoco.mj_resetData(self.model, self.data)
            self.data.qpos[self.scene.qpos_adr] = self.scene.home_q
            for p in self.objects:
                self.set_object_pose(p.name, p.pose)
            self.apply_targets(self.scene.home_q)
            mujoco.mj_forward(self.model, self.data)
            self._pregrasp()
            self._snapshot = self.snapshot()
        self._compile(mass_scale=mass_scale)
        self.restore(self._snapshot)
        for name, h in self.scene.objects.items():
            self.model.geom_friction[h.geom_ids, 0] = self._nominal_friction[name] * rng.uniform(*dr.friction_scale)
        self._randomize(rng)
        mujoco.mj_forward(self.model, self.data)
        self.cam.randomize(rng if self.dr.camera != NO_NOISE else None)
        self._stream.reset()
        self.t = 0
        self._cloud = None
        self._read_contacts()
        self.z = np.zeros(schema.TACTILE_DIM)
        self._task_reset()
        return self._observation(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_dim), -1.0, 1.0)
        reward, info = self.advance(self._targets(a), a)
        return self._observation(), reward, False, self.t >= self.episode_steps, info

    def advance(self, targets: np.ndarray, action: np.ndarray, *, servo_noise: bool = True,
                substep: Callable[[int], None] | None = None) -> tuple[float, dict]:
        """One control period from 23 joint targets: servo noise, 15 physics substeps (``substep(k)`` after each,
        e.g. the deployment sim's per-substep truth), the end-of-period contacts and tactile vector, the reward of
        ``action``. Returns (reward, info)."""
        noise = None
        if servo_noise and self.dr.servo_noise > 0:
            noise = np.zeros(schema.NUM_JOINTS)
            noise[schema.NUM_ARM_JOINTS:] = self.np_random.normal(0.0, self.dr.servo_noise, schema.NUM_HAND_JOINTS)
        self.apply_targets(targets, noise)
        m, d = self.model, self.data
        for k in range(schema.SIM_SUBSTEPS):
            mujoco.mj_step(m, d)
            if substep is not None:
                substep(k)
        self.t += 1
        self._read_contacts()
        self.z = self._stream.step(self.contact, self.slip_speed)
        reward, terms = self._reward(action)
        info = self._info()
        info["reward_terms"] = terms
        return float(reward), info

    def point_cloud(self) -> np.ndarray:
        """The camera's latest frame (a new one every ``camera.every`` actions, held in between)."""
        if self.t % self.cam.config.every == 0 or self._cloud is None:
            self._cloud = np.clip(self.cam.points(self.model, self.data, self.np_random), -1.0, 1.0)
        return self._cloud.copy()

    def _observation(self) -> dict[str, np.ndarray]:
        return self.obs_spec.build(self.q(), self.targets, self.z, self.point_cloud())

    def _info(self) -> dict:
        return {"success": bool(self._success()), "dropped": bool(self._dropped()), "tactile": self.z.copy(),
                "contact": self.contact.copy(), "slip_speed": self.slip_speed.copy(), "step": self.t}

    # ── task hooks ──
    def _edit_spec(self) -> None:
        """Change the scene's MjSpec once, before the first compile (fixed bodies, geometry); add bodies last so
        the ids of the scene's own bodies and geoms do not move."""

    def _pregrasp(self) -> None:
        """Scripted motion from the home pose to the task's start (runs once per env instance)."""

    def _randomize(self, rng: np.random.Generator) -> None:
        """Per-episode pose randomisation after the snapshot is restored (default: object xy/yaw offset)."""

    def _task_reset(self) -> None:
        """Per-episode task bookkeeping (reward baselines)."""

    def _targets(self, action: np.ndarray) -> np.ndarray:
        """Action in [-1, 1] → 23 joint targets (default: 16-D hand deltas, arm held)."""
        out = self.targets.copy()
        out[schema.NUM_ARM_JOINTS:] += HAND_DELTA * action[-schema.NUM_HAND_JOINTS:]
        return out

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        return 0.0, {}

    def _success(self) -> bool:
        return False

    def _dropped(self) -> bool:
        return False
