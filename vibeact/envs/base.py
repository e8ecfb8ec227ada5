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
Object friction (every geom of the task's objects; the objects have contact priority, so the draw is the friction
of their contacts, the fingertips' included), object mass (baked into a model recompiled from the
MjSpec each episode, so every derived quantity follows), the task's pose randomisation (:meth:`RigEnv._randomize`),
hand servo noise (Gaussian on every hand ctrl setpoint, every action, clipped to the joint limits), and the
camera's extrinsics jitter, depth noise, pixel dropout and lateral jitter: the paper's Table S.3, in one place
(:class:`Randomization`, a field of every task's :class:`TaskConfig`).

Reward: the task's terms plus the shared ``-5e-4·‖a_t‖²`` and ``-5e-3·‖a_t − a_{t−1}‖²`` (``info["reward_terms"]``).
Rendering: ``render_mode="rgb_array"`` (offscreen MuJoCo; ``MUJOCO_GL=egl`` on a headless machine).

Tasks
-----
A task subclass sets its objects, its task origin, camera and action size (and ``object_mass`` for pinned
fixtures) and ``config_class`` (its config dataclass), may edit the scene once (:meth:`_edit_spec`), and
implements :meth:`_pregrasp` (the scripted pre-grasp, run once per env instance at the nominal masses: later
resets restore its snapshot), :meth:`_targets` (action → 23 joint targets), :meth:`_reward`, :meth:`_success`
and :meth:`_dropped`.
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
#: Contact priority of every task object's geoms. MuJoCo gives a contact the larger friction of its two geoms
#: unless one has the higher priority; the fingertips are 1.0, so without it a friction draw below 1.0 would
#: never reach the grip. With it, every contact of an object (fingers, palm, table) takes the object's drawn
#: friction and its condim. Fixtures that keep their own friction against an object (the peg's bore, the
#: bolt's shaft and the nut's collar) are one above (:data:`FIXTURE_PRIORITY`).
OBJECT_PRIORITY = 1
FIXTURE_PRIORITY = 2
#: condim of the task objects' geoms: the fingertips' 4 (torsional friction), which an object's own 3 would
#: otherwise replace in a fingertip contact once the object has the priority.
OBJECT_CONDIM = 4
#: The fingertips' sliding friction (``assets/leap_right.xml``): the nominal μ0 of the cube, the box, the can and
#: the nut (ours: the paper gives no value; it is the grip every task was authored with, when the pair's larger
#: friction, the tips', decided it).
GRIP_FRICTION = 1.0


def load_grasp(path: str | Path, shapes: Mapping[str, tuple[int, ...]], task: str) -> dict:
    """An authored grasp JSON whose numeric fields ``shapes`` must have those shapes; ``task`` is the task whose
    ``python -m vibeact.envs.authoring <task>`` writes it (named in the error when the file is missing)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: authored grasp not found; write it with "
                                f"`python -m vibeact.envs.authoring {task}`")
    grasp = json.loads(path.read_text())
    for key, shape in shapes.items():
        value = np.asarray(grasp.get(key, []), dtype=np.float64)
        if value.shape != tuple(shape):
            raise ValueError(f"{path}: field {key!r} has shape {value.shape}: expected {tuple(shape)}")
    return grasp


@dataclass(frozen=True)
class Randomization:
    """Per-episode domain randomisation, the paper's Table S.3 (uniform ranges unless said otherwise).

    The base applies friction, mass, servo noise and the camera's; a task applies the pose axes its row of the
    table names (object xy/yaw and the wrist for the climbs, the assembly xy for the nut, the COM for the cube)."""

    #: Object friction μ ~ U(lo, hi)·μ0, one draw per object per episode (peg-in-hole narrows it to (0.8, 1.2)).
    friction_scale: tuple[float, float] = (0.5, 1.5)
    #: Object mass m ~ U(lo, hi)·m0, baked into a freshly compiled model (inertia rescales with it).
    mass_scale: tuple[float, float] = (0.7, 1.3)
    #: Object initial xy offset [m] (uniform ± per axis: the climbs' object, the nut's assembly).
    object_xy: float = 0.015
    #: Object initial yaw offset [rad] (uniform ±: the climbs).
    object_yaw: float = float(np.deg2rad(10.0))
    #: Wrist re-randomisation after the climbs' pre-grasp: rotation about the wrist-local z [rad] (uniform ±),
    #: xy offset [m] (uniform ± per axis) and z offset range [m].
    wrist_yaw: float = float(np.deg2rad(90.0))
    wrist_xy: float = 0.04
    wrist_z: tuple[float, float] = (-0.01, 0.06)
    #: Hand servo noise: Gaussian σ [rad] on the 16 hand ctrl setpoints every action, clipped to the joint limits.
    servo_noise: float = 0.01
    #: Cube centre-of-mass offset [m] (uniform ± per axis: cube_rotation).
    cube_com: float = 0.005
    camera: CameraNoise = field(default_factory=CameraNoise)

    def off(self) -> Randomization:
        """No randomisation at all (nominal physics, noiseless camera)."""
        return Randomization((1.0, 1.0), (1.0, 1.0), 0.0, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, 0.0, NO_NOISE)


DEFAULT_RANDOMIZATION = Randomization()


@dataclass(frozen=True)
class TaskConfig:
    """What every task shares (the paper's values); a task's config subclasses it with its reward terms.

    Pass one to ``gym.make(id, config=...)``; :meth:`RigEnv.default_config` gives the task's defaults, and
    ``dataclasses.replace`` changes any field."""

    #: Fixed episode length [actions] (Table S.2: 400 RL steps).
    episode_steps: int = EPISODE_STEPS
    #: Shared auxiliary terms: -action_magnitude·‖a_t‖² and -action_smoothness·‖a_t − a_{t−1}‖² (a_{−1} = 0).
    action_magnitude: float = 5e-4
    action_smoothness: float = 5e-3
    randomization: Randomization = field(default_factory=Randomization)


@dataclass
class Snapshot:
    """Physics state after the pre-grasp, restored by every reset."""

    state: np.ndarray
    targets: np.ndarray


class RigEnv(gym.Env):
    """xArm7 + LEAP hand on the table, a task's objects, tactile + point-cloud + proprioception observations."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": schema.CONTROL_HZ}
    #: ``render()`` image size [px] and the viewpoint (a free camera aimed at the task origin).
    render_size: tuple[int, int] = (480, 640)
    render_view: tuple[float, float, float] = (0.9, 150.0, -25.0)  # distance [m], azimuth, elevation [deg]

    #: The task's objects (nominal poses); the first one is the task object (friction/mass randomised, watched).
    objects: tuple[ObjectPlacement, ...] = ()
    #: Origin of the task frame (point cloud, crop box) in the world.
    task_origin: tuple[float, float, float] = (0.45, 0.0, TABLE_TOP_Z)
    camera: CameraConfig = CameraConfig()
    action_dim: int = schema.NUM_HAND_JOINTS
    #: Object name → total mass [kg] replacing the asset's (fixtures pinned by their weight, task-specific masses);
    #: the per-episode mass randomisation scales from it.
    object_mass: dict[str, float] = {}
    #: Object name → nominal sliding friction μ0 replacing the asset's (Table S.3's "per-task nominal μ0"); the
    #: per-episode friction draw scales from it.
    object_friction: dict[str, float] = {}

    #: The task's config class (its :meth:`default_config` is ``config_class()``).
    config_class: type[TaskConfig] = TaskConfig

    def __init__(self, tactile: str = "full", randomize: bool = True, episode_steps: int | None = None,
                 n_points: int | None = None, randomization: Randomization | None = None,
                 render_mode: str | None = None, config: TaskConfig | None = None) -> None:
        if tactile not in TACTILE_VARIANTS:
            raise ValueError(f"tactile variant {tactile!r}: expected one of {TACTILE_VARIANTS}")
        cfg = self.default_config() if config is None else config
        if not isinstance(cfg, self.config_class):
            raise TypeError(f"{type(self).__name__}: config must be a {self.config_class.__name__}, got "
                            f"{type(cfg).__name__}")
        if episode_steps is not None:
            cfg = dataclasses.replace(cfg, episode_steps=int(episode_steps))
        if randomization is not None:
            cfg = dataclasses.replace(cfg, randomization=randomization)
        self.config = cfg
        self.tactile_variant = tactile
        self.episode_steps = int(cfg.episode_steps)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: expected one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._renderer: mujoco.Renderer | None = None
        self.dr = cfg.randomization if randomize else cfg.randomization.off()
        cam = self.camera if n_points is None else dataclasses.replace(self.camera, n_points=n_points)
        self.scene: Scene = build_scene(RigConfig(), list(self.objects))
        self.mjspec = self.scene.spec
        self._object_geoms = {n: [g for g in self.mjspec.body(f"{n}/{n}").geoms] for n in self.scene.objects}
        self._nominal_mass = {n: [g.mass for g in gs] for n, gs in self._object_geoms.items()}
        for name, total in self.object_mass.items():
            scale = total / sum(self._nominal_mass[name])
            self._nominal_mass[name] = [m * scale for m in self._nominal_mass[name]]
        self._prioritize_objects()
        self._edit_spec()
        self._compile(mass_scale=1.0)
        self._palm_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE,
                                            self.scene.rig.hand_prefix + "palm_site")
        # the fingertip sites in schema.FINGERS order, for one fancy index a step (a recompile keeps the ids)
        self._tip_sites = np.array([self.scene.fingertip_sites[f] for f in schema.FINGERS], dtype=np.int64)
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
        #: The pre-grasp's generator (a child of the first reset's; :meth:`reset`).
        self.pregrasp_rng = np.random.default_rng()
        self._cloud: np.ndarray | None = None
        self.targets = self.scene.home_q.copy()
        self.t = 0
        self.z = np.zeros(schema.TACTILE_DIM)
        self.contact = np.zeros(schema.NUM_FINGERS, dtype=bool)
        self.slip_speed = np.zeros(schema.NUM_FINGERS)
        self.normal_force = np.zeros(schema.NUM_FINGERS)
        self.prev_action = np.zeros(self.action_dim)

    @classmethod
    def default_config(cls) -> TaskConfig:
        """The task's configuration as the paper states it (our choices where it is silent: ``docs/tasks.md``)."""
        return cls.config_class()

    # ── model ──
    def _prioritize_objects(self) -> None:
        """Give the objects' geoms the contact priority, the fingertips' condim and the task's nominal μ0, so
        their friction draws are the friction of their contacts (:data:`OBJECT_PRIORITY`)."""
        for name, geoms in self._object_geoms.items():
            for g in geoms:
                g.priority = max(int(g.priority), OBJECT_PRIORITY)
                g.condim = max(int(g.condim), OBJECT_CONDIM)
                if name in self.object_friction:
                    g.friction = [self.object_friction[name], *list(g.friction)[1:]]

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
    def palm_site(self) -> int:
        """Model id of the palm site (on the palm's grasping face; its −z is the palm normal)."""
        return self._palm_site

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.objects)

    # ── physics ──
    def apply_targets(self, targets: np.ndarray, noise: np.ndarray | None = None) -> None:
        """Set the 23 joint targets (clipped to the joint ranges); ``noise`` is added to the ctrl only (clipped)."""
        # np.minimum(np.maximum(...)) is np.clip's arithmetic without its per-call overhead (every action)
        self.targets = np.minimum(np.maximum(targets, self.q_lo), self.q_hi)
        ctrl = self.targets if noise is None else np.minimum(np.maximum(self.targets + noise, self.q_lo), self.q_hi)
        self.data.ctrl[self._act] = ctrl

    def hold(self, targets: np.ndarray, actions: int) -> None:
        """Servo to ``targets`` (23,) for ``actions`` control periods (scripted phases)."""
        self.apply_targets(np.asarray(targets, dtype=np.float64))
        for _ in range(actions * schema.SIM_SUBSTEPS):
            mujoco.mj_step(self.model, self.data)

    def hold_weightless(self, name: str, actions: int) -> None:
        """Hold the targets for ``actions`` control periods with object ``name``'s weight cancelled (the gravity
        compensation of the paper's grasp-snap window), then give it its weight back."""
        body = self.scene.objects[name].body_id
        self.data.xfrc_applied[body, 2] = -self.model.opt.gravity[2] * self.model.body_mass[body]
        self.hold(self.targets, actions)
        self.data.xfrc_applied[body] = 0.0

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
        return self.data.site_xpos[self._tip_sites]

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
        per = self._extractor.read(self.data).per_finger(1)  # the labels' contact rule (vibeact.clone.contacts)
        self.contact, self.slip_speed, self.normal_force = per.contact[0], per.slip_speed[0], per.normal_force[0]

    # ── snapshot ──
    def place_rig(self, q: np.ndarray) -> None:
        """Set the rig's 23 joints to ``q`` and every object to its nominal pose (no forward pass)."""
        self.data.qpos[self.scene.qpos_adr] = q
        for p in self.objects:
            self.set_object_pose(p.name, p.pose)

    def snapshot(self) -> Snapshot:
        mujoco.mj_getState(self.model, self.data, self._state, _STATE_SPEC)
        return Snapshot(self._state.copy(), self.targets.copy())

    def restore(self, snap: Snapshot) -> None:
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, snap.state, _STATE_SPEC)
        self.targets = snap.targets.copy()
        mujoco.mj_forward(self.model, self.data)

    def pregrasp(self, mass_scale: float = 1.0) -> None:
        """Run the task's scripted pre-grasp from the home pose on a fresh state, under the objects' nominal
        masses × ``mass_scale`` (the first reset runs it at 1.0 and snapshots the result; other scales check the
        procedure's robustness). Its draws come from :attr:`pregrasp_rng`."""
        self._compile(mass_scale=mass_scale)
        mujoco.mj_resetData(self.model, self.data)
        self.place_rig(self.scene.home_q)
        self.apply_targets(self.scene.home_q)
        mujoco.mj_forward(self.model, self.data)
        self._pregrasp()

    # ── gymnasium API ──
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        dr = self.dr
        mass_scale = float(rng.uniform(*dr.mass_scale))
        if self._snapshot is None:
            # once per env, at the nominal masses and with its own child generator (it draws nothing from the
            # episode's stream), so an episode is the same whether or not this env ran episodes before
            self.pregrasp_rng = rng.spawn(1)[0]
            self.pregrasp()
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
        self.prev_action = np.zeros(self.action_dim)
        self._task_reset()
        if self._renderer is not None:
            self._renderer.close()  # the model was recompiled
            self._renderer = None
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
        cfg = self.config
        terms["action_magnitude"] = -cfg.action_magnitude * float(action @ action)
        da = action - self.prev_action
        terms["action_smoothness"] = -cfg.action_smoothness * float(da @ da)
        self.prev_action = np.array(action, dtype=np.float64)
        reward += terms["action_magnitude"] + terms["action_smoothness"]
        info = self._info()
        info["reward_terms"] = terms
        return float(reward), info

    # ── public pieces of a step, for the deployment loop's shadow env ──
    def action_targets(self, action: np.ndarray) -> np.ndarray:
        """The 23 joint targets that ``action`` (clipped to [-1, 1]) commands from the current state."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_dim), -1.0, 1.0)
        return np.asarray(self._targets(a), dtype=np.float64)

    def held_point_cloud(self) -> np.ndarray | None:
        """The camera frame the last observation used (None before the first)."""
        return None if self._cloud is None else self._cloud.copy()

    def start_episode_at(self, q: np.ndarray) -> None:
        """Begin an episode from measured joints ``q`` (23,) instead of a reset (the real rig's shadow env):
        kinematics at ``q``, targets = ``q``, step 0, the task's per-episode bookkeeping."""
        q = np.asarray(q, dtype=np.float64)
        self.data.qpos[self.scene.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        self.targets = q.copy()
        self.t = 0
        self.prev_action = np.zeros(self.action_dim)
        self._task_reset()

    def point_cloud(self) -> np.ndarray:
        """The camera's latest frame (a new one every ``camera.every`` actions, held in between)."""
        return self._frame_cloud().copy()

    def _frame_cloud(self) -> np.ndarray:
        if self.t % self.cam.config.every == 0 or self._cloud is None:
            self._cloud = np.clip(self.cam.points(self.model, self.data, self.np_random), -1.0, 1.0)
        return self._cloud

    def render(self) -> np.ndarray | None:
        """An RGB frame (H, W, 3) uint8 of the scene (``render_mode="rgb_array"``; offscreen MuJoCo: headless
        machines need ``MUJOCO_GL=egl`` set before mujoco is imported); None for other modes."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            h, w = self.render_size
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
            cam = mujoco.MjvCamera()
            cam.lookat[:] = self.task_origin
            cam.distance, cam.azimuth, cam.elevation = self.render_view
            self._render_cam = cam
        self._renderer.update_scene(self.data, camera=self._render_cam)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    def _observation(self) -> dict[str, np.ndarray]:
        return self.obs_spec.build(self.q(), self.targets, self.z, self._frame_cloud())  # build() copies it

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
