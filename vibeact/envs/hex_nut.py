"""hex_nut_fingers: spin the hex nut on the bolt clockwise with the fingertips (19-D: palm xyz + 16 hand joints).

Scene: the ``nut`` (free hexagonal ring, 0.05 m across flats, 0.02 m thick) on the smooth shaft of the ``bolt``
fixture. The bolt keeps its free joint but is pinned by mass (:data:`BOLT_MASS`). :meth:`HexNutFingersEnv._edit_spec`
changes the assembled MjSpec once, before the first compile:

* the nut's six side boxes get their intended orientations (``assets/objects/nut.xml`` writes radians without
  ``<compiler angle="radian"/>``, so MuJoCo reads them as degrees and the hole shrinks to ~3 mm: the shaft then
  sits 9 mm deep in the nut; the fix is idempotent once the asset is corrected);
* the shaft becomes a capsule of the same radius and top (analytic box-capsule contacts instead of the general
  convex cylinder-box test for six boxes every substep);
* a world-fixed collar is added as the last body (no geom ids shift): a large sphere (:data:`COLLAR_RADIUS`,
  invisible, static so the depth camera ignores it) on the shaft axis whose top carries the nut's hole rim
  with the nut's top face flush with the shaft top (:data:`NUT_REST_Z`), where the hanging fingers reach it. It
  collides with the nut only (:data:`COLLAR_BIT`): six sphere-box contacts, normals within ~7 deg of vertical.
  The nut still collides with the shaft (no exclude), so it stays on it.

Pre-grasp (Table S.4: authored grasp snap, once per env instance; ``assets/grasps/hex_nut_fingers.json``, made by
``python -m vibeact.envs.authoring hex_nut_fingers``): the arm and hand are set to the authored settled joints
(palm down, above and -x of the nut; index / middle / ring fingertips beside the nut's side flats, targets pressing
lightly, thumb open), then :data:`SETTLE_ACTIONS` control periods. Moving the palm +y drags the tips along the
flats and turns the nut clockwise seen from above.

The nut turns on a **hinge** (the paper's nut env): two ``connect`` equality constraints pin two points of the
nut's axis to the bolt's axis, so only the rotation about it is free (the nut keeps its free joint, as every
object of the clone does); θ_hinge is the nut's yaw.

Action (19,): palm xyz delta (:data:`PALM_STEP` at |a| = 1, via :class:`vibeact.envs.ik.PalmIK` with one IK
iteration per action, orientation held, within :data:`WORKSPACE_LO`/:data:`WORKSPACE_HI` of the start) and 16
hand target deltas (``base.HAND_DELTA`` at |a| = 1).

Reward (the paper's "Nut and nut_fingers", :class:`HexNutConfig`): ``+8·(−θ̇)₊`` (clockwise spin rate [rad/s]),
``+1`` per fingertip on the nut per action, ``−0.1·‖q_hand − q*‖²`` (q*: the authored grip), ``−15`` once on a
drop, ``−50`` per metre of the wrist above its ceiling; the fingers variant adds ``+200·ΔR_best`` (ratchet on the
best clockwise revolutions so far), ``+5·min(R, 1)``, ``+500`` per clockwise revolution of each touching
fingertip about the axis (ratchet per finger) and a hold-with-freshness bonus. Dropped (ours: a hinged nut cannot
fall): no fingertip on the nut for ``drop_actions`` consecutive actions. Success (ours): R ≥ ``success_revolutions``.
Randomisation: the assembly (bolt, nut, hinge, collar) moved by ±1.5 cm in xy per episode, the arm following it
(the authored grasp is relative to the nut).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement
from vibeact.envs import base
from vibeact.envs.base import FIXTURE_PRIORITY, GRIP_FRICTION, HAND_DELTA, RigEnv, TaskConfig
from vibeact.envs.camera import CameraConfig
from vibeact.envs.ik import PalmActions, PalmIK

GRASP_FILE: Path = base.GRASPS_DIR / "hex_nut_fingers.json"

BOLT_XY = (0.55, 0.0)
#: Shaft top above the bolt origin, shaft radius, nut half thickness, inner flat radius of the nut's hole [m].
SHAFT_TOP_Z = 0.09
SHAFT_RADIUS = 0.011
NUT_HALF_THICKNESS = 0.01
NUT_HOLE_RADIUS = 0.012
#: Nut centre above the bolt origin when resting on the collar: its top face flush with the shaft's top [m].
NUT_REST_Z = SHAFT_TOP_Z - NUT_HALF_THICKNESS
#: The collar: a world-fixed sphere on the shaft axis whose top carries the nut's hole rim (large, so that the
#: contact normals at the rim are within ~7 deg of vertical and the nut cannot be pushed over it).
COLLAR_RADIUS = 0.1
COLLAR_SOLREF = (0.005, 1.0)
COLLAR_Z = NUT_REST_Z - NUT_HALF_THICKNESS - float(np.sqrt(COLLAR_RADIUS**2 - NUT_HOLE_RADIUS**2))
COLLAR_FRICTION = 0.2
SHAFT_FRICTION = 0.3
#: Collision bit of the collar (the nut's geoms accept it; nothing else does).
COLLAR_BIT = 128
BOLT_MASS = 20.0

#: Palm site of the authored grasp (world) [m]: above and -x of the nut, fingers hanging down beside it.
PALM_START = (0.45, -0.0126, TABLE_TOP_Z + 0.18)
SETTLE_ACTIONS = 30
SETTLE_RESET = 10

PALM_STEP = 0.003
#: mink iterations per action (the palm moves ≤ 3 mm per action; one iteration tracks it).
IK_ITERATIONS = 1
WORKSPACE_LO = (-0.04, -0.04, -0.03)
WORKSPACE_HI = (0.04, 0.04, 0.04)

#: The shaft (0.011) in the hole (0.012 flats, 0.0139 corners) allows < 3 mm of play.
DROP_RADIAL = 0.01
#: Points of the nut's axis pinned to the bolt's axis by the hinge constraints (nut frame, z) [m].
HINGE_ANCHORS = (-NUT_HALF_THICKNESS, NUT_HALF_THICKNESS)
#: The hinge constraints are stiffer than the default (0.02 s) so a shove tilts the nut by < 3°.
HINGE_SOLREF = (0.005, 1.0)


@dataclass(frozen=True)
class HexNutConfig(TaskConfig):
    """hex_nut_fingers' reward, thresholds and ranges (paper values, or ours where it is silent)."""

    #: +spin·(−θ̇_hinge)₊ [per rad/s] (paper: 8).
    spin: float = 8.0
    #: +contact per fingertip on the nut per action (paper: 1).
    contact: float = 1.0
    #: −grip·‖q_hand − q*‖² (paper: 0.1).
    grip: float = 0.1
    #: One-shot drop penalty (paper: −15); dropped (ours): no fingertip on the nut for ``drop_actions`` actions.
    drop: float = -15.0
    drop_actions: int = 20
    #: −ceiling_penalty per metre of the palm above the ceiling (paper: 50); the ceiling (ours): the episode's
    #: start height + ``ceiling_margin`` [m].
    ceiling_penalty: float = 50.0
    ceiling_margin: float = 0.02
    #: Fingers variant: +ratchet·ΔR_best [per revolution] (paper: 200), +spin_bonus·min(R, 1) (paper: 5),
    #: +advance per clockwise revolution of each touching fingertip about the axis (paper: 500).
    ratchet: float = 200.0
    spin_bonus: float = 5.0
    advance: float = 500.0
    #: Ours (the paper names the term only): +fresh_hold per action while ≥ 2 tips touch and the nut gained
    #: clockwise rotation within the last ``fresh_actions`` actions.
    fresh_hold: float = 0.5
    fresh_actions: int = 20
    #: Ours: success = R ≥ this [revolutions] (one flat of the hexagon).
    success_revolutions: float = 1.0 / 6.0
    #: Ours: control periods the grasp settles after the assembly is moved.
    settle_actions: int = 10


def load_grasp(path: Path = GRASP_FILE) -> dict:
    return base.load_grasp(path, {"arm_q": (7,), "arm_targets": (7,), "hand_q": (16,), "hand_targets": (16,)},
                           "hex_nut_fingers")


def _yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


class HexNutFingersEnv(PalmActions, RigEnv):
    """Spin the hinged nut clockwise on the bolt with the fingertips."""

    objects = (
        ObjectPlacement("nut", (BOLT_XY[0], BOLT_XY[1], TABLE_TOP_Z + NUT_REST_Z, 1.0, 0.0, 0.0, 0.0)),
        ObjectPlacement("bolt", (BOLT_XY[0], BOLT_XY[1], TABLE_TOP_Z, 1.0, 0.0, 0.0, 0.0)),
    )
    task_origin = (BOLT_XY[0], BOLT_XY[1], TABLE_TOP_Z)
    camera = CameraConfig(pos=(0.95, -0.30, 1.15), lookat=(0.53, 0.0, 0.80), fovy_deg=38.0,
                          crop_min=(-0.15, -0.15, -0.01), crop_max=(0.15, 0.15, 0.25))
    action_dim = 3 + schema.NUM_HAND_JOINTS
    object_mass = {"bolt": BOLT_MASS}
    object_friction = {"nut": GRIP_FRICTION}
    palm_step = PALM_STEP
    workspace_lo, workspace_hi = WORKSPACE_LO, WORKSPACE_HI
    config_class = HexNutConfig
    config: HexNutConfig

    def __init__(self, *args, grasp: dict | None = None, **kwargs) -> None:
        self.grasp = grasp or load_grasp()
        self.ik = PalmIK(iterations=IK_ITERATIONS)
        super().__init__(*args, **kwargs)
        self._grip = np.asarray(self.grasp["hand_targets"], dtype=np.float64)
        self._eq = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, f"nut_hinge_{k}") for k in range(2)]
        self._collar = self.model.body("collar").id
        self._eq0 = self.model.eq_data[self._eq].copy()
        self._collar0 = self.model.body_pos[self._collar].copy()
        self.assembly_offset = np.zeros(2)
        self._reset_book()

    def _edit_spec(self) -> None:
        """Shaft as a capsule (analytic box-capsule contacts), the nut's collar as a world-fixed sphere, and the
        hinge: two connect constraints of the nut's axis to the bolt's (once)."""
        spec = self.mjspec
        shaft = spec.geom("bolt/shaft")
        half = float(shaft.size[1])
        shaft.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        shaft.size = [SHAFT_RADIUS, half - SHAFT_RADIUS, 0.0]
        shaft.friction = [SHAFT_FRICTION, 0.005, 0.0001]
        shaft.solref = list(COLLAR_SOLREF)
        shaft.priority = FIXTURE_PRIORITY
        for g in spec.body("nut/nut").geoms:
            g.conaffinity = int(g.conaffinity) | COLLAR_BIT
        body = spec.worldbody.add_body(name="collar", pos=(BOLT_XY[0], BOLT_XY[1], TABLE_TOP_Z + COLLAR_Z))
        body.add_geom(name="collar", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[COLLAR_RADIUS, 0.0, 0.0],
                      contype=COLLAR_BIT, conaffinity=0, priority=FIXTURE_PRIORITY,
                      friction=[COLLAR_FRICTION, 0.005, 0.0001], solref=list(COLLAR_SOLREF), group=3,
                      rgba=[0.5, 0.5, 0.55, 0.0])
        for k, z in enumerate(HINGE_ANCHORS):
            world = (BOLT_XY[0], BOLT_XY[1], TABLE_TOP_Z + NUT_REST_Z + z)
            spec.add_equality(name=f"nut_hinge_{k}", type=mujoco.mjtEq.mjEQ_CONNECT, objtype=mujoco.mjtObj.mjOBJ_BODY,
                              name1="nut/nut", name2="world", data=[0.0, 0.0, z, *world] + [0.0] * 6,
                              solref=list(HINGE_SOLREF))

    def _reset_book(self) -> None:
        self.rotation = 0.0  # accumulated clockwise rotation [rad]
        self._best = 0.0  # best clockwise revolutions so far
        self._yaw_prev = 0.0
        self._tip_angle = np.zeros(schema.NUM_FINGERS)  # per-finger clockwise angle about the axis [rad]
        self._tip_best = np.zeros(schema.NUM_FINGERS)
        self._tip_prev = np.zeros(schema.NUM_FINGERS)
        self._off = 0
        self._since_gain = 10**9
        self._dropped_latch = False
        self._drop_paid = False
        self._ceiling = np.inf

    def nut_touches(self) -> np.ndarray:
        return self.tips_touching("nut")

    def nut_yaw(self) -> float:
        return _yaw(self.object_pose("nut")[3:])

    def revolutions(self) -> float:
        """Accumulated clockwise revolutions of the nut this episode."""
        return self.rotation / (2.0 * np.pi)

    def _tip_angles(self) -> np.ndarray:
        """(4,) angle of each fingertip about the bolt's axis (world, counter-clockwise from +x) [rad]."""
        axis = self.object_pose("bolt")[:2]
        rel = self.tip_positions()[:, :2] - axis
        return np.arctan2(rel[:, 1], rel[:, 0])

    # ── hooks ──
    def _pregrasp(self) -> None:
        g = self.grasp
        q = self.scene.home_q.copy()
        q[: schema.NUM_ARM_JOINTS] = g["arm_q"]
        q[schema.NUM_ARM_JOINTS:] = g["hand_q"]
        self.data.qpos[self.scene.qpos_adr] = q
        self.data.qvel[:] = 0.0
        targets = q.copy()
        targets[: schema.NUM_ARM_JOINTS] = g["arm_targets"]
        targets[schema.NUM_ARM_JOINTS:] = g["hand_targets"]
        self.apply_targets(targets)
        mujoco.mj_forward(self.model, self.data)
        self.hold_weightless("nut", SETTLE_ACTIONS)  # the snap window: the nut's weight compensated

    def _randomize(self, rng: np.random.Generator) -> None:
        r = self.dr.object_xy
        off = rng.uniform(-r, r, 2) if r > 0 else np.zeros(2)
        self.assembly_offset = off
        # the assembly: bolt, nut, the hinge's world anchors and the collar (the model may be the fresh compile)
        m = self.model
        m.eq_data[self._eq] = self._eq0
        m.eq_data[self._eq, 3:5] += off
        m.body_pos[self._collar] = self._collar0 + [*off, 0.0]
        if not off.any():
            return
        for name in ("bolt", "nut"):
            pose = self.object_pose(name)
            pose[:2] += off
            self.set_object_pose(name, pose)
        # the arm follows (the authored grasp is relative to the nut): the palm moved by the same offset
        palm = self.ik.reset(self.targets)
        arm = self.targets.copy()
        for _ in range(10):
            arm[: schema.NUM_ARM_JOINTS] = self.ik.solve(palm + [*off, 0.0])
        sag = self.q()[: schema.NUM_ARM_JOINTS] - self.targets[: schema.NUM_ARM_JOINTS]
        self.data.qpos[self.scene.arm_qpos_adr] = arm[: schema.NUM_ARM_JOINTS] + sag
        self.data.qvel[self.scene.arm_dof_adr] = 0.0
        self.apply_targets(arm)
        mujoco.mj_forward(m, self.data)
        self.hold(self.targets, self.config.settle_actions)

    def _task_reset(self) -> None:
        self._palm_reset()
        self._reset_book()
        self._yaw_prev = self.nut_yaw()
        self._tip_prev = self._tip_angles()
        self._ceiling = float(self._palm_start[2]) + self.config.ceiling_margin

    def _targets(self, action: np.ndarray) -> np.ndarray:
        return self._palm_targets(action, HAND_DELTA)

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        cfg = self.config
        yaw = self.nut_yaw()
        dpsi = float(np.arctan2(np.sin(yaw - self._yaw_prev), np.cos(yaw - self._yaw_prev)))
        self._yaw_prev = yaw
        cw = -dpsi  # clockwise seen from above = negative yaw
        self.rotation += cw
        on = self.nut_touches()
        ang = self._tip_angles()
        dtip = -np.arctan2(np.sin(ang - self._tip_prev), np.cos(ang - self._tip_prev))
        self._tip_prev = ang
        self._tip_angle[on] += dtip[on]  # only while touching: the finger carries the nut round
        self._off = 0 if on.any() else self._off + 1
        self._since_gain = 0 if cw > 1e-6 else self._since_gain + 1
        terms = dict.fromkeys(("spin", "contact", "grip", "drop", "ceiling", "ratchet", "spin_bonus", "advance",
                               "fresh_hold"), 0.0)
        if self._dropped():
            if not self._drop_paid:
                terms["drop"], self._drop_paid = cfg.drop, True
            return float(sum(terms.values())), terms
        terms["spin"] = cfg.spin * max(0.0, cw / schema.CONTROL_DT)
        terms["contact"] = cfg.contact * float(on.sum())
        dq = self.q()[schema.NUM_ARM_JOINTS:] - self._grip
        terms["grip"] = -cfg.grip * float(dq @ dq)
        terms["ceiling"] = -cfg.ceiling_penalty * max(0.0, float(self.data.site_xpos[self._palm_site][2])
                                                      - self._ceiling)
        rev = self.revolutions()
        if rev > self._best:
            terms["ratchet"] = cfg.ratchet * (rev - self._best)
            self._best = rev
        terms["spin_bonus"] = cfg.spin_bonus * min(max(rev, 0.0), 1.0)
        gain = np.maximum(self._tip_angle / (2.0 * np.pi) - self._tip_best, 0.0)
        terms["advance"] = cfg.advance * float(gain.sum())
        self._tip_best += gain
        if on.sum() >= 2 and self._since_gain < cfg.fresh_actions:
            terms["fresh_hold"] = cfg.fresh_hold
        return float(sum(terms.values())), terms

    def _success(self) -> bool:
        return not self._dropped() and self.revolutions() >= self.config.success_revolutions

    def _dropped(self) -> bool:
        if not self._dropped_latch:
            self._dropped_latch = self._off >= self.config.drop_actions
        return self._dropped_latch
