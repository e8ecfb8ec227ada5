"""Authoring of ``hex_nut_fingers``' grasp (``assets/grasps/hex_nut_fingers.json``).

The arm: PalmIK from the home pose to ``PALM_START``, palm facing down, above and -x of the nut. The hand:
damped least squares of the index / middle / ring tip sites onto points beside the nut's side flats
(:data:`AUTHOR_TIPS`), corrected in closed loop against the settled (sagging) rig with the nut's collisions off,
the targets :data:`AUTHOR_PRESS` further in so the snapped hand presses lightly; thumb open.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.envs.hex_nut import GRASP_FILE, PALM_START, SETTLE_ACTIONS, HexNutFingersEnv
from vibeact.envs.ik import FINGER_JOINTS, PalmIK, finger_ik

#: Fingertip goals: finger → (angle about the nut's axis from +x [deg], tip-site height above the nut's centre [m])
#: beside the side flats (side_2, side_3, side_4), the tip sites at AUTHOR_RADIUS from the axis (flat 0.025 + tip
#: capsule 0.011 - 0.002), the targets AUTHOR_PRESS further in. The middle tip sits lower so its distal link stays
#: (nearly) clear of the nut's top edge.
AUTHOR_TIPS = {"index": (118.0, -0.004), "middle": (180.0, -0.013), "ring": (242.0, -0.004)}
AUTHOR_RADIUS = 0.034
AUTHOR_PRESS = 0.0015
AUTHOR_Q0 = (1.5, 0.0, 0.3, 0.3) * 3 + (0.0,) * 4
AUTHOR_ROUNDS = 4


def author_grasp(path: Path = GRASP_FILE) -> dict:
    """Author the pre-grasp (PalmIK for the arm, fingertip IK onto the nut's side flats), write the JSON.

    The fingertip goals are corrected in closed loop against the settled (sagging) rig with the nut's collisions
    off, so the tips come to rest at :data:`AUTHOR_RADIUS` from the axis; the targets then aim
    :data:`AUTHOR_PRESS` further in, so the snapped hand presses lightly on the flats.
    """
    placeholder = {"arm_q": [0.0] * 7, "arm_targets": [0.0] * 7, "hand_q": [0.0] * 16, "hand_targets": [0.0] * 16}
    env = HexNutFingersEnv(randomize=False, grasp=placeholder)
    m, d = env.model, env.data
    q = env.scene.home_q.copy()
    ik = PalmIK()
    ik.reset(q)
    for _ in range(20):
        arm = ik.solve(np.asarray(PALM_START))
    q[: schema.NUM_ARM_JOINTS] = arm
    centre = np.asarray(env.objects[0].pose[:3])

    def points(radius: float) -> dict[str, np.ndarray]:
        return {f: centre + [radius * np.cos(np.deg2rad(a)), radius * np.sin(np.deg2rad(a)), z]
                for f, (a, z) in AUTHOR_TIPS.items()}

    want, pressed = points(AUTHOR_RADIUS), points(AUTHOR_RADIUS - AUTHOR_PRESS)
    q0 = np.asarray(AUTHOR_Q0, dtype=np.float64)
    nut = env.scene.objects["nut"].geom_ids
    contype, conaffinity = m.geom_contype[nut].copy(), m.geom_conaffinity[nut].copy()
    m.geom_contype[nut] = m.geom_conaffinity[nut] = 0
    site = env.palm_site
    corr = {f: np.zeros(3) for f in AUTHOR_TIPS}
    for _ in range(AUTHOR_ROUNDS):
        mujoco.mj_resetData(m, d)
        env.place_rig(q)
        mujoco.mj_forward(m, d)
        r, p = d.site_xmat[site].reshape(3, 3).copy(), d.site_xpos[site].copy()
        hand = finger_ik(env, site, {f: r.T @ (want[f] + corr[f] - p) for f in AUTHOR_TIPS}, q0)
        hand[FINGER_JOINTS["thumb"]] = q0[FINGER_JOINTS["thumb"]]
        d.qpos[env.scene.qpos_adr] = q
        d.qpos[env.scene.hand_qpos_adr] = hand
        mujoco.mj_forward(m, d)
        goal = q.copy()
        goal[schema.NUM_ARM_JOINTS:] = hand
        env.hold(goal, SETTLE_ACTIONS)
        for f in AUTHOR_TIPS:
            corr[f] += want[f] - d.site_xpos[env.scene.fingertip_sites[f]]
    residual = max(float(np.linalg.norm(want[f] - d.site_xpos[env.scene.fingertip_sites[f]])) for f in AUTHOR_TIPS)
    arm_q, hand_q = env.q()[: schema.NUM_ARM_JOINTS], env.q()[schema.NUM_ARM_JOINTS:]
    hand_targets = finger_ik(env, site, {f: r.T @ (pressed[f] + corr[f] - p) for f in AUTHOR_TIPS}, hand_q.copy())
    hand_targets[FINGER_JOINTS["thumb"]] = q0[FINGER_JOINTS["thumb"]]
    m.geom_contype[nut], m.geom_conaffinity[nut] = contype, conaffinity
    grasp = {"arm_q": arm_q.tolist(), "arm_targets": arm.tolist(), "hand_q": hand_q.tolist(),
             "hand_targets": hand_targets.tolist()}
    env2 = HexNutFingersEnv(grasp=grasp)
    counts = []
    for seed in range(10):
        env2.reset(seed=seed)
        counts.append(env2.nut_touches())
    counts = np.asarray(counts)
    out = {
        "task": "hex_nut_fingers",
        "made_by": "python -m vibeact.envs.authoring hex_nut_fingers",
        "how": ("arm: PalmIK from the home pose to palm_start, orientation held; hand: damped least squares of "
                "the index/middle/ring tip sites to points beside the nut's side flats (tip_goals: angle about the "
                "nut axis [deg], height above the nut centre [m], at radius_m), corrected in closed loop against the "
                "settled rig with the nut's collisions off; arm_q/hand_q are that settled state, arm_targets the IK "
                "joints, hand_targets aim press_m further in; thumb open"),
        "mujoco": mujoco.__version__,
        "palm_start": list(PALM_START),
        "tip_goals": {f: list(v) for f, v in AUTHOR_TIPS.items()},
        "radius_m": AUTHOR_RADIUS,
        "press_m": AUTHOR_PRESS,
        "settle_residual_m": residual,
        "arm_q": grasp["arm_q"],
        "arm_targets": grasp["arm_targets"],
        "hand_q": grasp["hand_q"],
        "hand_targets": grasp["hand_targets"],
        "fingertips_on_nut": [f for f, t in zip(schema.FINGERS, counts[0], strict=True) if t],
        "fingertips_on_nut_over_seeds_0_9": dict(zip(schema.FINGERS, counts.sum(0).tolist(), strict=True)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def main() -> dict:
    out = author_grasp()
    return {k: out[k] for k in ("fingertips_on_nut", "fingertips_on_nut_over_seeds_0_9", "settle_residual_m")}
