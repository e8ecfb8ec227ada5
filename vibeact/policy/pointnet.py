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

#: points per chunk of the autograd-free passes (2048 points × 64 channels × 4 B = 512 KiB per activation,
#: about a core's L2; measured against unchunked in docs/results.md, "PPO throughput")
CHUNK_POINTS = 2048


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
        if torch.is_grad_enabled() and any(p.requires_grad for p in self.point_mlp.parameters()):
            # The max routes each channel's gradient to one point: points that win no channel get exactly zero
            # gradient through the whole MLP. So the MLP runs over every point without autograd (in cache-sized
            # chunks) to find the winners, and once more with autograd over the winners only (C per cloud
            # instead of N): the same pooled values and the same gradients at a fraction of the cost.
            with torch.no_grad():
                winners = self._chunked(points, argmax=True)  # (B, C)
            picked = torch.gather(points, 1, winners.unsqueeze(-1).expand(-1, -1, points.shape[-1]))
            pooled = self.point_mlp(picked).amax(dim=1)
        else:
            pooled = self._chunked(points, argmax=False)  # (B, C)
        pooled = torch.where(valid.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled))
        return self.project(pooled)

    def _chunked(self, points: torch.Tensor, argmax: bool) -> torch.Tensor:
        """Max (or argmax) over points of the per-point MLP, ``CHUNK_POINTS`` points at a time: the (B, N, C)
        activations of a whole minibatch do not fit in cache, a chunk's do."""
        step = max(1, CHUNK_POINTS // max(points.shape[1], 1))
        out = [self.point_mlp(points[i:i + step]).argmax(dim=1) if argmax else
               self.point_mlp(points[i:i + step]).amax(dim=1) for i in range(0, points.shape[0], step)]
        return out[0] if len(out) == 1 else torch.cat(out)
