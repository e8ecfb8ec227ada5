"""Authoring of ``peg_in_hole``'s grasp (``assets/grasps/peg_in_hole.json``).

The arm: PalmIK from the home pose to ``PALM_START``, the home orientation held (palm down). The hand:
damped least squares of the fingertip sites to goal points beside the horizontal cylinder (thumb on its -x side,
index and middle on its +x side, :data:`SQUEEZE` inside its surface), then the fingers close on the peg while
it is held kinematically at its authored pose, then it is released and the hand settles; the settled hand
configuration and the peg's pose in the palm frame are what the JSON stores.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.envs.ik import FINGER_JOINTS, PalmIK, finger_ik
from vibeact.envs.peg_in_hole import GRASP_FILE, PALM_START, PEG, PEG_RADIUS, PegInHoleEnv

#: Peg centre in the palm-site frame [m]; its axis along the palm's +y (quaternion: -90° about x).
AUTHOR_PEG = (0.07, 0.03, -0.055, float(np.sqrt(0.5)), -float(np.sqrt(0.5)), 0.0, 0.0)
#: Spread of index and middle along the peg [m], how far inside the peg's surface the goals aim [m], the tip radius.
TIP_SPREAD = 0.014
SQUEEZE = 0.012
TIP_RADIUS = 0.011
CLOSE_PERIODS = 40
SETTLE_PERIODS = 60


def author_grasp(path: Path = GRASP_FILE) -> dict:
    """Author the grasp (arm by PalmIK, fingers by fingertip IK + closing on a kinematically held peg), write JSON."""
    ik = PalmIK()
    placeholder = {"arm_q": [0.0] * 7, "hand_q": [0.0] * 16, "hand_targets": [0.0] * 16,
                   "peg_in_palm": [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]}
    env = PegInHoleEnv(randomize=False, grasp=placeholder)
    m, d = env.model, env.data
    mujoco.mj_resetData(m, d)
    q = env.scene.home_q.copy()
    ik.reset(q)
    for _ in range(20):
        arm = ik.solve(np.asarray(PALM_START))
    ik_err = float(np.linalg.norm(ik.palm_position() - np.asarray(PALM_START)))
    q[: schema.NUM_ARM_JOINTS] = arm
    env.place_rig(q)
    mujoco.mj_forward(m, d)
    site = env.palm_site
    px, py, pz = AUTHOR_PEG[:3]
    reach = PEG_RADIUS + TIP_RADIUS - SQUEEZE
    goals = {"index": np.array([px + reach, py + TIP_SPREAD, pz]),
             "middle": np.array([px + reach, py - TIP_SPREAD, pz]),
             "thumb": np.array([px - reach, py, pz])}
    q0 = np.r_[[0.5, 0.0, 0.5, 0.5] * 3, [1.5, 0.3, 1.0, 0.0]]
    hand_targets = finger_ik(env, site, goals, q0)
    hand_targets[FINGER_JOINTS["ring"]] = 0.0  # the ring finger stays open
    d.qpos[env.scene.qpos_adr] = q
    mujoco.mj_forward(m, d)
    peg_rel = np.asarray(AUTHOR_PEG)
    peg_pose = env._peg_world(peg_rel)
    env.set_object_pose(PEG, peg_pose)
    env.apply_targets(q)
    start, goal = q.copy(), q.copy()
    goal[schema.NUM_ARM_JOINTS:] = hand_targets
    for k in range(1, CLOSE_PERIODS + 1):  # close on the peg while it is held at its pose
        env.apply_targets(start + (goal - start) * min(1.0, k / (CLOSE_PERIODS - 10)))
        for _ in range(schema.SIM_SUBSTEPS):
            env.set_object_pose(PEG, peg_pose)
            mujoco.mj_step(m, d)
    env.hold(goal, SETTLE_PERIODS)  # released: the grasp settles
    p, r = env.palm_pose()
    peg = env.object_pose(PEG)
    rq, rq_inv, rel_q = np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(rq, r.ravel())
    mujoco.mju_negQuat(rq_inv, rq)
    mujoco.mju_mulQuat(rel_q, rq_inv, peg[3:])
    rel = np.r_[r.T @ (peg[:3] - p), rel_q]
    touching = env.peg_touches()
    out = {
        "task": "peg_in_hole",
        "made_by": "python -m vibeact.envs.authoring peg_in_hole",
        "how": ("arm: PalmIK from the home pose to palm_start, orientation held; hand: damped least squares of "
                "the fingertip sites to fingertip_goals (palm-site frame, squeeze_m inside the horizontal cylinder); "
                f"the fingers closed on the peg held kinematically at peg_authored, then it was released and the hand "
                f"settled {SETTLE_PERIODS} control periods; hand_q and peg_in_palm are the settled state"),
        "mujoco": mujoco.__version__,
        "palm_start": list(PALM_START),
        "ik_error_m": ik_err,
        "arm_q": env.q()[: schema.NUM_ARM_JOINTS].tolist(),
        "hand_q": env.q()[schema.NUM_ARM_JOINTS:].tolist(),
        "hand_targets": hand_targets.tolist(),
        "peg_authored": list(peg_rel),
        "peg_in_palm": rel.tolist(),
        "peg_moved_in_settle_m": float(np.linalg.norm(rel[:3] - peg_rel[:3])),
        "fingertip_goals": {f: g.tolist() for f, g in goals.items()},
        "squeeze_m": SQUEEZE,
        "fingertips_on_peg": [f for f, t in zip(schema.FINGERS, touching, strict=True) if t],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def main() -> dict:
    out = author_grasp()
    return {k: out[k] for k in ("fingertips_on_peg", "peg_in_palm", "peg_moved_in_settle_m", "ik_error_m")}
