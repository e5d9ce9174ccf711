"""Min-max normalisation to [-1, 1] from dataset statistics (as DP3's LinearNormalizer).

Fields: ``agent_pos`` (state), ``action``, ``point_xyz`` (XYZ of the six-channel cloud),
``force`` (its force channel), ``dp3_xyz`` (XYZ of A1's cloud). Mask channels are never
touched. Statistics are plain numpy ``{"min": (D,), "max": (D,)}`` per field, fitted once at
training start and saved in the checkpoint.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

FIELDS = ("agent_pos", "action", "point_xyz", "force", "dp3_xyz")


def field_dims(state_dim: int, action_dim: int) -> dict[str, int]:
    return {"agent_pos": state_dim, "action": action_dim, "point_xyz": 3, "force": 1, "dp3_xyz": 3}


def fit_stats(arrays: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Per-dimension min and max of each field, reducing over every axis but the last."""
    stats = {}
    for name, arr in arrays.items():
        a = np.asarray(arr, dtype=np.float64)
        if a.ndim < 1 or a.size == 0:
            raise ValueError(f"normaliser: field {name!r}: expected a non-empty array, got shape {a.shape}")
        flat = a.reshape(-1, a.shape[-1])
        if not np.all(np.isfinite(flat)):
            raise ValueError(f"normaliser: field {name!r}: expected finite values")
        stats[name] = {"min": flat.min(axis=0).astype(np.float32), "max": flat.max(axis=0).astype(np.float32)}
    return stats


def range_scale_offset(lo: np.ndarray, hi: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Affine map y = scale * x + offset sending [lo, hi] to [-1, 1] per dimension.

    A dimension whose range is below ``eps`` is constant: it is centred (sent to 0) unscaled.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    span = hi - lo
    const = span < eps
    scale = np.where(const, 1.0, 2.0 / np.where(const, 1.0, span))
    offset = np.where(const, -(lo + hi) / 2.0, -1.0 - scale * lo)
    return scale.astype(np.float32), offset.astype(np.float32)


class Normalizer(nn.Module):
    """Holds scale/offset (and the raw min/max) of every field as buffers (saved with the model)."""

    def __init__(self, dims: dict[str, int], eps: float = 1e-4):
        super().__init__()
        self.dims = dict(dims)
        self.eps = float(eps)
        for name, d in self.dims.items():
            self.register_buffer(f"{name}_scale", torch.ones(d))
            self.register_buffer(f"{name}_offset", torch.zeros(d))
            self.register_buffer(f"{name}_min", torch.full((d,), -1.0))
            self.register_buffer(f"{name}_max", torch.full((d,), 1.0))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def set_stats(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        for name, d in self.dims.items():
            if name not in stats:
                raise ValueError(f"normaliser: field {name!r}: missing from the statistics")
            lo = np.asarray(stats[name]["min"], dtype=np.float32).reshape(-1)
            hi = np.asarray(stats[name]["max"], dtype=np.float32).reshape(-1)
            if lo.shape != (d,) or hi.shape != (d,):
                raise ValueError(f"normaliser: field {name!r}: expected min/max of shape ({d},), got "
                                 f"{lo.shape}/{hi.shape}")
            scale, offset = range_scale_offset(lo, hi, self.eps)
            dev = getattr(self, f"{name}_scale").device
            getattr(self, f"{name}_scale").copy_(torch.as_tensor(scale, device=dev))
            getattr(self, f"{name}_offset").copy_(torch.as_tensor(offset, device=dev))
            getattr(self, f"{name}_min").copy_(torch.as_tensor(lo, device=dev))
            getattr(self, f"{name}_max").copy_(torch.as_tensor(hi, device=dev))
        self.fitted.fill_(True)

    def get_stats(self) -> dict[str, dict[str, np.ndarray]]:
        return {
            name: {"min": getattr(self, f"{name}_min").detach().cpu().numpy().copy(),
                   "max": getattr(self, f"{name}_max").detach().cpu().numpy().copy()}
            for name in self.dims
        }

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return x * getattr(self, f"{name}_scale") + getattr(self, f"{name}_offset")

    def unnormalize(self, name: str, y: torch.Tensor) -> torch.Tensor:
        return (y - getattr(self, f"{name}_offset")) / getattr(self, f"{name}_scale")

    def normalize_cloud(self, cloud: torch.Tensor, xyz_field: str, force_channel: int = 3) -> torch.Tensor:
        """Normalise XYZ (and, for six channels, force); mask channels pass through unchanged."""
        xyz = self.normalize(xyz_field, cloud[..., :3])
        if cloud.shape[-1] == 3:
            return xyz
        force = self.normalize("force", cloud[..., force_channel:force_channel + 1])
        return torch.cat([xyz, cloud[..., 3:force_channel], force, cloud[..., force_channel + 1:]], dim=-1)
