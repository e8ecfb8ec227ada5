"""Offline authoring of the tasks' grasps (``assets/grasps/<task>.json``): IK searches and scripted trials that
the envs never run. ``python -m vibeact.envs.authoring <task>`` rewrites one task's file and prints a summary.

Each module here has ``main() -> dict`` (author, write, summarise); the envs only load the JSON.
"""

from __future__ import annotations

#: Task → the authoring module that writes its grasp.
AUTHORS: dict[str, str] = {
    "cube_rotation": "vibeact.envs.authoring.cube_rotation",
    "peg_in_hole": "vibeact.envs.authoring.peg_in_hole",
    "hex_nut_fingers": "vibeact.envs.authoring.hex_nut",
    "cracker_climb": "vibeact.envs.authoring.climb",
    "peg_climb": "vibeact.envs.authoring.climb",
}
