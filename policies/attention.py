"""TACIT's spatial attention head and attention loss (paper §III-A Eq. 5-6, §III-B Eq. 7-11).

One equation per function. Shapes: B batch, N whole sampled cloud (camera + tactile),
camera points first (the first ``n_camera`` slots, docs/INTERFACES.md) and marked by the
visual-mask channel.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def masked_logits(raw: torch.Tensor, visual_mask: torch.Tensor) -> torch.Tensor:
    """Paper §III-B, Eq. 7: l_i = phi(p_i) on camera points (i in V_t), -inf elsewhere."""
    return torch.where(visual_mask, raw, torch.full_like(raw, float("-inf")))


def attention_weights(logits: torch.Tensor, tau: float) -> torch.Tensor:
    """Paper §III-B, Eq. 8: w = softmax(l / tau) over camera points (masked points get exactly 0)."""
    return torch.softmax(logits / tau, dim=-1)


def pooled_feature(weights: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Paper §III-B, Eq. 9: p_bar = sum_i w_i p_i, (B, N) x (B, N, C) -> (B, C)."""
    return torch.einsum("bn,bnc->bc", weights, points)


def peak_relevance(logits: torch.Tensor) -> torch.Tensor:
    """Paper §III-B, Eq. 10: rho = max over camera points of sigmoid(l_i) (masked -inf give 0)."""
    return torch.sigmoid(logits).amax(dim=-1)


def scaled_entropy(logits: torch.Tensor, tau: float, visual_mask: torch.Tensor, n_total: int) -> torch.Tensor:
    """Paper §III-B, Eq. 10: H = -sum_{i in V} w_i log w_i / log N, N = the whole sampled cloud."""
    log_w = torch.log_softmax(logits / tau, dim=-1)
    log_w = torch.where(visual_mask, log_w, torch.zeros_like(log_w))
    return -(log_w.exp() * log_w * visual_mask).sum(dim=-1) / math.log(n_total)


def attention_bce(logits: torch.Tensor, target: torch.Tensor, frame_mask: torch.Tensor,
                  point_mask: torch.Tensor) -> torch.Tensor:
    """Paper §III-A, Eq. 5: mean over supervised frames t and camera points i of BCE(sigmoid(l_i), h_i).

    ``logits``/``target``/``point_mask`` (B, H, M) over the M camera slots of H heads, ``frame_mask``
    (B, H) = v_t per head. Unsupervised frames and masked points contribute nothing; with no
    supervised frame in the batch the loss is 0.
    """
    safe = torch.where(point_mask, logits, torch.zeros_like(logits))  # no -inf inside the BCE
    bce = F.binary_cross_entropy_with_logits(safe, target, reduction="none")
    weight = (frame_mask[..., None] & point_mask).to(bce.dtype)
    return (bce * weight).sum() / weight.sum().clamp_min(1.0)


def joint_objective(diffusion: torch.Tensor, attention: torch.Tensor, lambda_att: float) -> torch.Tensor:
    """Paper §III-A, Eq. 6: L = L_diff + lambda_att L_attn (exactly L_diff when lambda_att = 0)."""
    if lambda_att == 0:
        return diffusion
    return diffusion + lambda_att * attention


class AttentionHead(nn.Module):
    """One hand's head: phi (6 -> 64 -> 64 -> 1, shared over points) and g (8 -> 16)."""

    def __init__(self, in_channels: int = 6, hidden: tuple[int, ...] = (64, 64), summary_dim: int = 8,
                 feature_dim: int = 16, tau: float = 1.0):
        super().__init__()
        layers: list[nn.Module] = []
        prev = in_channels
        for h in hidden:
            layers += [nn.Linear(prev, h), nn.ReLU()]
            prev = h
        layers.append(nn.Linear(prev, 1))
        self.phi = nn.Sequential(*layers)
        if summary_dim != in_channels + 2:
            raise ValueError(f"attention head: summary_dim {summary_dim}: expected {in_channels + 2} ([p_bar, rho, H])")
        self.g = nn.Linear(summary_dim, feature_dim)
        self.tau = float(tau)

    def forward(self, points: torch.Tensor, visual_mask: torch.Tensor, n_camera: int,
                oracle_xyz: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """points (B, N, 6) normalised cloud, visual_mask (B, N) bool.

        phi is evaluated on the first ``n_camera`` slots only (every later slot is tactile and
        masked by Eq. 7 anyway); returns logits/weights over the whole cloud (B, N), the
        conditioning feature c (B, 16) and the summary terms. ``oracle_xyz`` (B, 3), normalised
        like the points, replaces the XYZ of p_bar before g (the oracle-conditioning diagnostic).
        """
        b, n, _ = points.shape
        raw_cam = self.phi(points[:, :n_camera]).squeeze(-1)
        raw = torch.cat([raw_cam, raw_cam.new_full((b, n - n_camera), float("-inf"))], dim=1)
        logits = masked_logits(raw, visual_mask)
        w = attention_weights(logits, self.tau)
        p_bar = pooled_feature(w, points)
        if oracle_xyz is not None:
            p_bar = torch.cat([oracle_xyz.to(p_bar.dtype), p_bar[:, 3:]], dim=-1)
        rho = peak_relevance(logits)
        entropy = scaled_entropy(logits, self.tau, visual_mask, n)
        c = self.g(torch.cat([p_bar, rho[:, None], entropy[:, None]], dim=-1))
        return {"logits": logits, "weights": w, "p_bar": p_bar, "rho": rho, "entropy": entropy, "feature": c}
