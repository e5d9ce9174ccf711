"""DP3's PointNet encoder (paper §IV-C backbone; DP3's ``PointNetEncoderXYZ`` form).

A shared per-point MLP (in -> 64 -> 128 -> 256, each Linear + LayerNorm + ReLU), max-pooled
over points, projected to the encoding (Linear + LayerNorm). The same module encodes A1's XYZ
cloud (3 channels) and the six-channel visuotactile cloud.

Pooling (``pool``): ``"amax"`` (``Tensor.amax``, the default) or ``"max"`` (``torch.max(x, 1)``
values, as DP3's code). The forward is identical; the backward differs only where several
points tie exactly for a channel's maximum: amax splits the gradient evenly among them, max
gives it to one (ties at 0 after the ReLU get no gradient either way). amax's backward builds
two float copies of the (B, N, 256) tie mask, about 10 % of a cpu-profile training step.
"""
from __future__ import annotations

import torch
from torch import nn

POOLS = ("amax", "max")


class PointNetEncoder(nn.Module):
    def __init__(self, in_channels: int, hidden: tuple[int, ...] = (64, 128, 256), out_dim: int = 64,
                 pool: str = "amax"):
        super().__init__()
        if pool not in POOLS:
            raise ValueError(f"pointnet: pool {pool!r}: expected one of {POOLS}")
        self.pool = pool
        layers: list[nn.Module] = []
        prev = in_channels
        for h in hidden:
            layers += [nn.Linear(prev, h), nn.LayerNorm(h), nn.ReLU()]
            prev = h
        self.mlp = nn.Sequential(*layers)
        self.projection = nn.Sequential(nn.Linear(prev, out_dim), nn.LayerNorm(out_dim))
        self.in_channels = in_channels
        self.out_dim = out_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, C) points -> (B, out_dim) encoding."""
        if points.ndim != 3 or points.shape[-1] != self.in_channels:
            raise ValueError(f"pointnet: points: expected (B, N, {self.in_channels}), got {tuple(points.shape)}")
        features = self.mlp(points)
        pooled = features.amax(dim=1) if self.pool == "amax" else features.max(dim=1).values
        return self.projection(pooled)
