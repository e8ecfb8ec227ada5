"""Rendering: every task renders RGB frames offscreen, and gymnasium's RecordVideo records them (EGL, subprocess:
MUJOCO_GL must be set before mujoco is imported, and the test session has imported it already)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vibeact.envs import TASKS

SCRIPT = r"""
import sys
import gymnasium as gym
import numpy as np
import vibeact.envs
out = sys.argv[1]
for task in sys.argv[2:]:
    env = gym.make(vibeact.envs.env_id(task), render_mode="rgb_array", episode_steps=3, tactile="none")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8, frame.shape
    assert frame.std() > 5.0, "a blank frame"
    env.close()
env = gym.wrappers.RecordVideo(gym.make(vibeact.envs.env_id("cube_rotation"), render_mode="rgb_array",
                                        episode_steps=4, tactile="none"), out, name_prefix="clip",
                               episode_trigger=lambda k: True)
env.reset(seed=0)
for _ in range(4):
    env.step(env.action_space.sample())
env.close()
print("ok")
"""


def test_every_task_renders_and_record_video_writes_a_clip(tmp_path: Path):
    pytest.importorskip("moviepy")
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": os.pathsep.join(sys.path)}
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path), *TASKS], env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    clips = list(tmp_path.glob("clip*.mp4"))
    assert clips and clips[0].stat().st_size > 1000


def test_render_mode_is_checked():
    from vibeact.envs.touch import TableTouchEnv

    with pytest.raises(ValueError, match="render_mode"):
        TableTouchEnv(render_mode="human")
    assert TableTouchEnv(episode_steps=2).render() is None

