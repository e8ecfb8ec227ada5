"""The climbs as the paper defines them: walk the fingers down a held object so that it climbs up through the hand
(``cracker_climb``: the cracker box; ``peg_climb``: the paper's Can Climb, a held cylinder).

Table S.4: 23-D action (7 arm + 16 hand), the arm frozen (its 7 components are accepted and ignored: action scale
0), the hand components target deltas (``base.HAND_DELTA`` per unit).

Pre-grasp ("Pre-grasp procedure (climb tasks)"), scripted, run once per env instance (its snapshot is restored
every episode): (1) home settle, (2) translate to a standoff above and behind the object at a safe height,
(3) rotate the palm to the side orientation and descend, (4) drive in to the grasp pose, (5) pre-close the fingers
to the authored pre-close pose, (6) a force-thresholded close (each finger moves from its touch pose to its
press pose until its normal force on the object reaches ``close_force``) and the lift (palm up by ``lift``).
The arm waypoints and hand poses are authored offline (``python -m vibeact.envs.authoring <task>`` writes
``assets/grasps/<task>.json``); the drive-in and the lift are solved online by mink from where the object is. The
object's initial xy (±1.5 cm) and yaw (±10°) are drawn before that one pre-grasp (Table S.3).

Per episode: the wrist re-randomisation (Table S.3): the palm turned about its local z by U(−90°, 90°) and moved
by U(±4 cm) in xy and U(−1, 6) cm in z, reached through mink over ``wrist_periods`` control periods with the grasp
held, then ``wrist_settle`` periods.

Reward ("Reward Functions", :class:`ClimbConfig`), from the pose at the episode's start: climb progress
``+500·Δz_best`` (new best height of the object, one-sided ratchet), per-finger advance ``+1000·Δa_best`` (new
best descent of each touching fingertip along the object's body axis), hold ``+0.02·min(n_tips, 5)``, drop
``−50`` once when the object falls more than 15 cm below its start, success ``+100`` once when Δz ≥ 0.12 m
(cracker) / 0.10 m (can) with ≥ 2 fingertips on it; plus the base's shared action terms.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement
from vibeact.envs import base
from vibeact.envs.base import GRIP_FRICTION, HAND_DELTA, RigEnv, TaskConfig
from vibeact.envs.camera import CameraConfig
from vibeact.envs.ik import PALM_SITE, MinkArm

_HAND = slice(schema.NUM_ARM_JOINTS, schema.NUM_JOINTS)
#: Palm-site orientation of the side grasp (columns: the site's x, y, z in the world): fingers (site x) along
#: world +y, the palm normal (site −z) toward +x (the object), the site's y down.
SIDE_ROT = np.stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]], axis=1)
#: Where the object stands before the pre-grasp (world xy) [m].
OBJECT_XY = (0.55, 0.0)
#: Phases 2-3: standoff behind the object (−x) and the safe height above the table [m]; waypoints per phase.
STANDOFF = 0.10
SAFE_Z = 0.30
WAYPOINTS = 8


@dataclass(frozen=True)
class ClimbConfig(TaskConfig):
    """The climbs' reward, thresholds and pre-grasp settings (paper values, or ours where it is silent)."""

    #: +progress·Δz_best [per m] (paper: 500).
    progress: float = 500.0
    #: +advance·Δa_best per fingertip [per m] of new descent along the object's axis (paper: 1000).
    advance: float = 1000.0
    #: +hold·min(n_tips, hold_cap) per action (paper: 0.02, 5).
    hold: float = 0.02
    hold_cap: int = 5
    #: −50 once when the object is more than drop_below under its start height (paper: 15 cm).
    drop: float = -50.0
    drop_below: float = 0.15
    #: +100 once at Δz ≥ success_dz with ≥ min_tips fingertips on the object (paper: 0.12 m cracker, 0.10 m can).
    success: float = 100.0
    success_dz: float = 0.12
    min_tips: int = 2
    #: Ours: the close's force threshold per finger [N], its periods, the lift [m] and its periods.
    close_force: float = 1.5
    close_periods: int = 40
    lift: float = 0.20
    lift_periods: int = 60
    #: Ours: control periods of the per-episode wrist move and of the settling after it.
    wrist_periods: int = 30
    wrist_settle: int = 10


@dataclass(frozen=True)
class ClimbObject:
    """The held object: asset, half sizes (its own frame, z up), the palm's offset from it at the grasp."""

    name: str
    half: tuple[float, float, float]
    #: Palm-site position relative to the object's centre at the grasp (world, nominal yaw) [m].
    palm_offset: tuple[float, float, float]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, dtype=np.float64), float(angle))
    return q


def _mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def grasp_path(task: str) -> Path:
    return base.GRASPS_DIR / f"{task}.json"


def load_grasp(task: str) -> dict[str, np.ndarray]:
    shapes = {"standoff": (WAYPOINTS, 7), "descend": (WAYPOINTS, 7), "hand_preclose": (16,), "hand_touch": (16,),
              "hand_press": (16,)}
    raw = base.load_grasp(grasp_path(task), shapes, task)
    return {key: np.asarray(raw[key], dtype=np.float64) for key in shapes}


class ClimbEnv(RigEnv):
    """Walk the fingertips down the held object so that it climbs up through the frozen hand."""

    task: str = ""
    obj: ClimbObject
    action_dim = schema.NUM_JOINTS
    config_class = ClimbConfig
    config: ClimbConfig
    camera = CameraConfig(pos=(1.00, -0.45, 1.35), lookat=(0.52, 0.0, 1.02), fovy_deg=45.0,
                          crop_min=(-0.25, -0.25, -0.05), crop_max=(0.25, 0.25, 0.45))

    def __init__(self, *args, grasp: dict | None = None, **kwargs) -> None:
        self.grasp = grasp if grasp is not None else load_grasp(self.task)
        super().__init__(*args, **kwargs)
        self.ik = MinkArm(PALM_SITE, "site", orientation_cost=1.0)
        self.wrist = np.zeros(4)  # the episode's wrist draw: yaw [rad], dx, dy, dz [m]
        self.object_offset = np.zeros(3)  # the pre-grasp's object draw: dx, dy [m], yaw [rad]
        self._book()

    def _book(self) -> None:
        self.z0 = 0.0
        self._best_z = 0.0
        self._best_a = np.zeros(schema.NUM_FINGERS)
        self._dropped_latch = self._drop_paid = self._succeeded = False
        self.on_object = np.zeros(schema.NUM_FINGERS, dtype=bool)

    # ── measurements ──
    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xpos[self._palm_site].copy(), self.data.site_xmat[self._palm_site].reshape(3, 3).copy()

    def object_contacts(self) -> np.ndarray:
        """(4,) bool: which fingertips touch the held object."""
        return self.tips_touching(self.obj.name)

    def object_forces(self) -> np.ndarray:
        """(4,) normal force [N] of each fingertip on the held object."""
        out = np.zeros(schema.NUM_FINGERS)
        mask = self._geoms_of[self.obj.name]
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            for a, b in ((0, 1), (1, 0)):
                f = self._finger_of_geom[c.geom[a]]
                if f >= 0 and mask[c.geom[b]]:
                    mujoco.mj_contactForce(self.model, self.data, i, f6)
                    out[f] += abs(f6[0])
        return out

    def tip_axial(self) -> np.ndarray:
        """(4,) each fingertip's coordinate along the object's body axis (its z) from its centre [m]."""
        pose = self.object_pose()
        return (self.tip_positions() - pose[:3]) @ _mat(pose[3:])[:, 2]

    def object_z(self) -> float:
        return float(self.object_pose()[2])

    # ── pre-grasp ──
    def _move_arm(self, path: np.ndarray, periods: int) -> None:
        for q_arm in path:
            t = self.targets.copy()
            t[: schema.NUM_ARM_JOINTS] = q_arm
            self.move(t, periods)

    def _ik_path(self, pos: np.ndarray, rot: np.ndarray, steps: int, iters: int = 40) -> np.ndarray:
        """Arm waypoints (steps, 7) from the current targets to the palm pose (pos, rot), by mink."""
        start = self.ik.start(self.targets)
        p0, q0 = start.translation(), start.rotation().wxyz
        q1 = np.zeros(4)
        mujoco.mju_mat2Quat(q1, np.asarray(rot, dtype=np.float64).ravel())
        if q0 @ q1 < 0:
            q1 = -q1
        out = []
        for k in range(1, steps + 1):
            s = k / steps
            q = (1 - s) * q0 + s * q1  # nlerp: the steps are small
            out.append(self.ik.solve(p0 + s * (np.asarray(pos) - p0), _mat(q / np.linalg.norm(q)), iters))
        return np.stack(out)

    def _pregrasp(self) -> None:
        g, cfg, dr = self.grasp, self.config, self.dr
        rng = self.pregrasp_rng
        # the object's pose, drawn once (Table S.3: ±1.5 cm xy, ±10° yaw, climbs)
        dxy = rng.uniform(-dr.object_xy, dr.object_xy, 2) if dr.object_xy > 0 else np.zeros(2)
        yaw = float(rng.uniform(-dr.object_yaw, dr.object_yaw)) if dr.object_yaw > 0 else 0.0
        self.object_offset = np.array([*dxy, yaw])
        pose = np.asarray(self.objects[0].pose, dtype=np.float64).copy()
        pose[:2] += dxy
        pose[3:] = _quat_mul(_axis_angle([0, 0, 1], yaw), pose[3:])
        self.set_object_pose(self.obj.name, pose)
        mujoco.mj_forward(self.model, self.data)
        self.hold(self.targets, 10)  # 1 home settle; the thumb tucked (open, it hangs below the table top) at
        t = self.targets.copy()  # its pre-close pose, clear of the object in the drive-in
        t[_HAND][12:] = g["hand_preclose"][12:]
        self.move(t, 8)
        self._move_arm(g["standoff"], 6)  # 2 standoff at the safe height
        self.hold(self.targets, 10)
        self._move_arm(g["descend"], 6)  # 3 rotate + descend
        self.hold(self.targets, 15)
        palm = pose[:3] + _mat(pose[3:]) @ np.asarray(self.obj.palm_offset)  # 4 drive in (online: the drawn pose)
        rot = _mat(_axis_angle([0, 0, 1], yaw)) @ SIDE_ROT
        self._reach(palm, rot)
        t = self.targets.copy()  # 5 pre-close
        t[_HAND] = g["hand_preclose"]
        self.move(t, 8)
        self._force_close(g["hand_touch"], g["hand_press"], cfg.close_force, cfg.close_periods)  # 6 close
        self._reach(self.palm_pose()[0] + [0.0, 0.0, cfg.lift], rot, steps=cfg.lift_periods // 3)  # ... and lift

    def _reach(self, palm: np.ndarray, rot: np.ndarray, steps: int = 6, corrections: int = 2) -> None:
        """Move the palm site to (palm, rot) along an IK path, then re-aim ``corrections`` times by the measured
        position error (the arm's servos sag under gravity, by centimetres in the side orientation)."""
        aim = np.asarray(palm, dtype=np.float64).copy()
        self._move_arm(self._ik_path(aim, rot, steps), 5)
        self.hold(self.targets, 10)
        for _ in range(corrections):
            aim += palm - self.palm_pose()[0]
            self._move_arm(self._ik_path(aim, rot, 2), 5)
            self.hold(self.targets, 10)

    def _force_close(self, touch: np.ndarray, press: np.ndarray, force: float, periods: int) -> None:
        """Each finger moves from the touch pose toward the press pose until its normal force on the object
        reaches ``force`` (then it holds), at most ``periods`` control periods. A finger that touches waits
        (holds) until the thumb and another finger touch too: a light standing object tips over under one
        unopposed fingertip long before the threshold (ours)."""
        t = self.targets.copy()
        s = np.zeros(schema.NUM_FINGERS)
        t[_HAND] = touch
        self.move(t, 6)
        for _ in range(periods):
            f = self.object_forces()
            on = f > 0.0
            opposed = on[3] and on[:3].any()
            grow = (f < force) if opposed else ~on
            if not grow.any():
                break
            s[grow] = np.minimum(s[grow] + 1.0 / periods * 2.0, 1.0)
            for i in range(schema.NUM_FINGERS):
                sl = slice(schema.NUM_ARM_JOINTS + 4 * i, schema.NUM_ARM_JOINTS + 4 * i + 4)
                t[sl] = touch[4 * i: 4 * i + 4] + s[i] * (press[4 * i: 4 * i + 4] - touch[4 * i: 4 * i + 4])
            self.hold(t, 1)

    # ── per episode ──
    def _randomize(self, rng: np.random.Generator) -> None:
        dr, cfg = self.dr, self.config
        yaw = float(rng.uniform(-dr.wrist_yaw, dr.wrist_yaw)) if dr.wrist_yaw > 0 else 0.0
        dxy = rng.uniform(-dr.wrist_xy, dr.wrist_xy, 2) if dr.wrist_xy > 0 else np.zeros(2)
        dz = float(rng.uniform(*dr.wrist_z)) if dr.wrist_z[1] > dr.wrist_z[0] else 0.0
        self.wrist = np.array([yaw, *dxy, dz])
        if not (yaw or dxy.any() or dz):
            return
        p, r = self.palm_pose()
        rot = r @ _mat(_axis_angle([0, 0, 1], yaw))  # about the palm site's own z
        # a waypoint every 3 periods (move() ramps linearly between them): a third of the IK solves
        self._move_arm(self._ik_path(p + [*dxy, dz], rot, max(1, cfg.wrist_periods // 3), iters=8), 3)
        self.hold(self.targets, cfg.wrist_settle)

    def _task_reset(self) -> None:
        self._book()
        self.z0 = self._best_z = self.object_z()
        self._best_a = self.tip_axial()
        self.on_object = self.object_contacts()

    def _targets(self, action: np.ndarray) -> np.ndarray:
        out = self.targets.copy()  # the arm components are ignored: the arm is frozen (action scale 0)
        out[_HAND] += HAND_DELTA * action[schema.NUM_ARM_JOINTS:]
        return out

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        cfg = self.config
        self.on_object = on = self.object_contacts()
        terms = {"progress": 0.0, "advance": 0.0, "hold": 0.0, "drop": 0.0, "success": 0.0}
        if self._dropped():
            if not self._drop_paid:
                terms["drop"], self._drop_paid = cfg.drop, True
            return float(sum(terms.values())), terms
        z = self.object_z()
        if z > self._best_z:
            terms["progress"] = cfg.progress * (z - self._best_z)
            self._best_z = z
        a = self.tip_axial()
        gain = np.where(on, np.maximum(self._best_a - a, 0.0), 0.0)  # descent along the axis, touching tips
        terms["advance"] = cfg.advance * float(gain.sum())
        self._best_a = np.where(on, np.minimum(self._best_a, a), self._best_a)
        terms["hold"] = cfg.hold * min(int(on.sum()), cfg.hold_cap)
        if not self._succeeded and z - self.z0 >= cfg.success_dz and on.sum() >= cfg.min_tips:
            terms["success"], self._succeeded = cfg.success, True
        return float(sum(terms.values())), terms

    def _success(self) -> bool:
        return self._succeeded and not self._dropped()

    def _dropped(self) -> bool:
        if not self._dropped_latch:
            self._dropped_latch = self.object_z() < self.z0 - self.config.drop_below
        return self._dropped_latch


@dataclass(frozen=True)
class PegClimbConfig(ClimbConfig):
    success_dz: float = 0.10


CRACKER = ClimbObject("cracker_box", (0.08, 0.03, 0.105), palm_offset=(-0.10, -0.02, 0.05))
CAN = ClimbObject("climb_can", (0.03, 0.03, 0.11), palm_offset=(-0.06, -0.02, 0.05))


class CrackerClimbEnv(ClimbEnv):
    """Climb the held cracker box (``vibeact/CrackerClimb-v0``)."""

    task = "cracker_climb"
    obj = CRACKER
    objects = (ObjectPlacement(CRACKER.name, (*OBJECT_XY, TABLE_TOP_Z + CRACKER.half[2], 1.0, 0.0, 0.0, 0.0)),)
    object_friction = {CRACKER.name: GRIP_FRICTION}
    task_origin = (OBJECT_XY[0], OBJECT_XY[1], TABLE_TOP_Z + 0.25)


class PegClimbEnv(ClimbEnv):
    """Climb the held cylinder (the paper's Can Climb; ``vibeact/PegClimb-v0``)."""

    task = "peg_climb"
    obj = CAN
    config_class = PegClimbConfig
    objects = (ObjectPlacement(CAN.name, (*OBJECT_XY, TABLE_TOP_Z + CAN.half[2], 1.0, 0.0, 0.0, 0.0)),)
    object_friction = {CAN.name: GRIP_FRICTION}
    task_origin = (OBJECT_XY[0], OBJECT_XY[1], TABLE_TOP_Z + 0.25)


ENVS: dict[str, type[ClimbEnv]] = {"cracker_climb": CrackerClimbEnv, "peg_climb": PegClimbEnv}
