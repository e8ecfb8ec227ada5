"""Arm IK with mink (differential IK on the rig without objects): one set-up (:class:`MinkArm`) for the online
end-effector actions and the offline grasp authoring.

The tasks whose action moves the hand in Cartesian space (``peg_in_hole``, ``hex_nut_fingers``: xyz delta of
the palm) hold the palm's orientation and solve one mink step per action on a robot-only copy of the scene
(objects' free joints are not the IK's business), with joint limits and a weak posture task that keeps the
redundant elbow near the pose it started from.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import RigConfig, build_scene

PALM_SITE = RigConfig().hand_prefix + "palm_site"
#: finger → its four joints in the 16 hand joints (schema.HAND_JOINTS is finger-major).
FINGER_JOINTS = {f: slice(4 * i, 4 * i + 4) for i, f in enumerate(schema.FINGERS)}


class MinkArm:
    """The one mink set-up of the rig: a robot-only scene, a frame task on a site or body, a weak posture task
    toward the start configuration and the joint limits; :meth:`solve` runs differential IK to a target pose.

    Used online by :class:`PalmIK` and offline by the grasp authoring (``vibeact.envs.authoring``)."""

    def __init__(self, frame: str = PALM_SITE, frame_type: str = "site", orientation_cost: float = 1.0,
                 posture_cost: float = 1e-3, rig: RigConfig | None = None) -> None:
        self.scene = build_scene(rig or RigConfig(), [])
        self.model = self.scene.model
        self.frame_name, self.frame_type = frame, frame_type
        self.config = mink.Configuration(self.model)
        self.frame = mink.FrameTask(frame, frame_type, position_cost=1.0, orientation_cost=orientation_cost,
                                    lm_damping=1e-3)
        self.posture = mink.PostureTask(self.model, cost=posture_cost)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self._arm = self.scene.arm_qpos_adr
        self._hand = self.scene.hand_qpos_adr

    def start(self, q: np.ndarray | None = None) -> mink.SE3:
        """Start from joint positions ``q`` (23,; default the home pose), the posture task's target too; returns
        the frame's pose there."""
        q = self.scene.home_q if q is None else np.asarray(q, dtype=np.float64)
        qpos = self.model.qpos0.copy()
        qpos[self._arm], qpos[self._hand] = q[: schema.NUM_ARM_JOINTS], q[schema.NUM_ARM_JOINTS:]
        self.config.update(qpos)
        self.posture.set_target(qpos)
        return self.pose()

    def pose(self) -> mink.SE3:
        return self.config.get_transform_frame_to_world(self.frame_name, self.frame_type)

    def solve(self, position: np.ndarray, rotation: mink.SO3 | np.ndarray, iterations: int,
              dt: float = 0.02) -> np.ndarray:
        """Arm joints (7,) after ``iterations`` IK steps toward the frame pose (warm-started from the last)."""
        rot = rotation if isinstance(rotation, mink.SO3) else mink.SO3.from_matrix(np.asarray(rotation))
        self.frame.set_target(mink.SE3.from_rotation_and_translation(rot, np.asarray(position, dtype=float)))
        for _ in range(iterations):
            vel = mink.solve_ik(self.config, [self.frame, self.posture], dt, "daqp", limits=self.limits)
            self.config.integrate_inplace(vel, dt)
        return self.config.q[self._arm].copy()

    def error(self) -> tuple[float, float]:
        """Position [m] and orientation [rad] error of the frame task now."""
        err = self.frame.compute_error(self.config)
        return float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))


class PalmIK:
    """Arm joint targets that put the palm site at a position, keeping its orientation."""

    def __init__(self, rig: RigConfig | None = None, site: str = PALM_SITE, iterations: int = 2) -> None:
        self.arm = MinkArm(site, "site", orientation_cost=0.5, rig=rig)
        self.scene, self.model = self.arm.scene, self.arm.model
        self.iterations = iterations
        self._rot: mink.SO3 | None = None

    def reset(self, q: np.ndarray) -> np.ndarray:
        """Start from joint positions ``q`` (23,); hold the palm orientation there. Returns the palm position."""
        pose = self.arm.start(q)
        self._rot = pose.rotation()
        return pose.translation().copy()

    def palm_position(self) -> np.ndarray:
        return self.arm.pose().translation().copy()

    def solve(self, target: np.ndarray, dt: float = schema.CONTROL_DT) -> np.ndarray:
        """Arm joint positions (7,) that move the palm toward ``target`` (3,) [m], orientation held."""
        if self._rot is None:
            raise RuntimeError("PalmIK.solve before reset")
        return self.arm.solve(target, self._rot, self.iterations, dt)


class PalmActions:
    """Mixin for tasks whose first three action components move the palm (xyz, orientation held) through
    :class:`PalmIK` and the rest are hand-joint deltas. Needs ``self.ik`` (a PalmIK) and ``self.targets``.

    The commanded palm position is integrated from the actions and kept inside a box around the episode's start
    (``workspace_lo``/``workspace_hi``, relative); the IK starts each episode from the joint *targets*, not the
    measured joints: the arm sags a little under its servos, and an IK started from the sagged pose would
    command that sag and drift further every action.
    """

    palm_step: float = 0.005  # palm motion per action at |a| = 1 [m]
    workspace_lo: tuple[float, float, float] = (-0.06, -0.06, -0.08)
    workspace_hi: tuple[float, float, float] = (0.06, 0.06, 0.05)

    def _palm_reset(self) -> None:
        self._palm_start = self.ik.reset(self.targets)
        self._palm_cmd = self._palm_start.copy()

    def _palm_targets(self, action: np.ndarray, hand_delta: float, palm_step: float | None = None) -> np.ndarray:
        """23 joint targets: the palm command moved by ``palm_step`` (default ``self.palm_step``) · ``action[:3]``
        within the workspace, through the IK; the hand targets moved by ``hand_delta`` · ``action[3:]``."""
        step = self.palm_step if palm_step is None else palm_step
        lo = self._palm_start + np.asarray(self.workspace_lo)
        hi = self._palm_start + np.asarray(self.workspace_hi)
        self._palm_cmd = np.clip(self._palm_cmd + step * action[:3], lo, hi)
        out = self.targets.copy()
        out[: schema.NUM_ARM_JOINTS] = self.ik.solve(self._palm_cmd)
        out[schema.NUM_ARM_JOINTS:] += hand_delta * action[3:]
        return out

    @property
    def palm_command(self) -> np.ndarray:
        """The commanded palm position (world) [m]."""
        return self._palm_cmd.copy()


def finger_ik(env, site: int, goals: dict[str, np.ndarray], q0: np.ndarray, iters: int = 300) -> np.ndarray:
    """Hand joints (16,) of a :class:`~vibeact.envs.base.RigEnv` putting each finger's tip site at its goal (in
    the frame of ``site``), by damped least squares from ``q0`` within the joint ranges (grasp authoring)."""
    m, d = env.model, env.data
    hq = q0.copy()
    lo, hi = env.q_lo[schema.NUM_ARM_JOINTS:], env.q_hi[schema.NUM_ARM_JOINTS:]
    jac = np.zeros((3, m.nv))
    for _ in range(iters):
        d.qpos[env.scene.hand_qpos_adr] = hq
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        r, p = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
        for f, goal in goals.items():
            s = env.scene.fingertip_sites[f]
            err = r @ goal + p - d.site_xpos[s]
            mujoco.mj_jacSite(m, d, jac, None, s)
            sl = FINGER_JOINTS[f]
            j = jac[:, env.scene.hand_dof_adr[sl]]
            dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(3), err)
            hq[sl] = np.clip(hq[sl] + 0.5 * dq, lo[sl], hi[sl])
    return hq
