"""Assembly of the clone scene: the xArm7 + LEAP rig, the table and the task objects, with MjSpec.

:func:`build_scene` loads the arm MJCF, attaches the hand MJCF to the arm's flange site (every hand name
gets ``RigConfig.hand_prefix``), stands the arm on a pedestal beside the table, and attaches each object
of the task (one body per object file, given a free joint) to the world frame. It returns a
:class:`Scene`: the spec, the compiled model, and the addresses that map the schema's joint vector
(``schema.JOINTS``: 7 arm then 16 hand joints) and the tracked objects onto ``qpos``/``qvel``.

World layout (metres): the arm's base stands at the origin on a pedestal whose top is level with the table
top (``TABLE_TOP_Z``); the table's centre is at ``TABLE_POS``, in front of the arm along +x, so its top
spans x 0.25 to 0.85, y -0.45 to 0.45. Gravity is -z. The simulation options are those of the paper's
simulator: ``timestep`` 1 ms, elliptic friction cones, ``impratio`` 10, the implicitfast integrator.

Objects
-------
Each :class:`ObjectPlacement` names an asset ``assets/objects/<name>.xml`` (or an explicit file): a
``<mujoco>`` with one top-level body. Its body frame is the tracked frame of that object (the frame whose
pose a recording's ``observation.object_pose.<name>`` column holds); the files' docstrings say where it is
(centre of a free object, bottom face of a fixture). Every object gets a free joint, fixtures too, so a
replay can give each one the pose and velocity of its recorded motion (a fixed object gets zero velocity).
Object names are prefixed ``<name>/`` in the model.

Free-joint convention (:meth:`Scene.set_frame`)
-----------------------------------------------
``qpos`` of a free joint is the body's world position then its orientation quaternion ``(w, x, y, z)``;
``qvel`` is the **linear velocity of the body origin in the world frame** followed by the **angular
velocity in the body's own frame** (MuJoCo's convention; ``mju_subQuat(w, q1, q0) / dt`` of successive
poses gives the latter).

Your own hand (or arm) model
----------------------------
Our MJCF files use primitive collision geometry. To replay with a calibrated hand, e.g. the official
MuJoCo Menagerie LEAP model, point the rig at it and name its joints (in ``schema.HAND_JOINTS`` order),
fingertip geoms and, if it has them, fingertip sites::

    rig = RigConfig(
        hand_xml=Path("mujoco_menagerie/leap_hand/right_hand.xml"),
        hand_joints=schema.HAND_JOINTS,  # Menagerie uses the same joint names as the schema
        fingertip_geoms={"index": ("if_tip",), "middle": ("mf_tip",), "ring": ("rf_tip",), "thumb": ("th_tip",)},
        fingertip_sites={},  # Menagerie has none: <finger>_tip_site is made at each finger's first tip geom
    )
    scene = build_scene(rig, [ObjectPlacement("cube")])

A hand whose joints carry LEAP's motor numbers (``"0"`` … ``"15"``, as in mink's example model) maps as
``hand_joints=("1", "0", "2", "3", "5", "4", "6", "7", "9", "8", "10", "11", "12", "13", "14", "15")``:
``<finger>_mcp`` is the knuckle flexion (motor 1/5/9), ``<finger>_rot`` the ab/adduction (motor 0/4/8).
The hand's root body (``hand_root_body``, ``"palm"`` in both our and Menagerie's file) is placed at
``hand_mount_pos``/``hand_mount_quat`` in the flange site's frame, replacing whatever pose the file gives it;
that mount is the one of mink's xArm + LEAP example, and both files use the same palm frame. Options of the
hand file (timestep, cone) are ignored: the scene sets its own. A fingertip may have several geoms (all
count as that fingertip in the labels). A different arm works the same way (``arm_xml``, ``arm_joints``,
``flange_site``, ``arm_base_body``).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema

#: The MJCF and grasp files shipped in the package (``vibeact/assets``); ``$VIBEACT_ASSETS`` points at another
#: folder of the same layout instead (read at import time). pip installs packages unpacked, so the resource is a
#: real folder MuJoCo can read.
ASSETS_DIR: Path = Path(os.environ.get("VIBEACT_ASSETS") or str(resources.files("vibeact") / "assets"))

#: Height of the table top above the floor (the table file's top surface) [m].
TABLE_TOP_Z: float = 0.75
#: World position of the table body (its origin is on the floor under the top's centre).
TABLE_POS: tuple[float, float, float] = (0.55, 0.0, 0.0)
#: Half sizes of the pedestal under the arm's base (a box from the floor to the base).
PEDESTAL_HALF_XY: float = 0.1

# Collision bits of our MJCF files (see the comments at the top of assets/xarm7.xml).
WORLD_COLLISION_BITS: int = 1

_DEFAULT_TIP_GEOMS: dict[str, tuple[str, ...]] = {f: (f"{f}_tip",) for f in schema.FINGERS}
_DEFAULT_TIP_SITES: dict[str, str] = {f: f"{f}_tip_site" for f in schema.FINGERS}


@dataclass(frozen=True)
class RigConfig:
    """Which robot models make up the clone and how they are put together.

    Names are those inside the model files (hand names before ``hand_prefix``).
    """

    arm_xml: Path = ASSETS_DIR / "xarm7.xml"
    hand_xml: Path = ASSETS_DIR / "leap_right.xml"
    #: Site of the arm model at the tool flange; the hand is attached there.
    flange_site: str = "attachment_site"
    hand_prefix: str = "hand/"
    #: Model joint names in ``schema.ARM_JOINTS`` order.
    arm_joints: tuple[str, ...] = schema.ARM_JOINTS
    #: Model joint names in ``schema.HAND_JOINTS`` order.
    hand_joints: tuple[str, ...] = schema.HAND_JOINTS
    #: finger -> the hand model's fingertip collision geoms (contacts of these are the tactile labels).
    fingertip_geoms: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(_DEFAULT_TIP_GEOMS))
    #: finger -> fingertip site (a finger missing here: ``<finger>_tip_site``). A site the hand model lacks is
    #: made at the finger's first fingertip geom.
    fingertip_sites: dict[str, str] = field(default_factory=lambda: dict(_DEFAULT_TIP_SITES))
    #: Root body of the hand model, and its pose in the flange site's frame (mink's xArm + LEAP example).
    hand_root_body: str = "palm"
    hand_mount_pos: tuple[float, float, float] = (0.065, -0.04, 0.0)
    hand_mount_quat: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 0.0)
    #: Root body of the arm model and where it stands in the world (on a pedestal as tall as the table).
    arm_base_body: str = "link_base"
    arm_base_pos: tuple[float, float, float] = (0.0, 0.0, TABLE_TOP_Z)


@dataclass(frozen=True)
class ObjectPlacement:
    """One object of a scene."""

    #: Asset name in ``assets/objects`` (``"cube"``, ``"surface_rig"``, ...); also the schema object name.
    name: str
    #: Initial (or fixed) world pose of the body frame: x y z qw qx qy qz.
    pose: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    #: An MJCF file to use instead of ``assets/objects/<name>.xml``.
    asset: Path | None = None


@dataclass(frozen=True)
class ObjectHandle:
    """Where an object lives in the compiled model."""

    name: str
    body_id: int
    joint_id: int
    qpos_adr: np.ndarray  # (7,) qpos addresses of the free joint: x y z qw qx qy qz
    dof_adr: np.ndarray  # (6,) qvel addresses: linear (world frame), angular (body frame)
    geom_ids: np.ndarray  # geoms of the object's body and its descendants


@dataclass
class Scene:
    """A compiled clone scene and the maps from the schema's vectors into it."""

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    rig: RigConfig
    arm_qpos_adr: np.ndarray  # (7,) in schema.ARM_JOINTS order
    arm_dof_adr: np.ndarray
    hand_qpos_adr: np.ndarray  # (16,) in schema.HAND_JOINTS order
    hand_dof_adr: np.ndarray
    #: Actuator driving each arm / hand joint, in schema order (-1 where the model has none).
    arm_actuators: np.ndarray
    hand_actuators: np.ndarray
    fingertip_geoms: dict[str, np.ndarray]  # finger -> geom ids
    fingertip_sites: dict[str, int]  # finger -> site id
    hand_geoms: np.ndarray  # every geom of the hand subtree (fingertips included)
    objects: dict[str, ObjectHandle]
    #: Arm home pose (the arm file's ``home`` keyframe, if any) and an open hand, (23,) in schema.JOINTS order.
    home_q: np.ndarray

    @property
    def qpos_adr(self) -> np.ndarray:
        """(23,) qpos addresses of ``schema.JOINTS``."""
        return np.concatenate([self.arm_qpos_adr, self.hand_qpos_adr])

    @property
    def dof_adr(self) -> np.ndarray:
        """(23,) qvel addresses of ``schema.JOINTS``."""
        return np.concatenate([self.arm_dof_adr, self.hand_dof_adr])

    def set_frame(
        self,
        data: mujoco.MjData,
        q: np.ndarray,
        qd: np.ndarray,
        object_poses: Mapping[str, np.ndarray] | None = None,
        object_vels: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Write one recorded frame into ``data.qpos``/``data.qvel`` (call ``mj_forward`` after).

        Parameters
        ----------
        q, qd
            Joint positions [rad] and velocities [rad/s], (23,) in ``schema.JOINTS`` order.
        object_poses
            Object name -> world pose (7,): x y z qw qx qy qz (the quaternion is normalised). Objects not
            named keep their current pose.
        object_vels
            Object name -> free-joint velocity (6,) in MuJoCo's convention: linear velocity of the body
            origin in the world frame [m/s], then angular velocity in the body frame [rad/s]. Every object
            not named here gets zero velocity (a fixed object).
        """
        n_arm, n = len(self.arm_qpos_adr), len(self.arm_qpos_adr) + len(self.hand_qpos_adr)
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        qd = np.asarray(qd, dtype=np.float64).reshape(-1)
        if q.shape != (n,) or qd.shape != (n,):
            raise ValueError(f"set_frame: joint positions {q.shape} / velocities {qd.shape}: expected ({n},) each, "
                             "in schema.JOINTS order (arm then hand)")
        data.qpos[self.arm_qpos_adr] = q[:n_arm]
        data.qpos[self.hand_qpos_adr] = q[n_arm:]
        data.qvel[self.arm_dof_adr] = qd[:n_arm]
        data.qvel[self.hand_dof_adr] = qd[n_arm:]
        object_poses, object_vels = object_poses or {}, object_vels or {}
        for name in (*object_poses, *object_vels):
            if name not in self.objects:
                raise KeyError(f"set_frame: object {name!r} is not in the scene; expected one of "
                               f"{sorted(self.objects)}")
        for name, h in self.objects.items():
            if name in object_poses:
                pose = np.asarray(object_poses[name], dtype=np.float64).reshape(-1)
                if pose.shape != (7,):
                    raise ValueError(f"set_frame: pose of object {name!r} has shape {pose.shape}: expected (7,) "
                                     "x y z qw qx qy qz")
                norm = np.linalg.norm(pose[3:])
                if not np.isfinite(norm) or norm < 1e-9:
                    raise ValueError(f"set_frame: pose of object {name!r} has no valid quaternion: {pose[3:]}")
                data.qpos[h.qpos_adr[:3]] = pose[:3]
                data.qpos[h.qpos_adr[3:]] = pose[3:] / norm
            if name in object_vels:
                vel = np.asarray(object_vels[name], dtype=np.float64).reshape(-1)
                if vel.shape != (6,):
                    raise ValueError(f"set_frame: velocity of object {name!r} has shape {vel.shape}: expected (6,) "
                                     "linear (world frame) then angular (body frame)")
                data.qvel[h.dof_adr] = vel
            else:
                data.qvel[h.dof_adr] = 0.0

    def episode_states(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        object_poses: Mapping[str, np.ndarray],
        object_vels: Mapping[str, np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Whole-episode ``qpos`` (frames, nq) and ``qvel`` (frames, nv) built at once (for replay loops).

        Same conventions as :meth:`set_frame`; every scene object needs a pose track (frames, 7) and a
        velocity track (frames, 6). Everything else stays at the model's ``qpos0`` and zero velocity.
        """
        q, qd = np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64)
        n = len(q)
        if q.shape != (n, len(self.qpos_adr)) or qd.shape != q.shape:
            raise ValueError(f"episode_states: joint tracks {q.shape} / {qd.shape}: expected (frames, "
                             f"{len(self.qpos_adr)}) each, in schema.JOINTS order")
        missing = sorted(set(self.objects) - set(object_poses)) + sorted(set(self.objects) - set(object_vels))
        if missing:
            raise ValueError(f"episode_states: no pose or velocity track for scene object(s) {missing}")
        qpos = np.repeat(self.model.qpos0[None], n, axis=0)
        qvel = np.zeros((n, self.model.nv))
        qpos[:, self.qpos_adr] = q
        qvel[:, self.dof_adr] = qd
        for name, h in self.objects.items():
            pose = np.asarray(object_poses[name], dtype=np.float64)
            vel = np.asarray(object_vels[name], dtype=np.float64)
            if pose.shape != (n, 7) or vel.shape != (n, 6):
                raise ValueError(f"episode_states: object {name!r} tracks {pose.shape} / {vel.shape}: expected "
                                 f"({n}, 7) poses and ({n}, 6) velocities")
            norm = np.linalg.norm(pose[:, 3:], axis=1, keepdims=True)
            if not (np.isfinite(norm) & (norm > 1e-9)).all():
                raise ValueError(f"episode_states: object {name!r} has frames without a valid quaternion")
            qpos[:, h.qpos_adr[:3]] = pose[:, :3]
            qpos[:, h.qpos_adr[3:]] = pose[:, 3:] / norm
            qvel[:, h.dof_adr] = vel
        return qpos, qvel

    def set_ctrl(self, data: mujoco.MjData, target: np.ndarray) -> None:
        """Set the position-servo targets of the 23 joints (``schema.JOINTS`` order) in ``data.ctrl``."""
        target = np.asarray(target, dtype=np.float64).reshape(-1)
        act = np.concatenate([self.arm_actuators, self.hand_actuators])
        if target.shape != act.shape:
            raise ValueError(f"set_ctrl: target has shape {target.shape}: expected {act.shape}")
        if (act < 0).any():
            missing = [j for j, a in zip(schema.JOINTS, act, strict=True) if a < 0]
            raise ValueError(f"set_ctrl: the model has no actuator for {missing}")
        data.ctrl[act] = target

    def model_hash(self) -> str:
        """sha256 of the compiled model's MJCF (``spec.to_xml()``): the same for the same rig and objects."""
        return hashlib.sha256(self.spec.to_xml().encode("utf-8")).hexdigest()


def object_asset(name: str) -> Path:
    """The MJCF file of the object asset ``name``."""
    return ASSETS_DIR / "objects" / f"{name}.xml"


def _load(path: Path, what: str) -> mujoco.MjSpec:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} MJCF not found")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise ValueError(f"{path}: cannot parse the {what} MJCF: {e}") from e


def _set_options(spec: mujoco.MjSpec) -> None:
    spec.option.timestep = 1.0 / schema.SIM_PHYSICS_HZ
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _add_world(spec: mujoco.MjSpec, rig: RigConfig) -> None:
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(0.0, 0.0, 0.05), rgba=(0.8, 0.8, 0.82, 1))
    world.add_light(name="sun", pos=(0.5, 0.0, 3.0), dir=(0.0, 0.0, -1.0),
                    type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    x, y, z = rig.arm_base_pos
    if z > 0:
        world.add_geom(name="pedestal", type=mujoco.mjtGeom.mjGEOM_BOX, pos=(x, y, z / 2),
                       size=(PEDESTAL_HALF_XY, PEDESTAL_HALF_XY, z / 2), rgba=(0.3, 0.3, 0.32, 1))


def _single_body(spec: mujoco.MjSpec, path: Path) -> mujoco.MjsBody:
    bodies = spec.worldbody.bodies
    if len(bodies) != 1:
        raise ValueError(f"{path}: an object file must hold exactly one top-level body, found {len(bodies)}")
    return bodies[0]


def _subtree(model: mujoco.MjModel, root: int) -> np.ndarray:
    inside = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):  # parents come before children
        inside[b] = b == root or (b > 0 and inside[model.body_parentid[b]])
    return np.flatnonzero(inside)


def _geoms_of(model: mujoco.MjModel, bodies: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.isin(model.geom_bodyid, bodies)).astype(np.int64)


def _joint_ids(model: mujoco.MjModel, names: Sequence[str], file: Path, part: str, prefix: str = "") -> np.ndarray:
    ids = []
    for name in names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + name)
        if jid < 0:
            raise ValueError(f"{file}: no {part} joint {name!r}; RigConfig.{part}_joints must name the model's "
                             f"joints in schema order")
        if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"{file}: {part} joint {name!r} is not a hinge or slide joint")
        ids.append(jid)
    return np.asarray(ids, dtype=np.int64)


def _actuators_of(model: mujoco.MjModel, joints: np.ndarray) -> np.ndarray:
    out = np.full(len(joints), -1, dtype=np.int64)
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            hit = np.flatnonzero(joints == model.actuator_trnid[a, 0])
            if len(hit) and out[hit[0]] < 0:
                out[hit[0]] = a
    return out


def build_scene(
    rig: RigConfig = RigConfig(),  # noqa: B008 - frozen dataclass
    objects: Sequence[ObjectPlacement] = (),
    *,
    table: bool = True,
) -> Scene:
    """Assemble and compile the clone scene: the rig, the table (if ``table``) and ``objects``."""
    if len(rig.arm_joints) != schema.NUM_ARM_JOINTS or len(rig.hand_joints) != schema.NUM_HAND_JOINTS:
        raise ValueError(f"RigConfig: {len(rig.arm_joints)} arm and {len(rig.hand_joints)} hand joints: expected "
                         f"{schema.NUM_ARM_JOINTS} and {schema.NUM_HAND_JOINTS} (schema.JOINTS)")
    if set(rig.fingertip_geoms) != set(schema.FINGERS):
        raise ValueError(f"RigConfig.fingertip_geoms has fingers {sorted(rig.fingertip_geoms)}: expected "
                         f"{list(schema.FINGERS)}")
    names = [p.name for p in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"build_scene: object names must be unique, got {names}")
    if table and "table" in names:
        raise ValueError("build_scene: 'table' is part of the scene already (table=True)")

    spec = _load(rig.arm_xml, "arm")
    _set_options(spec)
    home_arm = None
    for key in list(spec.keys):
        if key.name == "home" and len(key.qpos) == len(rig.arm_joints):
            home_arm = np.asarray(key.qpos, dtype=np.float64).copy()
        spec.delete(key)  # arm-only keyframes do not fit the assembled model
    base = spec.body(rig.arm_base_body)
    if base is None:
        raise ValueError(f"{rig.arm_xml}: no body {rig.arm_base_body!r} (RigConfig.arm_base_body)")
    base.pos = rig.arm_base_pos

    flange = spec.site(rig.flange_site)
    if flange is None:
        raise ValueError(f"{rig.arm_xml}: no site {rig.flange_site!r} (RigConfig.flange_site)")
    hand = _load(rig.hand_xml, "hand")
    palm = hand.body(rig.hand_root_body)
    if palm is None:
        raise ValueError(f"{rig.hand_xml}: no body {rig.hand_root_body!r} (RigConfig.hand_root_body)")
    palm.pos = rig.hand_mount_pos
    palm.quat = rig.hand_mount_quat
    spec.attach(hand, site=flange, prefix=rig.hand_prefix)

    _add_world(spec, rig)
    if table:
        path = object_asset("table")
        tspec = _load(path, "table")
        body = _single_body(tspec, path)
        body.pos = TABLE_POS
        spec.attach(tspec, frame=spec.worldbody.add_frame(), prefix="table/")

    object_bodies: dict[str, str] = {}
    for p in objects:
        path = Path(p.asset) if p.asset is not None else object_asset(p.name)
        schema.object_pose_key(p.name)  # the name must be a valid schema object name
        if len(p.pose) != 7:
            raise ValueError(f"ObjectPlacement {p.name!r}: pose has {len(p.pose)} values: expected 7 "
                             "(x y z qw qx qy qz)")
        ospec = _load(path, f"object {p.name!r}")
        body = _single_body(ospec, path)
        object_bodies[p.name] = f"{p.name}/{body.name}"
        body.pos = p.pose[:3]
        body.quat = p.pose[3:]
        if not any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in body.joints):
            if len(body.joints):
                raise ValueError(f"{path}: the object body has joints; an object body must be free (no joints or "
                                 "one free joint)")
            body.add_freejoint()
        spec.attach(ospec, frame=spec.worldbody.add_frame(), prefix=f"{p.name}/")

    hp = rig.hand_prefix
    tip_geom_names = {f: tuple(hp + g for g in rig.fingertip_geoms[f]) for f in schema.FINGERS}
    site_names = {f: hp + rig.fingertip_sites.get(f, f"{f}_tip_site") for f in schema.FINGERS}
    missing_sites = [f for f in schema.FINGERS if spec.site(site_names[f]) is None]
    model = _compile(spec, rig)
    if missing_sites:  # make a site at each such finger's first tip geom, then compile again
        for f in missing_sites:
            gname = tip_geom_names[f][0]
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, gname)
            if gid < 0:
                raise ValueError(f"{rig.hand_xml}: no fingertip geom {gname[len(hp):]!r} for the {f} finger "
                                 "(RigConfig.fingertip_geoms)")
            body = spec.body(model.body(model.geom_bodyid[gid]).name)
            body.add_site(name=site_names[f], pos=model.geom_pos[gid].copy(), group=4)
        model = _compile(spec, rig)

    arm_j = _joint_ids(model, rig.arm_joints, rig.arm_xml, "arm")
    hand_j = _joint_ids(model, rig.hand_joints, rig.hand_xml, "hand", prefix=hp)
    tips: dict[str, np.ndarray] = {}
    for f in schema.FINGERS:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in tip_geom_names[f]]
        if not ids or min(ids) < 0:
            raise ValueError(f"{rig.hand_xml}: fingertip geoms {rig.fingertip_geoms[f]} of the {f} finger not all "
                             "found (RigConfig.fingertip_geoms)")
        tips[f] = np.asarray(ids, dtype=np.int64)
    sites = {f: int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_names[f])) for f in schema.FINGERS}
    palm_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, hp + rig.hand_root_body)
    hand_geoms = _geoms_of(model, _subtree(model, palm_id))

    handles: dict[str, ObjectHandle] = {}
    for p in objects:
        bid = int(model.body(object_bodies[p.name]).id)
        jid = int(model.body_jntadr[bid])
        qa, da = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
        handles[p.name] = ObjectHandle(
            name=p.name, body_id=bid, joint_id=jid, qpos_adr=np.arange(qa, qa + 7), dof_adr=np.arange(da, da + 6),
            geom_ids=_geoms_of(model, _subtree(model, bid)),
        )

    home_q = np.zeros(schema.NUM_JOINTS)
    if home_arm is not None:
        home_q[: schema.NUM_ARM_JOINTS] = home_arm
    return Scene(
        spec=spec, model=model, rig=rig,
        arm_qpos_adr=model.jnt_qposadr[arm_j].astype(np.int64), arm_dof_adr=model.jnt_dofadr[arm_j].astype(np.int64),
        hand_qpos_adr=model.jnt_qposadr[hand_j].astype(np.int64),
        hand_dof_adr=model.jnt_dofadr[hand_j].astype(np.int64),
        arm_actuators=_actuators_of(model, arm_j), hand_actuators=_actuators_of(model, hand_j),
        fingertip_geoms=tips, fingertip_sites=sites, hand_geoms=hand_geoms, objects=handles, home_q=home_q,
    )


def _compile(spec: mujoco.MjSpec, rig: RigConfig) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as e:
        raise ValueError(f"cannot compile the clone scene (arm {rig.arm_xml}, hand {rig.hand_xml}): {e}") from e
