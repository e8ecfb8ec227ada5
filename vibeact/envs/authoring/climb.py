"""Authoring of the climbs' pre-grasps (``assets/grasps/{cracker,peg}_climb.json``): mink IK for the arm
configurations of phases 2-4 (re-aimed by the measured palm error so the arm's sag is cancelled), then a slow
close from open that records where each finger first touches the object (phase 5 starts from there)."""

from __future__ import annotations

import json

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.envs.base import RigEnv
from vibeact.envs.climb import (
    APPROACH_BACK,
    APPROACH_UP,
    APPROACH_WAYPOINTS,
    CLOSE_DIR,
    CLOSE_DS,
    ENVS,
    GRASP_DIR,
    IK_CORRECTIONS,
    OBJECT_X,
    PALM_REACH,
    PALM_ROT,
    ClimbEnv,
    ClimbObject,
    grasp_path,
)
from vibeact.envs.ik import MinkArm


def _palm_targets(obj: ClimbObject) -> dict[str, np.ndarray]:
    x = OBJECT_X - PALM_REACH
    z = TABLE_TOP_Z + obj.palm_height
    y = obj.palm_y
    return {"approach": np.array([x - APPROACH_BACK, y, z + APPROACH_UP]),
            "descend": np.array([x - APPROACH_BACK, y, z]), "move_in": np.array([x, y, z])}


def _ik(palm: dict[str, np.ndarray], n_path: int = APPROACH_WAYPOINTS) -> dict[str, np.ndarray]:
    """Arm configurations: a joint-space path home → approach (``n_path`` waypoints), then descend and move in."""
    ik = MinkArm("hand/palm", "body")
    ik.start()
    q_home = ik.config.q[ik.scene.arm_qpos_adr].copy()
    # warm-started from the previous waypoint: a continuous path, the home branch (wrist above the palm)
    q_app = ik.solve(palm["approach"], PALM_ROT, 600)
    path = [q_home + (q_app - q_home) * k / n_path for k in range(1, n_path + 1)]
    out = {"approach": np.stack(path)}
    for key in ("descend", "move_in"):
        out[key] = ik.solve(palm[key], PALM_ROT, 300)
    return out


def author(task: str, write: bool = True) -> dict:
    """Author the pre-grasp of ``task``: IK for phases 2–4, close-until-touch from ``s = 0`` for phase 5."""
    cls = ENVS[task]
    obj = cls.obj
    palm = _palm_targets(obj)
    aim = {k: v.copy() for k, v in palm.items()}
    env = cls.__new__(cls)
    # a throw-away grasp so the env can be built, then the phases are run by hand
    env._grasp = {"touch_s": np.zeros(len(obj.fingers))}
    RigEnv.__init__(env, tactile="none", randomize=False, episode_steps=1)
    ClimbEnv._post_init(env)
    palm_body = env.model.body(env.scene.rig.hand_prefix + env.scene.rig.hand_root_body).id
    for _ in range(IK_CORRECTIONS + 1):  # the arm servos sag under gravity: aim the IK off by the measured error
        arm = _ik(aim)
        env._grasp.update(arm)
        mujoco.mj_resetData(env.model, env.data)
        env.data.qpos[env.scene.qpos_adr] = env.scene.home_q
        env.set_object_pose(obj.name, obj.pose())
        env.apply_targets(env.scene.home_q)
        mujoco.mj_forward(env.model, env.data)
        env._arm_phases()
        err = env.data.xpos[palm_body] - palm["move_in"]
        aim["move_in"] = aim["move_in"] - err
        aim["descend"] = aim["descend"] - err
    palm_error = float(np.linalg.norm(err))
    # slow first close from open: where each finger first touches
    s = np.zeros(len(obj.fingers))
    touch = np.full(len(obj.fingers), np.nan)
    t = env.targets.copy()
    for _ in range(200):
        on = env.object_contacts()
        for i, f in enumerate(obj.fingers):
            if np.isnan(touch[i]):
                if on[f]:
                    touch[i] = s[i]
                else:
                    s[i] += 0.25 * CLOSE_DS
            base = schema.NUM_ARM_JOINTS + 4 * f
            t[base: base + 4] = env.finger_config(f, s[i])
        if not np.isnan(touch).any():
            break
        env.hold(t, 1)
    if np.isnan(touch).any():
        raise RuntimeError(f"{task}: fingers {[schema.FINGERS[f] for f in obj.fingers]} touch at {touch}: some "
                           "never touched the object")
    record = {
        "task": task,
        "made_by": "python -m vibeact.envs.authoring <task>: mink IK (palm body orientation PALM_ROT: fingers "
                   "down, palm facing +x; posture task toward home; targets re-aimed IK_CORRECTIONS times by the "
                   "measured palm error) for the palm positions of phases 2-4; touch_s: closing value (CLOSE_DIR "
                   "scale) at which each finger first touched the object in a slow close from open",
        "object": obj.name,
        "object_pose": list(obj.pose()),
        "palm_positions": {k: v.tolist() for k, v in palm.items()},
        "approach": arm["approach"].round(6).tolist(),
        "descend": arm["descend"].tolist(),
        "move_in": arm["move_in"].tolist(),
        "ik_aim": {k: v.tolist() for k, v in aim.items()},
        "palm_error_m": round(palm_error, 5),
        "fingers": [schema.FINGERS[f] for f in obj.fingers],
        "touch_s": touch.round(4).tolist(),
        "close_dir": {"mcp_pip_dip": CLOSE_DIR.tolist(), "rot": list(obj.rot)},
        "arm_joints": list(schema.ARM_JOINTS),
    }
    if write:
        GRASP_DIR.mkdir(parents=True, exist_ok=True)
        grasp_path(task).write_text(json.dumps(record, indent=1) + "\n")
    return record


def main(task: str) -> dict:
    rec = author(task)
    return {"task": task, "wrote": str(grasp_path(task)), "touch_s": rec["touch_s"],
            "palm_error_m": rec["palm_error_m"]}
