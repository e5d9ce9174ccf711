"""DP3's PointNet encoder (paper §IV-C backbone; DP3's ``PointNetEncoderXYZ`` form).

A shared per-point MLP (in -> 64 -> 128 -> 256, each Linear + LayerNorm + ReLU), max-pooled
over points, projected to the encoding (Linear + LayerNorm). The same module encodes A1's XYZ
cloud (3 channels) and the six-channel visuotactile cloud.
"""
from __future__ import annotations

import torch
from torch import nn


class PointNetEncoder(nn.Module):
    def __init__(self, in_channels: int, hidden: tuple[int, ...] = (64, 128, 256), out_dim: int = 64):
        super().__init__()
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
        return self.projection(self.mlp(points).amax(dim=1))
