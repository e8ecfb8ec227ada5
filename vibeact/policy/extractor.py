"""SB3 features extractor for the rig's observation dict: PointNet for the point cloud, MLPs for
proprioception and tactile, concatenated.

The branches are built from the keys the observation space has: the ``none`` tactile variant has no
``"tactile"`` key and gets no tactile branch.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from vibeact import schema
from vibeact.policy.pointnet import PointNet

# Observation keys of the sim envs (the envs' contract; kept here until vibeact.schema names them).
PROPRIO_KEY = schema.OBS_PROPRIO_KEY
POINT_CLOUD_KEY = schema.OBS_POINT_CLOUD_KEY
TACTILE_KEY = schema.OBS_TACTILE_KEY
OBSERVATION_KEYS = (PROPRIO_KEY, POINT_CLOUD_KEY, TACTILE_KEY)


def mlp(in_dim: int, dims: Sequence[int], activation: type[nn.Module]) -> nn.Sequential:
    """``Linear → activation`` for each width in ``dims``."""
    layers: list[nn.Module] = []
    for d in dims:
        layers += [nn.Linear(in_dim, d), activation()]
        in_dim = d
    return nn.Sequential(*layers)


class VibeActExtractor(BaseFeaturesExtractor):
    """Concatenation of an MLP over ``"proprio"`` (P,), a PointNet over ``"point_cloud"`` (N, 3) and an MLP
    over ``"tactile"`` (k,), in that order, for whichever of these keys the Dict space has.

    Parameters
    ----------
    observation_space
        ``spaces.Dict`` with a subset of ``"proprio"``, ``"point_cloud"``, ``"tactile"`` (Box, float).
    pointnet_dims, pointnet_out
        Per-point widths and the pooled projection width of the PointNet.
    proprio_dims, tactile_dims
        Widths of the proprioception and tactile MLPs (the last one is the branch's output width).
    activation
        Activation class, or its name (``"relu"``, ``"elu"``, ``"tanh"``, ``"gelu"``).
    precision
        ``"fp32"``, or ``"bf16"``: the branches run under bfloat16 autocast and the features come back as
        float32, so the actor and critic heads, the distribution and the losses stay float32.
    """

    def __init__(self, observation_space: gym.spaces.Dict, pointnet_dims: Sequence[int] = (64, 128, 256),
                 pointnet_out: int = 128, proprio_dims: Sequence[int] = (128, 128),
                 tactile_dims: Sequence[int] = (64, 64), activation: type[nn.Module] | str = nn.ReLU,
                 precision: str = "fp32"):
        if not isinstance(observation_space, gym.spaces.Dict):
            raise TypeError(f"VibeActExtractor expects a gymnasium spaces.Dict observation space with keys "
                            f"{OBSERVATION_KEYS}, got {type(observation_space).__name__}")
        unknown = sorted(set(observation_space.spaces) - set(OBSERVATION_KEYS))
        if unknown:
            raise ValueError(f"observation space has keys {unknown} the policy has no branch for; "
                             f"expected a subset of {OBSERVATION_KEYS}")
        present = [k for k in OBSERVATION_KEYS if k in observation_space.spaces]
        if not present:
            raise ValueError(f"observation space has none of the keys {OBSERVATION_KEYS}")
        act = activation_class(activation)
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be 'fp32' or 'bf16' (resolve 'auto' first), got {precision!r}")

        branches: dict[str, nn.Module] = {}
        widths: dict[str, int] = {}
        for key in present:
            shape = observation_space.spaces[key].shape
            if key == POINT_CLOUD_KEY:
                if len(shape) != 2 or shape[1] != 3:
                    raise ValueError(f"observation '{key}' must have shape (N, 3), got {shape}")
                net = PointNet(pointnet_dims, pointnet_out, act)
                widths[key] = net.out_dim
            else:
                if len(shape) != 1 or shape[0] < 1:
                    raise ValueError(f"observation '{key}' must be a non-empty vector, got shape {shape}")
                dims = proprio_dims if key == PROPRIO_KEY else tactile_dims
                if not dims:
                    raise ValueError(f"the '{key}' branch needs at least one layer width")
                net = mlp(shape[0], dims, act)
                widths[key] = dims[-1]
            branches[key] = net
        super().__init__(observation_space, features_dim=sum(widths.values()))
        self.branches = nn.ModuleDict(branches)
        self.branch_dims = widths
        self.precision = precision

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.precision == "fp32":
            return torch.cat([net(observations[key].float()) for key, net in self.branches.items()], dim=-1)
        device_type = next(iter(observations.values())).device.type
        with torch.autocast(device_type=device_type, dtype=torch.bfloat16):
            feats = [net(observations[key]) for key, net in self.branches.items()]
        return torch.cat(feats, dim=-1).float()


ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh, "gelu": nn.GELU}


def activation_class(activation: type[nn.Module] | str) -> type[nn.Module]:
    """An activation class from itself or its name (relu, elu, tanh, gelu)."""
    if isinstance(activation, str):
        try:
            return ACTIVATIONS[activation.lower()]
        except KeyError:
            raise ValueError(f"unknown activation {activation!r}; expected one of {sorted(ACTIVATIONS)}") from None
    return activation
