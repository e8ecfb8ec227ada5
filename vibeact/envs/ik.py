"""Arm IK with mink (differential IK on the rig without objects): one set-up (:class:`MinkArm`) for the online
end-effector actions and the offline grasp authoring.

The tasks whose action moves the hand in Cartesian space (``peg_in_hole``, ``hex_nut_fingers``: xyz delta of
the palm) hold the palm's orientation with :class:`PalmIK`: the same differential IK in numpy (one damped
least-squares solve per iteration, mink's costs), on a robot-only copy of the scene (objects' free joints are
not the IK's business), with joint limits and a weak posture term that keeps the redundant elbow near the pose
it started from.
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
    """Arm joint targets that put the palm site at a position, keeping its orientation.

    It runs every action, so it is the differential IK of :class:`MinkArm` (position cost 1, orientation cost
    0.5, a weak posture term toward the pose of :meth:`reset`, Levenberg–Marquardt damping, joint limits)
    written as one damped least-squares solve on the arm's 7 joints in numpy: mink's QP and its per-call Python
    cost ~1.5 ms an iteration, more than the 15 physics substeps of a peg-in-hole action. Limits are applied by
    clipping the step to 0.95 of the distance to each limit (mink's ``ConfigurationLimit`` gain), exact while no
    limit is active, which is where these tasks' workspaces keep the arm."""

    def __init__(self, rig: RigConfig | None = None, site: str = PALM_SITE, iterations: int = 2,
                 orientation_cost: float = 0.5, posture_cost: float = 1e-3, lm_damping: float = 1e-3) -> None:
        self.scene = build_scene(rig or RigConfig(), [])
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.iterations = iterations
        self._site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        self._qadr, self._vadr = self.scene.arm_qpos_adr, self.scene.arm_dof_adr
        jid = [int(np.flatnonzero(self.model.jnt_qposadr == a)[0]) for a in self._qadr]
        limited = self.model.jnt_limited[jid].astype(bool)
        self._lo = np.where(limited, self.model.jnt_range[jid, 0], -np.inf)
        self._hi = np.where(limited, self.model.jnt_range[jid, 1], np.inf)
        self._w2 = np.array([1.0] * 3 + [orientation_cost**2] * 3)
        self._posture2 = posture_cost**2
        self._lm = lm_damping
        self._jac = np.zeros((6, self.model.nv))
        n = schema.NUM_ARM_JOINTS
        self._err, self._rvec = np.zeros(6), np.zeros(3)
        self._h, self._g, self._dq = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._quat = np.zeros(4)
        self._goal_quat = np.zeros(4)
        self._q0 = np.zeros(schema.NUM_ARM_JOINTS)
        self._rot: np.ndarray | None = None

    def _set(self, q_arm: np.ndarray) -> None:
        self.data.qpos[self._qadr] = q_arm
        mujoco.mj_kinematics(self.model, self.data)

    def reset(self, q: np.ndarray) -> np.ndarray:
        """Start from joint positions ``q`` (23,); hold the palm orientation there. Returns the palm position."""
        q = np.asarray(q, dtype=np.float64)
        self.data.qpos[:] = self.model.qpos0
        self.data.qpos[self.scene.hand_qpos_adr] = q[schema.NUM_ARM_JOINTS:]
        self._q0 = q[: schema.NUM_ARM_JOINTS].copy()
        self._set(self._q0)
        self._rot = self.data.site_xmat[self._site].copy()
        mujoco.mju_mat2Quat(self._goal_quat, self._rot)
        return self.palm_position()

    def palm_position(self) -> np.ndarray:
        return self.data.site_xpos[self._site].copy()

    def solve(self, target: np.ndarray, dt: float = schema.CONTROL_DT) -> np.ndarray:
        """Arm joint positions (7,) that move the palm toward ``target`` (3,) [m], orientation held (``dt`` is
        kept for the interface: a full-gain step does not depend on it)."""
        if self._rot is None:
            raise RuntimeError("PalmIK.solve before reset")
        m, d, jac, err, h, g, dq = self.model, self.data, self._jac, self._err, self._h, self._g, self._dq
        q = d.qpos[self._qadr].copy()
        # small dense algebra through mujoco's mju_* (numpy's per-call cost is ~5-20 µs an operation here)
        for _ in range(self.iterations):
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self._site)
            j = jac[:, self._vadr]
            err[:3] = d.site_xpos[self._site] - target
            mujoco.mju_mat2Quat(self._quat, d.site_xmat[self._site])
            mujoco.mju_subQuat(self._rvec, self._quat, self._goal_quat)  # rotation error in the goal frame
            mujoco.mju_mulMatVec3(err[3:], self._rot, self._rvec)  # ... in the world, as the Jacobian
            werr = self._w2 * err
            mujoco.mju_sqrMatTD(h, j, self._w2)
            h.flat[:: schema.NUM_ARM_JOINTS + 1] += self._posture2 + self._lm * float(err @ werr)
            mujoco.mju_mulMatTVec(g, j, werr)
            g += self._posture2 * (q - self._q0)
            mujoco.mju_cholFactor(h, 0.0)
            mujoco.mju_cholSolve(dq, h, -g)
            q += np.minimum(np.maximum(dq, 0.95 * (self._lo - q)), 0.95 * (self._hi - q))
            self._set(q)
        return q.copy()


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
