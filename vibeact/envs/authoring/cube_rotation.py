"""Authoring of ``cube_rotation``'s grasp (``assets/grasps/cube_rotation.json``).

The arm configuration comes from mink IK (a frame task on ``hand/palm_site`` with the palm normal pointing +z,
fingers along world -y, palm site at ``PALM_POS``); each finger's joint configuration from a grid search over its
four joints for a fingertip touching a side face of the cube (tip 2 mm inside the face, away from edges, the
finger's other links clear of the cube); the cube pose relative to the palm site is then measured after the hand
has held it for a while in simulation, and the arm targets are offset by the servos' sag under gravity.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.envs.cube_rotation import CUBE, CUBE_HALF, CUBE_IN_PALM, GRASP_PATH, PALM_POS, PALM_ROT, CubeRotationEnv
from vibeact.envs.ik import PALM_SITE, MinkArm


def _palm_up_arm(iterations: int = 400) -> tuple[np.ndarray, float, float]:
    """Arm joints (7,) that put the palm site at PALM_POS with PALM_ROT (mink), and the position/angle errors."""
    ik = MinkArm(PALM_SITE, "site")
    ik.start()
    arm = ik.solve(np.asarray(PALM_POS), np.asarray(PALM_ROT), iterations)
    return (arm, *ik.error())


#: Grid points per joint, tip depth inside the face [m], tolerance [m], clearance of the other links [m], and
#: how far from the face's edges the touch must be [m].
_GRID, _TIP_DEPTH, _TIP_TOL, _CLEAR, _EDGE = 13, 0.002, 0.003, 0.003, 0.007
#: Fingers are placed in this order (middle first: it faces the cube's +x face squarely); each keeps this
#: distance [m] from the fingers placed before it.
_SEARCH_ORDER, _FINGER_GAP = ("middle", "index", "ring", "thumb"), 0.004
#: Fixed-point iterations that offset the arm targets for the servos' sag under gravity.
_SAG_ITERATIONS = 4


def _finger_search(env: CubeRotationEnv) -> tuple[np.ndarray, dict[str, str]]:
    """Hand joints (16,) whose fingertips each touch a side face of the cube (kinematic grid search)."""
    m, d, sc = env.model, env.data, env.scene
    cube_geom = int(sc.objects[CUBE].geom_ids[0])
    fromto = np.zeros(6)
    hand = np.zeros(schema.NUM_HAND_JOINTS)
    faces: dict[str, str] = {}
    prefixes = {"index": "if_", "middle": "mf_", "ring": "rf_", "thumb": "th_"}
    placed: list[int] = []  # geoms of the fingers placed so far
    for finger in _SEARCH_ORDER:
        fi = schema.FINGERS.index(finger)
        tip = int(sc.fingertip_geoms[finger][0])
        links = [g for g in sc.hand_geoms if m.geom(g).name.startswith(sc.rig.hand_prefix + prefixes[finger])]
        adr = sc.hand_qpos_adr[4 * fi: 4 * fi + 4]
        jids = m.dof_jntid[sc.hand_dof_adr[4 * fi: 4 * fi + 4]]
        grids = [np.linspace(lo, hi, _GRID) for lo, hi in m.jnt_range[jids]]
        best, best_cost = None, np.inf
        for js in itertools.product(*grids):
            d.qpos[adr] = js
            mujoco.mj_kinematics(m, d)
            dist = mujoco.mj_geomDistance(m, d, tip, cube_geom, 0.05, fromto)
            if abs(dist + _TIP_DEPTH) > _TIP_TOL:
                continue
            if min(mujoco.mj_geomDistance(m, d, g, cube_geom, 0.05, None) for g in links) < _CLEAR:
                continue
            if placed and min(mujoco.mj_geomDistance(m, d, g, o, 0.05, None) for g in (*links, tip)
                              for o in placed) < _FINGER_GAP:
                continue
            p, r = env.palm_frame()
            rel = r.T @ (fromto[3:] - env.data.xpos[sc.objects[CUBE].body_id])
            k = int(np.argmax(np.abs(rel[:2])))
            if abs(rel[k]) < CUBE_HALF - 5e-4 or abs(rel[1 - k]) > CUBE_HALF - _EDGE or abs(rel[2]) > CUBE_HALF - _EDGE:
                continue
            cost = abs(dist + _TIP_DEPTH) / _TIP_TOL + 0.1 * float(np.abs(js).sum()) + 5.0 * abs(rel[2]) / CUBE_HALF
            if cost < best_cost:
                best, best_cost = np.asarray(js), cost
                faces[finger] = ("+x", "-x", "+y", "-y")[2 * k + int(rel[k] < 0)]
        if best is None:
            raise RuntimeError(f"cube_rotation authoring: no {finger} configuration touches a side face of the cube")
        hand[4 * fi: 4 * fi + 4] = best
        d.qpos[adr] = best
        mujoco.mj_kinematics(m, d)
        placed += [*links, tip]
    return hand, faces


def author(path: Path = GRASP_PATH, hold_actions: int = 60) -> dict:
    """Author the grasp (arm IK, finger search, settled cube pose) and write it to ``path``."""
    arm, pos_err, rot_err = _palm_up_arm()
    draft = {"arm_q": arm.tolist(), "arm_target": arm.tolist(), "hand_q": [0.0] * schema.NUM_HAND_JOINTS,
             "hand_q_settled": [0.0] * schema.NUM_HAND_JOINTS,
             "cube_in_palm": [*CUBE_IN_PALM, 1.0, 0.0, 0.0, 0.0]}
    tmp = Path(path).with_suffix(".draft.json")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(json.dumps(draft))
    try:
        env = CubeRotationEnv(tactile="none", randomize=False, grasp_path=tmp)
        m, d = env.model, env.data
        q = np.concatenate([arm, np.zeros(schema.NUM_HAND_JOINTS)])
        d.qpos[env.scene.qpos_adr] = q
        mujoco.mj_forward(m, d)
        env.set_cube_in_palm(np.asarray(draft["cube_in_palm"]))
        hand, faces = _finger_search(env)
        arm_target = arm.copy()
        for _ in range(_SAG_ITERATIONS):
            d.qpos[env.scene.qpos_adr] = np.concatenate([arm, hand])
            d.qvel[:] = 0.0
            env.apply_targets(np.concatenate([arm_target, hand]))
            mujoco.mj_forward(m, d)
            env.set_cube_in_palm(np.asarray(draft["cube_in_palm"]))
            env.hold(env.targets, hold_actions)
            arm_target = arm_target + (arm - env.q()[: schema.NUM_ARM_JOINTS])
        sag = float(np.abs(arm - env.q()[: schema.NUM_ARM_JOINTS]).max())
        palm_err = float(np.linalg.norm(env.palm_frame()[0] - np.asarray(PALM_POS)))
        settled = env.cube_in_palm()
        hand_settled = env.q()[schema.NUM_ARM_JOINTS:]
        on_cube = env.tips_on_cube()
    finally:
        tmp.unlink(missing_ok=True)
    grasp = {
        "task": "cube_rotation",
        "how": ("python -m vibeact.envs.authoring cube_rotation: arm_q from mink IK (FrameTask on hand/palm_site, "
                f"target position {list(PALM_POS)}, rotation {[list(r) for r in PALM_ROT]} = palm normal +z, "
                "fingers -y; posture task from the home pose); hand_q from a per-finger grid search "
                f"({_GRID} points per joint) for the fingertip {_TIP_DEPTH * 1e3:.0f} mm inside a side face of the "
                f"cube placed at {list(CUBE_IN_PALM)} in the palm site frame; cube_in_palm = the cube pose in the palm "
                f"site frame after holding the grasp for {hold_actions} control periods, hand_q_settled the hand's "
                "joint positions then (the pre-grasp starts from both); arm_target = arm_q offset "
                f"by the servos' sag under gravity ({_SAG_ITERATIONS} fixed-point iterations)"),
        "ik_error": {"position_m": pos_err, "orientation_rad": rot_err},
        "arm_q": [float(x) for x in arm],
        "arm_target": [float(x) for x in arm_target],
        "arm_sag_after_offset_rad": sag,
        "palm_position_error_m": palm_err,
        "hand_q": [float(x) for x in hand],
        "hand_q_settled": [float(x) for x in hand_settled],
        "cube_in_palm": [float(x) for x in settled],
        "finger_faces": faces,
        "tips_on_cube_after_hold": {f: bool(c) for f, c in zip(schema.FINGERS, on_cube, strict=True)},
    }
    Path(path).write_text(json.dumps(grasp, indent=2) + "\n")
    return grasp


def main() -> dict:
    """Author the grasp, rewrite the JSON, return a summary."""
    g = author()
    keys = ("ik_error", "palm_position_error_m", "finger_faces", "tips_on_cube_after_hold", "cube_in_palm")
    return {k: g[k] for k in keys}
