"""What changes with the training step besides the weights (paper §IV-C): the learning-rate
schedule (``lr_factor``: warm-up, then constant or DP3's cosine decay) and the exponential moving
average of the weights (``ema_decay``, ``ema_update``: diffusion_policy's EMAModel).

Both are pure functions of the step, so a resumed run continues them exactly.
"""
from __future__ import annotations

import numpy as np
import torch


def ema_decay(step: int, power: float, inv_gamma: float, lo: float, hi: float) -> float:
    """diffusion_policy's EMAModel warm-up: decay = 1 - (1 + step / inv_gamma) ** -power, clipped."""
    value = 1.0 - (1.0 + step / inv_gamma) ** -power
    return float(min(max(value, lo), hi))


@torch.no_grad()
def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model for parameters; buffers copied."""
    for pe, pm in zip(ema.parameters(), model.parameters()):
        pe.mul_(decay).add_(pm.detach(), alpha=1.0 - decay)
    for be, bm in zip(ema.buffers(), model.buffers()):
        be.copy_(bm)


def lr_factor(step: int, schedule: str, warmup: int, horizon: int) -> float:
    """Learning-rate multiplier at ``step``: linear warm-up over ``warmup`` steps, then constant or
    half-cosine decay to 0 at ``horizon`` (diffusers' get_cosine_schedule_with_warmup, as DP3 trains;
    clamped at 0 past the horizon). A pure function of the step, so a resumed run is exact."""
    if warmup > 0 and step < warmup:
        return float(step) / float(warmup)
    if schedule == "constant":
        return 1.0
    progress = min(1.0, max(0.0, (step - warmup) / max(1, horizon - warmup)))
    return 0.5 * (1.0 + float(np.cos(np.pi * progress)))
