"""``cube_rotation``: turn a 5 cm cube in the upturned LEAP hand about the palm normal (the paper's Cube Rotation).

Table S.4: 16-D action (hand joint target deltas, ``base.HAND_DELTA`` per unit), the arm held at the authored
configuration, no scripted pre-grasp (the cube is spawned in the hand). The palm faces up 20 cm above the table;
the cube (``assets/objects/cube.xml``) rests on the palm with the fingertips on its side faces
(``assets/grasps/cube_rotation.json``, written by ``python -m vibeact.envs.authoring cube_rotation``).

Reward (the paper's "Reward Functions", coefficients in :class:`CubeRotationConfig`): ``rotation · θ̇`` with θ̇ the
finite-difference rotation rate [rad/s] of the cube about the palm normal (forward = counter-clockwise seen from
above the palm), ``fallen`` once when the cube falls, plus the shared action terms of the base. Episodes are
fixed-length; ``info["dropped"]`` (latched) and ``info["success"]`` report, nothing terminates. After a fall the
rotation term is zero. Success (paper silent, ours): accumulated rotation ≥ ``success_angle``, cube in hand.
Randomisation: the shared friction/mass and the cube's centre of mass ``U(−5, 5) mm`` per axis (Table S.3).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement
from vibeact.envs import base
from vibeact.envs.base import GRIP_FRICTION, RigEnv, TaskConfig
from vibeact.envs.camera import CameraConfig

GRASP_PATH = base.GRASPS_DIR / "cube_rotation.json"
CUBE = "cube"
CUBE_HALF = 0.025
#: Palm site position of the frozen arm pose (world, m): 20 cm above the table top, over the table's front half.
PALM_POS = (0.45, 0.0, TABLE_TOP_Z + 0.20)
#: Palm site orientation (columns: the site's x, y, z axes in the world): fingers (site +x) along world -y,
#: palm normal (site -z) along world +z.
PALM_ROT = ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
#: Nominal cube centre in the palm site frame before settling (x toward the fingers, -z out of the palm).
CUBE_IN_PALM = (0.01, 0.0, -(CUBE_HALF + 0.0005))
PREGRASP_SETTLE = 20  # control periods the authored grasp settles in the pre-grasp


@dataclass(frozen=True)
class CubeRotationConfig(TaskConfig):
    """cube_rotation's reward, thresholds and extra ranges (paper values, or ours where it is silent)."""

    #: +rotation · θ̇ [per rad/s] about the palm normal (paper: 1.25).
    rotation: float = 1.25
    #: Object-fallen penalty, once, at the action on which the cube is first found fallen (paper: −10).
    fallen: float = -10.0
    #: Ours: success = accumulated rotation about the palm normal ≥ this [rad], cube in hand.
    success_angle: float = float(np.pi / 2)
    #: Ours: fallen when the cube centre is less than this above the palm surface [m] (resting: CUBE_HALF) ...
    drop_below: float = 0.0
    #: ... or farther than this from the palm centre [m].
    drop_radius: float = 0.08
    #: Ours, off by default (the paper spawns the cube at one pose): in-palm xy [m] / yaw [rad] jitter per episode.
    in_palm_xy: float = 0.0
    in_palm_yaw: float = 0.0
    #: Control periods the grasp settles after the per-episode randomisation (COM, jitter).
    settle_actions: int = 10

def _quat_of(mat: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(mat, dtype=np.float64).reshape(9))
    return q


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotation_about(q_prev: np.ndarray, q_now: np.ndarray, axis: np.ndarray) -> float:
    """Angle [rad] of the rotation from ``q_prev`` to ``q_now`` (world-frame quaternions) about ``axis`` (world)."""
    dq = _quat_mul(q_now, _quat_conj(q_prev))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, dq, 1.0)
    return float(vel @ axis)


def load_grasp(path: Path = GRASP_PATH) -> dict:
    return base.load_grasp(path, {"arm_q": (7,), "arm_target": (7,), "hand_q": (16,), "hand_q_settled": (16,),
                                  "cube_in_palm": (7,)}, "cube_rotation")


class CubeRotationEnv(RigEnv):
    """Turn the cube held in the upturned hand about the palm normal (16-D hand action, arm frozen)."""

    objects = (ObjectPlacement(CUBE, (0.45, 0.0, TABLE_TOP_Z + CUBE_HALF, 1.0, 0.0, 0.0, 0.0)),)
    object_friction = {CUBE: GRIP_FRICTION}
    task_origin = PALM_POS
    camera = CameraConfig(pos=(0.80, 0.0, 1.22), lookat=(0.45, 0.0, PALM_POS[2] + 0.02), fovy_deg=40.0,
                          crop_min=(-0.12, -0.15, -0.07), crop_max=(0.12, 0.15, 0.12))
    action_dim = schema.NUM_HAND_JOINTS
    config_class = CubeRotationConfig
    config: CubeRotationConfig

    def __init__(self, *args, grasp_path: Path | None = None, **kwargs) -> None:
        self.grasp = load_grasp(grasp_path or GRASP_PATH)
        super().__init__(*args, **kwargs)
        self._cube_dof = self.scene.objects[CUBE].dof_adr
        self._cube_body = self.scene.objects[CUBE].body_id
        self._cube_ipos = self.model.body_ipos[self._cube_body].copy()  # nominal COM (mass scaling keeps it)
        self._q_prev = np.array([1.0, 0.0, 0.0, 0.0])
        self.angle = 0.0
        self.com_offset = np.zeros(3)
        self._dropped_flag = False
        self._drop_paid = False

    # ── geometry ──
    def palm_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Palm site position (3,) and rotation (3, 3) in the world."""
        return self.data.site_xpos[self._palm_site].copy(), self.data.site_xmat[self._palm_site].reshape(3, 3).copy()

    def palm_normal(self) -> np.ndarray:
        """Unit axis out of the palm (the rotation axis), world frame."""
        return -self.data.site_xmat[self._palm_site].reshape(3, 3)[:, 2]

    def palm_centre(self) -> np.ndarray:
        """The cube's authored (settled) centre in the world."""
        p, r = self.palm_frame()
        return p + r @ np.asarray(self.grasp["cube_in_palm"][:3])

    def cube_in_palm(self) -> np.ndarray:
        """Cube pose in the palm site frame: x y z qw qx qy qz."""
        p, r = self.palm_frame()
        pose = self.object_pose()
        quat = _quat_mul(_quat_conj(_quat_of(r)), pose[3:])
        return np.concatenate([r.T @ (pose[:3] - p), quat if quat[0] >= 0 else -quat])

    def set_cube_in_palm(self, pose: np.ndarray) -> None:
        """Put the cube at ``pose`` (palm site frame) and forward the model."""
        p, r = self.palm_frame()
        pose = np.asarray(pose, dtype=np.float64)
        world = np.concatenate([p + r @ pose[:3], _quat_mul(_quat_of(r), pose[3:] / np.linalg.norm(pose[3:]))])
        self.set_object_pose(CUBE, world)
        mujoco.mj_forward(self.model, self.data)

    def tips_on_cube(self) -> np.ndarray:
        """(4,) bool: which fingertips touch the cube now (after the last step or forward)."""
        return self.tips_touching("cube")

    def _is_dropped(self) -> bool:
        pos = self.object_pose()[:3]
        p, _ = self.palm_frame()
        height = float((pos - p) @ self.palm_normal())
        cfg = self.config
        return height < cfg.drop_below or float(np.linalg.norm(pos - self.palm_centre())) > cfg.drop_radius

    # ── hooks ──
    def _pregrasp(self) -> None:
        g = self.grasp
        self.data.qpos[self.scene.qpos_adr] = np.concatenate([g["arm_q"], g["hand_q_settled"]])
        self.data.qvel[:] = 0.0
        targets = np.concatenate([g["arm_target"], g["hand_q"]])
        self.apply_targets(targets)
        mujoco.mj_forward(self.model, self.data)
        self.set_cube_in_palm(np.asarray(g["cube_in_palm"]))
        self.hold(targets, PREGRASP_SETTLE)

    def _randomize(self, rng: np.random.Generator) -> None:
        cfg, dr = self.config, self.dr
        # the centre of mass: the model's body_ipos (the mass recompile keeps the nominal one)
        com = rng.uniform(-dr.cube_com, dr.cube_com, 3) if dr.cube_com > 0 else np.zeros(3)
        self.model.body_ipos[self._cube_body] = self._cube_ipos + com
        self.com_offset = com
        xy = cfg.in_palm_xy if dr.object_xy > 0 else 0.0
        yaw_range = cfg.in_palm_yaw if dr.object_yaw > 0 else 0.0
        if xy > 0 or yaw_range > 0:
            pose = self.cube_in_palm()
            dx, dy = rng.uniform(-xy, xy, 2)
            yaw = rng.uniform(-yaw_range, yaw_range)
            spin = np.zeros(4)
            # the palm normal is the site's -z: a yaw about it is a rotation by -yaw about the site's z
            mujoco.mju_axisAngle2Quat(spin, np.array([0.0, 0.0, 1.0]), -yaw)
            self.set_cube_in_palm(np.concatenate([pose[:3] + [dx, dy, 0.0], _quat_mul(spin, pose[3:])]))
        if com.any() or xy > 0 or yaw_range > 0:
            mujoco.mj_forward(self.model, self.data)
            self.hold(self.targets, cfg.settle_actions)

    def _task_reset(self) -> None:
        self._q_prev = self.object_pose()[3:].copy()
        self.angle = 0.0
        self._dropped_flag = self._is_dropped()
        self._drop_paid = self._dropped_flag

    def _reward(self, action: np.ndarray) -> tuple[float, dict[str, float]]:
        cfg = self.config
        q_now = self.object_pose()[3:]
        dtheta = rotation_about(self._q_prev, q_now, self.palm_normal())
        self._q_prev = q_now.copy()
        if not self._dropped_flag and self._is_dropped():
            self._dropped_flag = True
        rotation = 0.0
        if not self._dropped_flag:
            self.angle += dtheta
            rotation = cfg.rotation * dtheta / schema.CONTROL_DT
        fallen = 0.0
        if self._dropped_flag and not self._drop_paid:
            fallen, self._drop_paid = cfg.fallen, True
        terms = {"rotation": rotation, "fallen": fallen}
        return float(sum(terms.values())), terms

    def _success(self) -> bool:
        return self.angle >= self.config.success_angle and not self._dropped()

    def _dropped(self) -> bool:
        return self._dropped_flag
