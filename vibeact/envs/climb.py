"""Finger climbing: walk the fingertips up the side of an upright object (``cracker_climb``, ``peg_climb``).

Our reading of the task (the paper's appendix, with its reward formulas, was not available to us): the object
stands upright on the table — the cracker box (0.16 x 0.06 x 0.21 m) with its wide face towards the robot, the
square peg (0.03 x 0.03 x 0.10 m) with one face towards the robot — and a thin fixed **backstop** (a mocap
box, :data:`BACKSTOP_GAP` behind the object's far face, :attr:`ClimbObject.backstop` of its height) stands
behind it, so that pressing the fingertips on the near face cannot push the object away or tip it over
backwards. The hand comes from above: palm vertical and facing the object (+x), **fingers hanging down**
(palm x → world −z), the finger bases :attr:`ClimbObject.palm_height` above the table and the palm origin
:data:`PALM_REACH` in front of the near face. The fingertips then touch the near face LOW (about 30 % of the
object's height) with little knuckle flexion, and the finger can climb by flexing: more pip/dip curl with the
knuckle following moves the contact up the face to about 95 % of the finger-base height (0.79 of the box,
0.9 of the peg), well above the success height. The cracker box is touched by index, middle and ring side by
side; the peg (3 cm wide) by index and middle converged onto its face with their ab/adduction joints
(±0.12 rad: the tips are then ~28 mm apart, as close as they go before their distal links touch, so the pair
must sit within ~1 mm of the face's centre). The peg's backstop is a U cradle: two side walls
(:attr:`ClimbObject.cradle` long, :data:`CRADLE_GAP` clear of the peg's sides) stop it sliding or turning sideways.

Scripted six-phase pre-grasp (run once per env instance; resets restore its snapshot):

1. open the hand (arm at home);
2. approach: palm above and behind the object (a joint-space path to the mink IK solution);
3. descend to the final height (behind the face, fingertips clear of it);
4. move in until the palm origin is :data:`PALM_REACH` in front of the face;
5. close the chosen fingers along a fixed closing direction each (:data:`CLOSE_DIR`, scaled by ``s``) until
   each tip touches, then press by :data:`PRESS_S` more (adaptive: each finger stops at its own touch);
6. settle with the targets held.

For the peg (:attr:`ClimbObject.press_force` set) phase 5 is force-targeted instead (:meth:`ClimbEnv.press_fingers`):
each finger closes until it touches, starts from its measured knuckle plus :data:`PRESS_S`, then its closing value
follows the error between its normal force on the peg and ``press_force`` (1.5 N); meanwhile both ab/adduction
targets turn together so the pair's mean lateral position follows the face's centre. It ends once both tips
are within :data:`PRESS_TOL` of the force and the pair within :data:`CENTRE_TOL` of the centre for
:data:`PRESS_SETTLED` periods (at most :data:`PRESS_PERIODS`; typically 15-25).

The arm configurations of phases 2–4 and the fingers' authored touch values ``s`` are made once by
``python -m vibeact.envs.authoring <task>`` (``vibeact/envs/authoring/climb.py``), which rewrites
``assets/grasps/<task>.json`` (the JSON says how it was made); phase 5 starts from :data:`BACKOFF_S` before the
authored touch.

Action (23-D, ``schema.JOINTS`` order)
--------------------------------------
The arm is frozen after the pre-grasp: the 7 arm components are accepted (the action space of the paper's
climb tasks is 23-D) and ignored. The 16 hand components are target deltas, ``base.HAND_DELTA`` rad at
``|a| = 1``, added to the current hand targets.

Reward (ours; every weight is a named constant below)
-----------------------------------------------------
Heights are in the object's frame, measured from its bottom face and divided by its height (0 bottom, 1 top).
"In contact" means a fingertip geom touches one of the object's geoms.

* climb progress ``W_PROGRESS * clip(h̄_t − h̄_{t−1}, ±PROGRESS_CLIP)`` where h̄ is the mean height of the
  fingertips in contact (the previous value carried over while no tip touches);
* finger advance ``W_ADVANCE * Σ_f clip(Δz_f, 0, ADVANCE_CLIP)`` over the fingers in contact now and at the
  previous step (upward tip motion while touching: sliding up);
* hold ``W_HOLD`` per step while ≥ ``MIN_CONTACTS`` fingertips touch the object;
* drop ``W_DROP`` per step while the object is dropped: tilted more than :data:`MAX_TILT` from upright, or
  pushed more than :data:`MAX_SHIFT` (horizontally) from its episode start;
* success ``W_SUCCESS`` per step while successful: h̄ ≥ :data:`SUCCESS_HEIGHT` with ≥ ``MIN_CONTACTS`` tips
  in contact and the object not dropped.

After a drop the episode continues (fixed length) without progress, advance, hold or success reward. Progress
and advance are clipped per step, so the return is bounded. The pre-grasp starts at h̄ ≈ 0.3;
:data:`SUCCESS_HEIGHT` 0.7 is reachable by flexing (see ``tests/envs/test_climb.py``: a scripted finger walk
earns positive climb progress).

Randomisation
-------------
After the snapshot restore, :meth:`ClimbEnv._randomize` moves the object *and its backstop* by half of
``dr.pose_xy`` / ``dr.pose_yaw`` (the arm is frozen, so the offset must stay small), backs the touching fingers
off by :data:`BACKOFF_S` (joint positions set directly: no impact) and re-runs the adaptive close of phase 5
(at most :data:`RECLOSE_PERIODS` control periods; the peg: the force-targeted close above, with the fingers first
turned by the face's sideways offset / :data:`ROT_GAIN`), so every episode starts with the fingertips lightly
touching whatever the offset. Object masses: :attr:`ClimbObject.mass` overrides the asset's (set in the task).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement
from vibeact.envs import base
from vibeact.envs.base import HAND_DELTA, Randomization, RigEnv, TaskConfig
from vibeact.envs.camera import CameraConfig

# ── reward weights and thresholds (ours) ──
W_PROGRESS = 20.0
PROGRESS_CLIP = 0.02  # of the object's height per step
W_ADVANCE = 20.0
ADVANCE_CLIP = 0.005  # m per finger per step
W_HOLD = 0.1
W_DROP = -1.0
W_SUCCESS = 1.0
MIN_CONTACTS = 2
SUCCESS_HEIGHT = 0.7  # mean contact height, fraction of the object's height (the pre-grasp starts at ~0.3)
MAX_TILT = np.deg2rad(20.0)
MAX_SHIFT = 0.05  # m, horizontal

# ── pre-grasp geometry ──
#: Palm body orientation (world): fingers (palm x) down, palm normal (−palm z) towards +x (the object).
PALM_ROT = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
#: Near face of the object minus the palm origin's x at phases 4–6 [m] (tips touch with ~0.3 rad knuckle flex).
PALM_REACH = 0.07
APPROACH_BACK = 0.06
APPROACH_UP = 0.10
OBJECT_X = 0.52  # near face of the object (world x) [m]
APPROACH_WAYPOINTS = 8
#: Authoring: IK re-aims that cancel the arm's steady-state sag (the JSON records the remaining palm error).
IK_CORRECTIONS = 2
#: Backstop: a fixed (mocap) box behind the object's far face.
BACKSTOP_GAP = 0.001  # m
BACKSTOP_THICK = 0.01  # half thickness [m]
CRADLE_GAP = 0.002  # clearance between a cradle side wall and the object's side [m]

# ── phase 5: adaptive close along CLOSE_DIR (per finger: mcp, pip, dip; rot is set per object) ──
CLOSE_DIR = np.array([0.8, 0.3, 0.3])  # rad at s = 1
#: Closing speed (per control period), press past first touch, back-off before re-closing (units of s).
CLOSE_DS = 0.01
PRESS_S = 0.01  # 0.008 rad of knuckle past the measured touch: ≈ 1.5 N per tip (kp 20 N m/rad)
BACKOFF_S = 0.08
RECLOSE_PERIODS = 20

# ── force-targeted close (objects with ``press_force``: the peg) ──
#: Knuckle s change per newton of force error per control period (≈ half of the finger's compliance: the knuckle
#: servo is kp 20 N m/rad on a ~0.09 m lever, 0.0045 rad/N ≈ 0.0056 in s), the force tolerance [N], the control
#: periods all closing fingers must stay within it, and the period limit of the close.
PRESS_GAIN = 0.003
PRESS_TOL = 0.6
PRESS_SETTLED = 3
PRESS_PERIODS = 40
#: Lateral tip motion (world y) per rad of ab/adduction of index and middle, fingers down (measured: 0.09 m/rad);
#: the per-episode re-close turns both fingers by Δy / ROT_GAIN so the tips follow the face's sideways offset, and
#: during the close the pair is centred on the face: both turn by CENTRE_GAIN · (face y − mean tip y) / ROT_GAIN
#: per period (at most CENTRE_STEP rad). Index and middle cannot converge closer than ~28 mm (their distal links
#: touch), so on the 30 mm peg face the pair must be centred within ~1 mm.
ROT_GAIN = 0.09
CENTRE_GAIN = 0.5
CENTRE_STEP = 0.02
CENTRE_TOL = 0.001  # m

GRASP_DIR = base.GRASPS_DIR
_HAND = slice(schema.NUM_ARM_JOINTS, schema.NUM_JOINTS)
_FINGER_NAMES = schema.FINGERS


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


@dataclass(frozen=True)
class ClimbObject:
    """The climbed object: asset, size, where the hand goes, which fingers touch it."""

    name: str
    #: Half sizes in the object's own frame (x, y, z); z is up.
    half: tuple[float, float, float]
    #: World y of the palm origin (which fingers face the object).
    palm_y: float
    #: Palm origin height above the table at phases 3–6 [m] (the finger bases are ~7 mm above it).
    palm_height: float
    #: Fingers (indices into schema.FINGERS) that close on the object.
    fingers: tuple[int, ...]
    #: Ab/adduction targets (index, middle, ring rot) of phase 5 (converge on a thin object).
    rot: tuple[float, float, float]
    #: Backstop height as a fraction of the object's height, and its half width (world y) [m].
    backstop: float
    backstop_half_y: float
    #: Object mass set by the task [kg] (None: the asset's).
    mass: float | None = None
    #: Force-targeted close [N] (None: close to touch and press by PRESS_S): each closing finger is servoed to this
    #: normal force on the object, and the tips follow the face's sideways offset (ab/adduction) each episode.
    press_force: float | None = None
    #: Side walls of the backstop (a U cradle) [m]: how far they reach forward along the object's sides (0: none).
    cradle: float = 0.0

    def pose(self) -> tuple[float, ...]:
        # yaw 90°: the object's x (its long horizontal side) along world y, its thickness along world x
        hx = self.half[1]
        q = _yaw_quat(np.pi / 2)
        return (OBJECT_X + hx, 0.0, TABLE_TOP_Z + self.half[2], *q)


def _climb_randomization() -> Randomization:
    # NOT the paper's Table S.3 yet: this standing-object climb cannot re-close on an object moved by the paper's
    # ±1.5 cm / ±10° or hold it under U(0.5, 1.5) friction; its rewrite as the paper's held-object climb (wrist
    # re-randomisation included) is open (docs/tasks.md)
    return Randomization(friction_scale=(0.7, 1.3), mass_scale=(0.8, 1.2), object_xy=0.01, object_yaw=0.1,
                         wrist_yaw=0.0, wrist_xy=0.0, wrist_z=(0.0, 0.0))


@dataclass(frozen=True)
class ClimbConfig(TaskConfig):
    """The climbs' configuration (their reward weights are still the module constants below: see docs/tasks.md)."""

    randomization: Randomization = field(default_factory=_climb_randomization)


class ClimbEnv(RigEnv):
    """Walk the fingertips up an upright object's side without tipping it or pushing it away."""

    task: str = ""
    obj: ClimbObject
    action_dim = schema.NUM_JOINTS
    config_class = ClimbConfig
    camera = CameraConfig(pos=(0.95, -0.45, 1.15), lookat=(0.50, 0.0, 0.86), fovy_deg=40.0)

    def __init__(self, *args, **kwargs) -> None:
        self._grasp = load_grasp(self.task)
        if self.obj.mass is not None:
            self.object_mass = {self.obj.name: self.obj.mass}
        super().__init__(*args, **kwargs)
        self._post_init()

    def _post_init(self) -> None:
        self.height = 2.0 * self.obj.half[2]
        self.on_object = np.zeros(schema.NUM_FINGERS, dtype=bool)
        self._stop = int(self.model.body("climb_backstop").mocapid[0])
        self._rot = np.array(self.obj.rot, dtype=float)  # per-episode ab/adduction targets of the closing fingers

    # ── model: the backstop is a mocap body appended last (no geom or body ids move) ──
    def _edit_spec(self) -> None:
        hx, hy, hz = self.obj.half[1], self.obj.backstop_half_y, self.obj.backstop * self.obj.half[2]
        x = OBJECT_X + 2 * hx + BACKSTOP_GAP + BACKSTOP_THICK
        stop = self.mjspec.worldbody.add_body(name="climb_backstop", mocap=True, pos=(x, 0.0, TABLE_TOP_Z + hz + 0.001))
        stop.add_geom(name="climb_backstop", type=mujoco.mjtGeom.mjGEOM_BOX, size=(BACKSTOP_THICK, hy, hz),
                      rgba=(0.45, 0.45, 0.5, 1), friction=(0.6, 0.005, 0.0001))
        if self.obj.cradle > 0.0:  # side walls reaching forward along the object's sides, CRADLE_GAP clear of them
            half_x = 0.5 * self.obj.cradle
            for side in (-1.0, 1.0):
                stop.add_geom(name=f"climb_cradle_{'lr'[side > 0]}", type=mujoco.mjtGeom.mjGEOM_BOX,
                              size=(half_x, BACKSTOP_THICK, hz),
                              pos=(-BACKSTOP_THICK - BACKSTOP_GAP - half_x,
                                   side * (self.obj.half[0] + CRADLE_GAP + BACKSTOP_THICK), 0.0),
                              rgba=(0.45, 0.45, 0.5, 1), friction=(0.6, 0.005, 0.0001))

    # ── measurements ──
    def object_contacts(self) -> np.ndarray:
        """(4,) bool: which fingertips touch the climbed object (penetrating contacts)."""
        return self.tips_touching(self.obj.name)

    def tip_heights(self) -> np.ndarray:
        """(4,) fingertip heights in the object's frame, 0 at its bottom face, 1 at its top."""
        pose = self.object_pose()
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, pose[3:])
        local = (self.tip_positions() - pose[:3]) @ mat.reshape(3, 3)
        return (local[:, 2] + self.obj.half[2]) / self.height

    def tilt(self) -> float:
        """Angle between the object's z axis and the world's z [rad]."""
        w, x, y, _ = self.object_pose()[3:]
        zz = 1.0 - 2.0 * (x * x + y * y)
        return float(np.arccos(np.clip(zz, -1.0, 1.0)))

    def shift(self) -> float:
        return float(np.linalg.norm(self.object_pose()[:2] - self._start_xy))

    def contact_height(self) -> float | None:
        """Mean height of the fingertips touching the object (None when none touches)."""
        if not self.on_object.any():
            return None
        return float(self.tip_heights()[self.on_object].mean())

    # ── phase 5 (also the per-episode re-close) ──
    def finger_config(self, finger: int, s: float) -> np.ndarray:
        """(4,) hand joint targets of ``finger`` at closing value ``s`` (0: open)."""
        mcp, pip, dip = CLOSE_DIR * s
        return np.array([mcp, self._rot[finger], pip, dip])

    def close_fingers(self, s_start: np.ndarray, periods: int) -> np.ndarray:
        """Adaptive close: from ``s_start`` (per closing finger) raise each finger's ``s`` by :data:`CLOSE_DS`
        per control period until its tip touches the object, then add :data:`PRESS_S`; returns the final ``s``.
        Objects with a ``press_force`` use :meth:`press_fingers` instead."""
        if self.obj.press_force is not None:
            return self.press_fingers(s_start, PRESS_PERIODS)
        s = np.array(s_start, dtype=float)
        pressed = np.zeros(len(s), dtype=bool)
        t = self.targets.copy()
        settled = 0
        for _ in range(periods):
            on = self.object_contacts()
            for i, f in enumerate(self.obj.fingers):
                if on[f] and not pressed[i]:  # freeze at the measured knuckle (the target leads it), then press
                    pressed[i] = True
                    s[i] = self.data.qpos[self.scene.hand_qpos_adr[4 * f]] / CLOSE_DIR[0] + PRESS_S
                elif not on[f]:  # not (or no longer) touching: keep closing
                    pressed[i] = False
                    s[i] += CLOSE_DS
                base = schema.NUM_ARM_JOINTS + 4 * f
                t[base: base + 4] = self.finger_config(f, s[i])
            settled = settled + 1 if on[list(self.obj.fingers)].all() else 0
            if settled >= 3:
                break
            self.hold(t, 1)
        return s

    def object_forces(self) -> np.ndarray:
        """(4,) normal force [N] of each fingertip on the climbed object (solver contact forces)."""
        out = np.zeros(schema.NUM_FINGERS)
        d = self.data
        n = d.ncon
        if not n:
            return out
        con = d.contact
        g, adr = con.geom[:n], con.efc_address[:n]
        mask = self._geoms_of[self.obj.name]
        for a, b in ((0, 1), (1, 0)):
            f = self._finger_of_geom[g[:, a]]
            hit = (f >= 0) & mask[g[:, b]] & (adr >= 0)
            np.add.at(out, f[hit], d.efc_force[adr[hit]])
        return out

    def press_fingers(self, s_start: np.ndarray, periods: int) -> np.ndarray:
        """Force-targeted close: from ``s_start`` each closing finger closes by :data:`CLOSE_DS` per control period
        until its tip touches the object, is set to its measured knuckle plus :data:`PRESS_S` at first touch, then
        follows the force error (:data:`PRESS_GAIN` per newton,
        at most :data:`CLOSE_DS` per period) towards ``obj.press_force``; stops once every closing tip has been
        within :data:`PRESS_TOL` of it for :data:`PRESS_SETTLED` consecutive periods. Returns the final ``s``."""
        target = float(self.obj.press_force)
        fingers = list(self.obj.fingers)
        s = np.array(s_start, dtype=float)
        touched = np.zeros(len(s), dtype=bool)
        t = self.targets.copy()
        settled = 0
        for _ in range(periods):
            on = self.object_contacts()
            force = self.object_forces()
            err = self._face_centre_y() - float(self.tip_positions()[fingers, 1].mean())
            self._rot[fingers] += float(np.clip(CENTRE_GAIN * err / ROT_GAIN, -CENTRE_STEP, CENTRE_STEP))
            for i, f in enumerate(fingers):
                if not on[f]:
                    s[i] += CLOSE_DS
                elif not touched[i]:  # first touch: from the measured knuckle (the target leads it), press lightly
                    s[i] = self.data.qpos[self.scene.hand_qpos_adr[4 * f]] / CLOSE_DIR[0] + PRESS_S
                else:
                    s[i] += float(np.clip(PRESS_GAIN * (target - force[f]), -CLOSE_DS, CLOSE_DS))
                touched[i] |= bool(on[f])
                base = schema.NUM_ARM_JOINTS + 4 * f
                t[base: base + 4] = self.finger_config(f, s[i])
            good = (on[fingers].all() and np.abs(force[fingers] - target).max() <= PRESS_TOL
                    and abs(err) <= CENTRE_TOL)
            settled = settled + 1 if good else 0
            if settled >= PRESS_SETTLED:
                break
            self.hold(t, 1)
        return s

    # ── hooks ──
    def _pregrasp(self) -> None:
        self._arm_phases()
        self._set_fingers(np.asarray(self._grasp["touch_s"]) - BACKOFF_S, move=True)  # 5 close and press
        self.close_fingers(np.asarray(self._grasp["touch_s"]) - BACKOFF_S, RECLOSE_PERIODS)
        self.hold(self.targets, 6)  # 6 settle

    def _set_fingers(self, s: np.ndarray, move: bool = False) -> None:
        t = self.targets.copy()
        for i, f in enumerate(self.obj.fingers):
            base = schema.NUM_ARM_JOINTS + 4 * f
            t[base: base + 4] = self.finger_config(f, s[i])
        if move:
            self.move(t, 8)
        else:  # teleport the fingers (no impact), targets follow
            adr = self.scene.hand_qpos_adr
            dadr = self.scene.hand_dof_adr
            self.data.qpos[adr] = t[_HAND]
            self.data.qvel[dadr] = 0.0
            self.apply_targets(t)

    def _arm_phases(self) -> None:
        """Phases 1–4: open the hand, approach, descend, move in."""
        g = self._grasp
        t = self.targets.copy()
        t[_HAND] = 0.0
        for f in range(3):
            t[schema.NUM_ARM_JOINTS + 4 * f + 1] = self.obj.rot[f]
        self.move(t, 5)  # 1 open
        for q_arm in g["approach"]:  # 2 approach along the authored joint-space path
            t = t.copy()
            t[: schema.NUM_ARM_JOINTS] = q_arm
            self.move(t, 4)
        for key, n in (("descend", 12), ("move_in", 10)):  # 3, 4
            t = t.copy()
            t[: schema.NUM_ARM_JOINTS] = g[key]
            self.move(t, n, settle=4)

    def _randomize(self, rng: np.random.Generator) -> None:
        dx, dy = rng.uniform(-0.5 * self.dr.object_xy, 0.5 * self.dr.object_xy, 2)
        dyaw = rng.uniform(-0.5 * self.dr.object_yaw, 0.5 * self.dr.object_yaw)
        self._rot = np.array(self.obj.rot, dtype=float)
        if dx == dy == dyaw == 0.0:
            return
        # object and backstop move together (rotation about the object's centre)
        pose = self.object_pose()
        rot = _yaw_quat(dyaw)
        d = self.data
        rel = d.mocap_pos[self._stop] - pose[:3]
        c, s_ = np.cos(dyaw), np.sin(dyaw)
        rel = np.array([c * rel[0] - s_ * rel[1], s_ * rel[0] + c * rel[1], rel[2]])
        pose[0] += dx
        pose[1] += dy
        pose[3:] = _quat_mul(rot, pose[3:])
        d.mocap_pos[self._stop] = pose[:3] + rel
        d.mocap_quat[self._stop] = _quat_mul(rot, d.mocap_quat[self._stop])
        face_y = self._face_centre_y()
        self.set_object_pose(self.obj.name, pose)
        if self.obj.press_force is not None:  # the tips follow the face sideways (ab/adduction)
            mujoco.mj_kinematics(self.model, self.data)
            self._rot[list(self.obj.fingers)] += (self._face_centre_y() - face_y) / ROT_GAIN
        s0 = self._touch_s() - BACKOFF_S
        self._set_fingers(s0)
        mujoco.mj_forward(self.model, self.data)
        self.close_fingers(s0, RECLOSE_PERIODS)

    def _face_centre_y(self) -> float:
        """World y of the centre of the object's near face (its local +y face: world −x at the nominal yaw)."""
        pose = self.object_pose()
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, pose[3:])
        return float(pose[1] + self.obj.half[1] * mat[4])

    def _touch_s(self) -> np.ndarray:
        """Current closing value of each closing finger (from its knuckle target)."""
        return np.array([self.targets[schema.NUM_ARM_JOINTS + 4 * f] / CLOSE_DIR[0] for f in self.obj.fingers])

    def _task_reset(self) -> None:
        self._start_xy = self.object_pose()[:2].copy()
        self.on_object = self.object_contacts()
        self._tips = self.tip_positions()
        h = self.contact_height()
        self._h_prev = float(h) if h is not None else 0.0

    def _targets(self, action: np.ndarray) -> np.ndarray:
        out = self.targets.copy()  # arm components of the action are ignored: the arm is frozen
        out[_HAND] += HAND_DELTA * action[schema.NUM_ARM_JOINTS:]
        return out

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        prev_on, prev_tips = self.on_object, self._tips
        self.on_object = self.object_contacts()
        self._tips = self.tip_positions()
        h = self.contact_height()
        dropped = self._dropped()
        terms = {"progress": 0.0, "advance": 0.0, "hold": 0.0, "drop": 0.0, "success": 0.0}
        if dropped:
            terms["drop"] = W_DROP
        else:
            if h is not None:
                terms["progress"] = W_PROGRESS * float(np.clip(h - self._h_prev, -PROGRESS_CLIP, PROGRESS_CLIP))
            both = self.on_object & prev_on
            dz = np.clip(self._tips[:, 2] - prev_tips[:, 2], 0.0, ADVANCE_CLIP)
            terms["advance"] = W_ADVANCE * float(dz[both].sum())
            if self.on_object.sum() >= MIN_CONTACTS:
                terms["hold"] = W_HOLD
            if self._success():
                terms["success"] = W_SUCCESS
        if h is not None:
            self._h_prev = h
        return float(sum(terms.values())), terms

    def _success(self) -> bool:
        if self.on_object.sum() < MIN_CONTACTS or self._dropped():
            return False
        h = self.contact_height()
        return h is not None and h >= SUCCESS_HEIGHT

    def _dropped(self) -> bool:
        if not hasattr(self, "_start_xy"):
            return False
        return self.tilt() > MAX_TILT or self.shift() > MAX_SHIFT


CRACKER = ClimbObject("cracker_box", (0.08, 0.03, 0.105), palm_y=-0.038, palm_height=0.17, fingers=(0, 1, 2),
                      rot=(0.0, 0.0, 0.0), backstop=0.7, backstop_half_y=0.09)
PEG = ClimbObject("peg", (0.015, 0.015, 0.05), palm_y=-0.015, palm_height=0.145, fingers=(0, 1),
                  rot=(0.12, -0.12, 0.0), backstop=0.8, backstop_half_y=0.03, mass=0.25, press_force=1.5,
                  cradle=0.02)


class CrackerClimbEnv(ClimbEnv):
    """Climb the wide face of the upright cracker box (``vibeact/CrackerClimb-v0``)."""

    task = "cracker_climb"
    obj = CRACKER
    objects = (ObjectPlacement(CRACKER.name, CRACKER.pose()),)
    task_origin = (OBJECT_X, 0.0, TABLE_TOP_Z)


class PegClimbEnv(ClimbEnv):
    """Climb the upright square peg (index and middle on its near face; ``vibeact/PegClimb-v0``)."""

    task = "peg_climb"
    obj = PEG
    objects = (ObjectPlacement(PEG.name, PEG.pose()),)
    task_origin = (OBJECT_X, 0.0, TABLE_TOP_Z)


ENVS: dict[str, type[ClimbEnv]] = {"cracker_climb": CrackerClimbEnv, "peg_climb": PegClimbEnv}


# ── authored grasps ──
def grasp_path(task: str) -> Path:
    return GRASP_DIR / f"{task}.json"


def load_grasp(task: str) -> dict[str, np.ndarray]:
    shapes = {"approach": (APPROACH_WAYPOINTS, 7), "descend": (7,), "move_in": (7,),
              "touch_s": (len(ENVS[task].obj.fingers),)}
    raw = base.load_grasp(grasp_path(task), shapes, task)
    return {key: np.asarray(raw[key], dtype=np.float64) for key in shapes}
