"""PointNet branch: a shared per-point MLP followed by a max over points (Qi et al., 2017).

The point cloud arrives as ``(B, N, 3)`` in metres relative to the task origin. Points the camera did not
return (missing rays, pixel dropout) are all-zero rows; they are masked out of the max so a dropped pixel
never looks like a point at the task origin. A cloud with no valid point at all gives a zero feature.

The max over points makes the branch invariant to the order of the points.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class PointNet(nn.Module):
    """Per-point MLP ``3 → point_dims…`` with activations, masked max-pool over points, then a linear
    projection to ``out_dim`` (with activation).

    Parameters
    ----------
    point_dims
        Widths of the shared per-point layers.
    out_dim
        Width of the pooled feature after the projection (``0``: no projection, the feature is the pooled
        last per-point width).
    activation
        Activation class used after every layer.
    """

    def __init__(self, point_dims: Sequence[int] = (64, 128, 256), out_dim: int = 128,
                 activation: type[nn.Module] = nn.ReLU, in_dim: int = 3):
        super().__init__()
        if not point_dims:
            raise ValueError("PointNet needs at least one per-point layer (point_dims is empty)")
        layers: list[nn.Module] = []
        width = in_dim
        for d in point_dims:
            layers += [nn.Linear(width, d), activation()]
            width = d
        self.point_mlp = nn.Sequential(*layers)
        self.project = nn.Sequential(nn.Linear(width, out_dim), activation()) if out_dim else nn.Identity()
        self.out_dim = out_dim or width

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """``points`` ``(B, N, 3)`` → ``(B, out_dim)``."""
        if points.ndim != 3:
            raise ValueError(f"PointNet expects a (batch, points, 3) point cloud, got shape {tuple(points.shape)}")
        valid = points.abs().sum(dim=-1) > 0  # (B, N): all-zero rows are missing points
        # A missing point is replaced by a copy of its cloud's first valid point before the per-point MLP: the
        # max over a set with duplicates is the max over the set, so this masks exactly, at the cost of a
        # (B, N, 3) select instead of a (B, N, C) fill of the features and its backward.
        first = valid.to(torch.uint8).argmax(dim=1)  # (B,): index of the first valid point (0 if none)
        anchor = points[torch.arange(points.shape[0], device=points.device), first].unsqueeze(1)  # (B, 1, 3)
        points = torch.where(valid.unsqueeze(-1), points, anchor)
        pooled = self.point_mlp(points).amax(dim=1)  # (B, C)
        pooled = torch.where(valid.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled))
        return self.project(pooled)
