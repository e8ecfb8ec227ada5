"""A tiny env with the rig's observation contract for the policy tests (its own module so that Ray workers,
which share the tests' import path, can import it by name: ``--env_id=dummy_rig:vibeact_test/DummyRig-v0``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from vibeact.policy.ppo import observation_space

DUMMY_ID = "vibeact_test/DummyRig-v0"
VARIANT_DIMS = {"none": 0, "onset": 4, "onset+slip": 8, "full": 12, "dense": 12, "dense+smoother": 12}


class DummyRigEnv(gym.Env):
    """Random observations in the envs' Dict contract, a reward for matching a target action, fixed-length
    episodes ending by truncation, ``info`` with ``success`` and ``dropped``."""

    metadata = {"render_modes": []}

    def __init__(self, tactile: str = "full", action_dim: int = 5, num_points: int = 32, proprio_dim: int = 6,
                 episode_length: int = 8):
        self.observation_space = observation_space(VARIANT_DIMS[tactile], proprio_dim, num_points)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        self.episode_length = episode_length
        self._t = 0
        self._score = 0.0

    def _obs(self):
        obs = {k: self.np_random.uniform(-1, 1, s.shape).astype(np.float32) for k, s in self.observation_space.items()}
        obs["point_cloud"][-4:] = 0.0  # missing points
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._score = 0, 0.0
        return self._obs(), {"success": False, "dropped": False}

    def step(self, action):
        self._t += 1
        reward = float(-np.mean((np.asarray(action) - 0.5) ** 2))
        self._score += reward
        info = {"success": bool(self._score > -0.5 * self._t * 0.3), "dropped": bool(self._t % 2 == 0 and reward < -1)}
        return self._obs(), reward, False, self._t >= self.episode_length, info


if DUMMY_ID not in gym.registry:
    gym.register(DUMMY_ID, entry_point=DummyRigEnv)
