"""Authoring of the climbs' scripted pre-grasp (``assets/grasps/{cracker,peg}_climb.json``).

The arm waypoints of phases 2-3 come from mink (home → standoff at the safe height with the home orientation,
then turning to the side orientation while descending to the standoff behind the grasp pose); the hand poses
from damped least squares of the fingertip sites onto the object's surface at the grasp pose: ``hand_touch``
(tips on the surface), ``hand_press`` (:data:`PRESS` inside it: the force-thresholded close moves toward it) and
``hand_preclose``: the fingers :data:`PRECLOSE` of the way from open to the touch pose, the thumb with its tip
:data:`APPROACH` outside its touch point (the thumb holds this pose from the approach on: half of its touch
pose in joint space swings it through the object, and at the touch pose its distal link rubs the object
during the drive-in).
"""

from __future__ import annotations

import json

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.envs.climb import ENVS, SAFE_Z, SIDE_ROT, STANDOFF, WAYPOINTS, ClimbEnv, grasp_path
from vibeact.envs.ik import PALM_SITE, MinkArm, finger_ik

TIP_RADIUS = 0.011
PRESS = 0.008
PRECLOSE = 0.5
APPROACH = 0.015
#: Finger → (angle about the can's axis from the palm side [deg], height above the palm site [m] or None: the
#: finger's own height) on the cylinder; the box's are points on its ±y faces (x from its palm-side face, z).
CAN_TIPS = {"index": (60.0, None), "middle": (60.0, None), "ring": (60.0, None), "thumb": (-70.0, 0.0)}
BOX_TIPS = {"index": (+1, 0.03, None), "middle": (+1, 0.03, None), "ring": (+1, 0.03, None), "thumb": (-1, 0.03, 0.0)}
Q0 = np.r_[[0.8, 0.0, 0.8, 0.8] * 3, [1.5, 0.3, 1.0, 0.5]]


def _goals(env: ClimbEnv, inset: float) -> dict[str, np.ndarray]:
    """Fingertip-site goals in the palm-site frame, ``inset`` [m] inside the object's surface."""
    d, site = env.data, env.palm_site
    r, p = d.site_xmat[site].reshape(3, 3).copy(), d.site_xpos[site].copy()
    c = env.object_pose()[:3]
    out = {}
    for f in schema.FINGERS:
        own_z = float(d.site_xpos[env.scene.fingertip_sites[f]][2])
        if env.obj.name == "climb_can":
            ang, dz = CAN_TIPS[f]
            a = np.deg2rad(ang)
            rr = env.obj.half[0] + TIP_RADIUS - inset
            w = np.array([c[0] - rr * np.cos(a), c[1] + rr * np.sin(a), own_z if dz is None else p[2] + dz])
        else:
            side, x, dz = BOX_TIPS[f]
            hx, hy, _ = env.obj.half
            w = np.array([c[0] - hx + x, c[1] + side * (hy + TIP_RADIUS - inset), own_z if dz is None else p[2] + dz])
        out[f] = r.T @ (w - p)
    return out


def author(task: str) -> dict:
    cls = ENVS[task]
    placeholder = {"standoff": np.zeros((WAYPOINTS, 7)), "descend": np.zeros((WAYPOINTS, 7)),
                   "hand_preclose": np.zeros(16), "hand_touch": np.zeros(16), "hand_press": np.zeros(16)}
    env = cls(tactile="none", randomize=False, grasp=placeholder)
    m, d = env.model, env.data
    obj = np.asarray(env.objects[0].pose[:3])
    grasp = obj + np.asarray(env.obj.palm_offset)
    pre = grasp - [STANDOFF, 0.0, 0.0]
    standoff = np.array([pre[0], pre[1], TABLE_TOP_Z + SAFE_Z])
    ik = MinkArm(PALM_SITE, "site")
    home = ik.start()
    p0, rot0 = home.translation(), home.rotation().as_matrix()
    path1 = np.stack([ik.solve(p0 + (standoff - p0) * k / WAYPOINTS, rot0, 60) for k in range(1, WAYPOINTS + 1)])
    q0, q1 = np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(q0, rot0.ravel())
    mujoco.mju_mat2Quat(q1, SIDE_ROT.ravel())
    if q0 @ q1 < 0:
        q1 = -q1
    path2 = []
    for k in range(1, WAYPOINTS + 1):
        s = k / WAYPOINTS
        q = (1 - s) * q0 + s * q1
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q / np.linalg.norm(q))
        path2.append(ik.solve(standoff + (pre - standoff) * s, mat.reshape(3, 3), 60))
    arm = ik.solve(grasp, SIDE_ROT, 300)
    pos_err, rot_err = ik.error()
    q = env.scene.home_q.copy()
    q[: schema.NUM_ARM_JOINTS] = arm
    env.place_rig(q)
    mujoco.mj_forward(m, d)
    site = env.palm_site
    touch = finger_ik(env, site, _goals(env, 0.0), Q0.copy())
    press = finger_ik(env, site, _goals(env, PRESS), touch.copy())
    preclose = PRECLOSE * touch
    preclose[12:] = finger_ik(env, site, {"thumb": _goals(env, -APPROACH)["thumb"]}, touch.copy())[12:]
    record = {
        "task": task,
        "made_by": f"python -m vibeact.envs.authoring {task}",
        "how": ("standoff: mink waypoints home → the standoff at the safe height (home orientation); descend: "
                "waypoints turning to SIDE_ROT (nlerp) while descending to the standoff behind the grasp; hand_touch: "
                "fingertip sites on the object's surface at the grasp pose (damped least squares), hand_press: "
                f"{PRESS * 1e3:.0f} mm inside it, hand_preclose: the fingers {PRECLOSE} of the way from open to "
                f"hand_touch, the thumb's tip {APPROACH * 1e3:.0f} mm outside its touch point"),
        "grasp_palm_position": grasp.tolist(),
        "ik_error": {"position_m": pos_err, "orientation_rad": rot_err},
        "standoff": path1.round(6).tolist(),
        "descend": np.stack(path2).round(6).tolist(),
        "grasp_arm": arm.tolist(),
        "hand_preclose": preclose.tolist(),
        "hand_touch": touch.tolist(),
        "hand_press": press.tolist(),
    }
    grasp_path(task).write_text(json.dumps(record, indent=1) + "\n")
    return record


def main(task: str) -> dict:
    rec = author(task)
    env = ENVS[task](tactile="none")
    held = []
    for seed in range(3):
        env.reset(seed=seed)
        held.append({"tips": env.object_contacts().astype(int).tolist(),
                     "object_above_table_m": round(env.object_z() - env.obj.half[2] - TABLE_TOP_Z, 4)})
    return {"task": task, "wrote": str(grasp_path(task)), "ik_error": rec["ik_error"], "resets": held}
