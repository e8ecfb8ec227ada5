"""The policy observation, built one way for training (:class:`~vibeact.envs.base.RigEnv`) and deployment
(:class:`vibeact.deploy.loop.ControlLoop`): the same numbers from the same joint state, targets, tactile vector
and points, or a policy trained in simulation would see a different input on the robot.

* ``proprio`` (46,): joint positions then joint targets (schema.JOINTS order), each mapped to [-1, 1] by the
  joint's range and clipped;
* ``point_cloud`` (N, 3): task-frame points, clipped to [-1, 1] m;
* ``tactile`` (k,): the variant's observed components of z (:func:`vibeact.tactile.observation_mask`), speeds
  divided by ``m_max`` — m in the legacy variants, both EMAs of v in the dense ones — so every input is in
  [0, 1]; absent for ``none``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vibeact import schema
from vibeact import tactile as tactile_rep

#: Observation variant → the TactileStream form that computes its z.
STREAM_FORM = {name: v.form for name, v in tactile_rep.TACTILE_VARIANT_REGISTRY.items()}


@dataclass
class ObservationSpec:
    """Maps (joint state, targets, z, points) to the policy's observation for one tactile variant."""

    q_lo: np.ndarray
    q_hi: np.ndarray
    variant: str
    mask: np.ndarray  # (12,) bool: observed tactile components
    scale: np.ndarray  # (12,) 1 or 1 / m_max

    @classmethod
    def for_variant(cls, variant: str, q_lo: np.ndarray, q_hi: np.ndarray,
                    params: tactile_rep.TactileParams = tactile_rep.DEFAULT_PARAMS) -> ObservationSpec:
        if variant not in STREAM_FORM:
            raise ValueError(f"tactile variant {variant!r}: expected one of {tuple(STREAM_FORM)}")
        scale = np.ones(schema.TACTILE_DIM)
        scale[1::3] = 1.0 / params.m_max
        if STREAM_FORM[variant] != "legacy":
            scale[0::3] = 1.0 / params.m_max
        return cls(np.asarray(q_lo, dtype=np.float64), np.asarray(q_hi, dtype=np.float64), variant,
                   tactile_rep.observation_mask(variant), scale)

    @classmethod
    def from_env(cls, env) -> ObservationSpec:
        """The spec of an env (or a gymnasium wrapper of one)."""
        return getattr(env, "unwrapped", env).obs_spec

    @property
    def has_tactile(self) -> bool:
        return bool(self.mask.any())

    @property
    def tactile_dim(self) -> int:
        return int(self.mask.sum())

    @cached_property
    def _lo2(self) -> np.ndarray:
        return np.concatenate([self.q_lo, self.q_lo])

    @cached_property
    def _span2(self) -> np.ndarray:
        span = self.q_hi - self.q_lo
        return np.concatenate([span, span])

    def build(self, q: np.ndarray, targets: np.ndarray, z: np.ndarray, point_cloud: np.ndarray) -> dict:
        # every step: one pass over the 46 values (the same arithmetic per value as mapping q and targets apart)
        prop = 2.0 * (np.concatenate((q, targets)) - self._lo2) / self._span2 - 1.0
        obs = {
            schema.OBS_PROPRIO_KEY: np.clip(prop, -1.0, 1.0).astype(np.float32),
            schema.OBS_POINT_CLOUD_KEY: np.clip(np.asarray(point_cloud, dtype=np.float32), -1.0, 1.0),
        }
        if self.has_tactile:
            obs[schema.OBS_TACTILE_KEY] = np.clip(np.asarray(z) * self.scale, 0.0, 1.0)[self.mask].astype(np.float32)
        return obs
