"""peg_in_hole: insert a pre-grasped cylinder sideways into a hole (the paper's Peg in Hole; 19-D: palm xyz + hand).

Scene: the ``cylinder_peg`` (r 15 mm, 100 mm long, friction inflated to 1.0 as the paper's nominal is) held
horizontally, its axis along world +y, pinched between the thumb and the index and middle fingertips; the hole
fixture is a world-fixed (mocap) block with a blind square bore (:data:`HOLE_HALF_WIDTH`, :data:`HOLE_DEPTH`
deep); each episode places it on the held peg's axis (near-horizontal), the bore's mouth :data:`MOUTH_GAP` ahead
of the peg's tip.

Pre-grasp (Table S.4: authored grasp snap): the arm and hand are set to the authored joint configuration
(``assets/grasps/peg_in_hole.json``, written by ``python -m vibeact.envs.authoring peg_in_hole``), the peg to its
authored pose in the palm frame, the hand's targets to the authored squeeze; then ``snap_settle`` control
periods with the peg's weight cancelled (gravity compensation during the snap window) and ``release_settle``
without. Each episode restores that snapshot and repeats the gravity-compensated window with the episode's
drawn mass and friction, so the fingers re-engage before the policy acts.

Action (19,) in [-1, 1]: ``a[:3]`` moves the commanded palm-site position (world, relative xyz delta, the palm's
orientation locked, :class:`vibeact.envs.ik.PalmIK`), at most the slow-start cap per action: 3 mm ramping
linearly to 5 mm over the first 1.2 s (80 actions); ``a[3:]`` are hand target deltas (``base.HAND_DELTA``).

Reward (:class:`PegInHoleConfig`): ``-distance · ‖tip − goal‖`` (goal: the bore's axis at 80 % of its depth) and
``depth · d / D`` (insertion depth d past the mouth, within the bore's cross-section) until success; +500 once
when the tip first passes 80 % of the depth; −200 once on a drop (the peg pulled more than ``drop_distance`` from
its authored place in the hand or turned more than ``drop_tilt`` in it); after a drop every task term is zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement
from vibeact.envs import base
from vibeact.envs.base import FIXTURE_PRIORITY, HAND_DELTA, Randomization, RigEnv, TaskConfig
from vibeact.envs.camera import CameraConfig
from vibeact.envs.ik import PalmActions, PalmIK

GRASP_FILE: Path = base.GRASPS_DIR / "peg_in_hole.json"
PEG = "cylinder_peg"

# ── geometry (assets/objects/cylinder_peg.xml; the fixture is built in _edit_spec) ──
PEG_RADIUS = 0.015
PEG_HALF_LENGTH = 0.05
#: Half width of the square bore (2 mm clearance around the peg) and its depth [m].
HOLE_HALF_WIDTH = 0.017
HOLE_DEPTH = 0.025
#: Gap between the peg's tip and the bore's mouth at the start of an episode, along the peg's axis [m].
MOUTH_GAP = 0.03
#: The fixture: a square tube around the bore on a stand (its frame: origin at the mouth's centre, +y into the
#: bore), walls WALL thick (thin, so the fingers and palm holding the peg clear it), the stand reaching BLOCK_BOTTOM
#: below the axis (down to the table) [m].
WALL = 0.004
BLOCK_HALF_X = HOLE_HALF_WIDTH + WALL
BLOCK_TOP = HOLE_HALF_WIDTH + WALL
BLOCK_BOTTOM = 0.16
BACK_WALL = 0.01
HOLE_BODY = "side_hole"
#: Friction of the fixture; its geoms have priority, so the peg–bore contacts use it and not the peg's inflated
#: (grip) friction: a smooth bore (ours).
BORE_FRICTION = 0.3
#: Palm-site position of the authored grasp (world) [m].
PALM_START = (0.424, -0.019, 0.972)

# ── action ──
WORKSPACE_LO = (-0.06, -0.08, -0.06)
WORKSPACE_HI = (0.06, 0.08, 0.06)


def _peg_randomization() -> Randomization:
    return Randomization(friction_scale=(0.8, 1.2))


@dataclass(frozen=True)
class PegInHoleConfig(TaskConfig):
    """peg_in_hole's reward, thresholds and ranges (paper values, or ours where it is silent)."""

    #: Table S.3: the friction band is narrowed to U(0.8, 1.2)·μ0 for peg-in-hole.
    randomization: Randomization = field(default_factory=_peg_randomization)
    #: Ours: dense progress -distance·‖tip − goal‖ [per m] ("negative distance to a goal pose", Sec. 3.4).
    distance: float = 10.0
    #: Ours: insertion-depth shaping +depth·d/D per action.
    depth: float = 2.0
    #: One-shot success bonus when the tip first passes ``success_fraction`` of the hole depth (paper: +500, 80 %).
    success: float = 500.0
    success_fraction: float = 0.8
    #: One-shot drop penalty (paper: −200); dropped: the peg off its place in the hand by more than
    #: ``drop_distance`` [m] or turned in it by more than ``drop_tilt`` [rad] (ours).
    drop: float = -200.0
    drop_distance: float = 0.04
    drop_tilt: float = float(np.deg2rad(45.0))
    #: Slow-start ramp of the wrist xyz delta cap (paper: 3 → 5 mm/step over ~1.2 s).
    ramp_start: float = 0.003
    ramp_end: float = 0.005
    ramp_seconds: float = 1.2
    #: Control periods of the snap window with the peg's gravity compensated, then without (ours: "a few").
    snap_settle: int = 10
    release_settle: int = 5
    #: Ours, off by default (Table S.3 randomises no pose for peg-in-hole): hole xy offset [m] (uniform ±).
    hole_xy: float = 0.0


def load_grasp(path: Path = GRASP_FILE) -> dict:
    return base.load_grasp(path, {"arm_q": (7,), "hand_q": (16,), "hand_targets": (16,), "peg_in_palm": (7,)},
                           "peg_in_hole")


def _mat(quat: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat))
    return m.reshape(3, 3)


class PegInHoleEnv(PalmActions, RigEnv):
    """Insert the held cylinder sideways into the bore: palm xyz through mink IK + 16 hand joints."""

    objects = (ObjectPlacement(PEG, (0.50, 0.25, TABLE_TOP_Z + PEG_RADIUS, 1.0, 0.0, 0.0, 0.0)),)
    task_origin = (0.49, 0.06, TABLE_TOP_Z + 0.15)
    camera = CameraConfig(pos=(0.95, -0.30, 1.20), lookat=(0.49, 0.06, 0.90), fovy_deg=38.0,
                          crop_min=(-0.15, -0.15, -0.12), crop_max=(0.15, 0.15, 0.15))
    action_dim = 3 + schema.NUM_HAND_JOINTS
    workspace_lo, workspace_hi = WORKSPACE_LO, WORKSPACE_HI
    config_class = PegInHoleConfig
    config: PegInHoleConfig

    def __init__(self, *args, grasp: dict | None = None, **kwargs) -> None:
        self.grasp = grasp or load_grasp()
        self.ik = PalmIK()
        super().__init__(*args, **kwargs)
        self.palm_step = self.config.ramp_start
        self._hole = int(self.model.body(HOLE_BODY).mocapid[0])
        self._peg_rel = np.asarray(self.grasp["peg_in_palm"], dtype=np.float64)
        #: The authored peg axis in the palm frame (constant: the drop check runs twice every action).
        self._peg_axis_rel = _mat(self._peg_rel[3:])[:, 2]
        self._book(dropped=False)

    def _book(self, dropped: bool) -> None:
        self._dropped_latch = dropped
        self._drop_paid = dropped
        self._succeeded = False

    # ── the fixture: a world-fixed block with a blind square bore, appended last (no ids move) ──
    def _edit_spec(self) -> None:
        w, d = HOLE_HALF_WIDTH, HOLE_DEPTH
        body = self.mjspec.worldbody.add_body(name=HOLE_BODY, mocap=True, pos=(0.5, 0.1, TABLE_TOP_Z + 0.15))
        boxes = {  # name: (centre, half size) in the fixture frame
            "back": ((0.0, d + BACK_WALL / 2, (BLOCK_TOP - BLOCK_BOTTOM) / 2),
                     (BLOCK_HALF_X, BACK_WALL / 2, (BLOCK_TOP + BLOCK_BOTTOM) / 2)),
            "below": ((0.0, d / 2, -(BLOCK_BOTTOM + w) / 2), (BLOCK_HALF_X, d / 2, (BLOCK_BOTTOM - w) / 2)),
            "above": ((0.0, d / 2, (BLOCK_TOP + w) / 2), (BLOCK_HALF_X, d / 2, (BLOCK_TOP - w) / 2)),
            "left": ((-(BLOCK_HALF_X + w) / 2, d / 2, 0.0), ((BLOCK_HALF_X - w) / 2, d / 2, w)),
            "right": (((BLOCK_HALF_X + w) / 2, d / 2, 0.0), ((BLOCK_HALF_X - w) / 2, d / 2, w)),
        }
        for name, (pos, size) in boxes.items():
            body.add_geom(name=f"{HOLE_BODY}_{name}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size,
                          rgba=(0.5, 0.5, 0.55, 1), friction=(BORE_FRICTION, 0.005, 0.0001), priority=FIXTURE_PRIORITY)

    # ── geometry ──
    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Palm-site world position (3,) and rotation (3, 3)."""
        return self.data.site_xpos[self._palm_site].copy(), self.data.site_xmat[self._palm_site].reshape(3, 3).copy()

    def _peg_world(self, rel: np.ndarray) -> np.ndarray:
        p, r = self.palm_pose()
        rq = np.zeros(4)
        mujoco.mju_mat2Quat(rq, r.ravel())
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, rq, rel[3:])
        return np.concatenate([p + r @ rel[:3], q])

    def peg_axis(self) -> np.ndarray:
        """Unit axis of the peg toward its tip (its local +z), world."""
        return _mat(self.object_pose(PEG)[3:])[:, 2]

    def peg_tip(self) -> np.ndarray:
        """Centre of the peg's leading end face (world)."""
        return self.object_pose(PEG)[:3] + PEG_HALF_LENGTH * self.peg_axis()

    def hole_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The bore's mouth centre (3,) and the fixture's rotation (3, 3): its +y points into the bore."""
        return self.data.mocap_pos[self._hole].copy(), _mat(self.data.mocap_quat[self._hole])

    def set_hole(self, mouth: np.ndarray, axis: np.ndarray) -> None:
        """Put the bore's mouth centre at ``mouth`` (world), the bore along ``axis`` (world; its x stays level)."""
        y = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
        x = np.cross(y, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.stack([x, y, np.cross(x, y)], axis=1).ravel())
        self.data.mocap_pos[self._hole] = mouth
        self.data.mocap_quat[self._hole] = quat
        mujoco.mj_forward(self.model, self.data)

    def goal(self) -> np.ndarray:
        """Where the tip should go: on the bore's axis, ``success_fraction`` of the depth past the mouth."""
        mouth, r = self.hole_frame()
        return mouth + self.config.success_fraction * HOLE_DEPTH * r[:, 1]

    def insertion_depth(self) -> float:
        """How far the tip is past the mouth along the bore [m], 0 outside the bore's cross-section."""
        mouth, r = self.hole_frame()
        local = r.T @ (self.peg_tip() - mouth)
        inside = abs(local[0]) < HOLE_HALF_WIDTH and abs(local[2]) < HOLE_HALF_WIDTH
        return float(np.clip(local[1], 0.0, HOLE_DEPTH)) if inside else 0.0

    def peg_touches(self) -> np.ndarray:
        """(4,) bool: which fingertips touch the peg."""
        return self.tips_touching(PEG)

    def peg_in_palm(self) -> tuple[float, float]:
        """(distance [m], angle [rad]) of the peg from its authored place in the palm frame."""
        p, r = self.palm_pose()
        pose = self.object_pose(PEG)
        dist = float(np.linalg.norm(r.T @ (pose[:3] - p) - self._peg_rel[:3]))
        axis = r.T @ _mat(pose[3:])[:, 2]
        return dist, float(np.arccos(np.clip(axis @ self._peg_axis_rel, -1.0, 1.0)))

    # ── hooks ──
    def _pregrasp(self) -> None:
        g, cfg = self.grasp, self.config
        q = self.scene.home_q.copy()
        q[: schema.NUM_ARM_JOINTS] = g["arm_q"]
        q[schema.NUM_ARM_JOINTS:] = g["hand_q"]
        self.data.qpos[self.scene.qpos_adr] = q
        self.data.qvel[:] = 0.0
        targets = q.copy()
        targets[schema.NUM_ARM_JOINTS:] = g["hand_targets"]
        self.apply_targets(targets)
        mujoco.mj_forward(self.model, self.data)
        self.set_object_pose(PEG, self._peg_world(self._peg_rel))
        mujoco.mj_forward(self.model, self.data)
        self.hold_weightless(PEG, cfg.snap_settle)
        self.hold(self.targets, cfg.release_settle)

    def _randomize(self, rng: np.random.Generator) -> None:
        cfg = self.config
        # the snap window again with this episode's mass and friction (the snapshot is the snapped state)
        self.hold_weightless(PEG, cfg.snap_settle)
        # the bore on the held peg's settled axis (the paper's pre-grasp tilts the peg: the axis is near-horizontal,
        # not exactly), the mouth MOUTH_GAP ahead of the tip
        axis = self.peg_axis()
        mouth = self.peg_tip() + MOUTH_GAP * axis
        if cfg.hole_xy > 0 and self.dr.object_xy > 0:
            mouth[:2] += rng.uniform(-cfg.hole_xy, cfg.hole_xy, 2)
        self.set_hole(mouth, axis)

    def _task_reset(self) -> None:
        self._palm_reset()
        self._book(dropped=False)

    def ramp(self) -> float:
        """The wrist xyz delta cap [m] for the action about to be applied (the slow-start ramp)."""
        cfg = self.config
        frac = min(1.0, self.t * schema.CONTROL_DT / cfg.ramp_seconds)
        return cfg.ramp_start + (cfg.ramp_end - cfg.ramp_start) * frac

    def _targets(self, action: np.ndarray) -> np.ndarray:
        return self._palm_targets(action, HAND_DELTA, self.ramp())

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        cfg = self.config
        terms = {"distance": 0.0, "depth": 0.0, "success": 0.0, "drop": 0.0}
        if self._dropped():
            if not self._drop_paid:
                terms["drop"], self._drop_paid = cfg.drop, True
            return float(sum(terms.values())), terms
        depth = self.insertion_depth()
        terms["distance"] = -cfg.distance * float(np.linalg.norm(self.peg_tip() - self.goal()))
        terms["depth"] = cfg.depth * depth / HOLE_DEPTH
        if not self._succeeded and depth >= cfg.success_fraction * HOLE_DEPTH - 1e-12:
            terms["success"], self._succeeded = cfg.success, True
        return float(sum(terms.values())), terms

    def _success(self) -> bool:
        return self._succeeded and not self._dropped()

    def _dropped(self) -> bool:
        if not self._dropped_latch:
            dist, angle = self.peg_in_palm()
            self._dropped_latch = dist > self.config.drop_distance or angle > self.config.drop_tilt
        return self._dropped_latch
