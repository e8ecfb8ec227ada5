"""Gymnasium environments of the five contact-rich tasks on the xArm7 + LEAP rig.

Importing this package registers them::

    import gymnasium as gym
    import vibeact.envs  # noqa: F401

    env = gym.make("vibeact/CubeRotation-v0", tactile="full")

Keyword arguments go to :class:`vibeact.envs.base.RigEnv` (``tactile``, ``randomize``, ``episode_steps``,
``n_points``, ``randomization``, ``render_mode="rgb_array"``, ``config``: the task's config dataclass, from
``<Env>.default_config()``; ``docs/tasks.md`` lists every value against the paper). Episodes are fixed-length
(400 actions) and end by truncation; the env does its own truncation, so no ``max_episode_steps`` is registered.
"""

from __future__ import annotations

import gymnasium as gym

from vibeact.envs.base import TACTILE_VARIANTS, RigEnv

#: Task name → (gymnasium id, entry point).
TASKS: dict[str, tuple[str, str]] = {
    "cracker_climb": ("vibeact/CrackerClimb-v0", "vibeact.envs.climb:CrackerClimbEnv"),
    "peg_climb": ("vibeact/PegClimb-v0", "vibeact.envs.climb:PegClimbEnv"),
    "peg_in_hole": ("vibeact/PegInHole-v0", "vibeact.envs.peg_in_hole:PegInHoleEnv"),
    "cube_rotation": ("vibeact/CubeRotation-v0", "vibeact.envs.cube_rotation:CubeRotationEnv"),
    "hex_nut_fingers": ("vibeact/HexNutFingers-v0", "vibeact.envs.hex_nut:HexNutFingersEnv"),
}
TASK_ENV_IDS: dict[str, str] = {task: env_id for task, (env_id, _) in TASKS.items()}


def env_id(task: str) -> str:
    """The gymnasium id of a task name (``cube_rotation`` → ``vibeact/CubeRotation-v0``)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}: expected one of {tuple(TASKS)}")
    return TASKS[task][0]


for _task, (_id, _entry) in TASKS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry, disable_env_checker=False)

__all__ = ["TACTILE_VARIANTS", "TASKS", "TASK_ENV_IDS", "RigEnv", "env_id"]
