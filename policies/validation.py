"""The validation split of a training run and its open-loop figures (paper §IV-C training;
``TrainConfig.val_episodes``, ``val_every``, ``val_windows``).

``split_episodes`` holds out the last whole demonstrations of a training set; ``open_loop_errors``
measures the diffusion loss and the open-loop action error of a policy on fixed windows of a
split, with noise from a generator seeded by the run's seed alone, so records are comparable.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from .dataset import BatchSampler, TrainingSet
from .policy import VisuotactileDiffusionPolicy


def split_episodes(data: TrainingSet, val_episodes: int) -> tuple[TrainingSet, TrainingSet | None]:
    """Hold out the last ``val_episodes`` whole demonstrations (store order) for validation.

    Returns (train, val); val is None when ``val_episodes`` is 0. At least one episode must remain.
    """
    n = len(data.episode_ends)
    if val_episodes <= 0:
        return data, None
    if val_episodes >= n:
        raise ValueError(f"training set {Path(data.path).name}: setting 'val_episodes' {val_episodes}: "
                         f"expected fewer than its {n} episodes")
    cut = int(data.episode_ends[n - val_episodes - 1])

    def part(lo: int, hi: int, ends: np.ndarray) -> TrainingSet:
        sl = slice(lo, hi)
        pick = lambda a: None if a is None else a[sl]  # noqa: E731
        return dataclasses.replace(data, episode_ends=ends, state=data.state[sl], action=data.action[sl],
                                   cloud=data.cloud[sl], attn_target=pick(data.attn_target),
                                   attn_mask=pick(data.attn_mask), object_position=pick(data.object_position))

    return (part(0, cut, data.episode_ends[: n - val_episodes]),
            part(cut, data.n_frames, data.episode_ends[n - val_episodes:] - cut))


@torch.no_grad()
def open_loop_errors(policy: VisuotactileDiffusionPolicy, sampler: BatchSampler, n_windows: int, seed: int,
                     device: torch.device) -> dict[str, float]:
    """Diffusion loss and open-loop action error (radians) on ``n_windows`` fixed, evenly spaced windows.

    ``first``: mean absolute joint error of the first predicted action against the recorded one;
    ``chunk``: the same over the ``n_action_steps`` actions a rollout executes before replanning.
    Noise and timesteps come from a generator seeded by ``seed`` alone, so records are comparable.
    """
    ids = np.unique(np.linspace(0, len(sampler) - 1, min(n_windows, len(sampler))).round().astype(np.int64))
    batch = sampler.collate(ids, device)
    was_training = policy.training
    policy.eval()
    gen = torch.Generator(device=device).manual_seed(int(seed))
    diffusion = float(policy.compute_loss(batch, generator=gen)["diffusion"])
    pred = policy.predict_action(batch["obs"], generator=gen)["action"]
    err = (pred - batch["action"]).abs()
    k = policy.config.n_action_steps
    if was_training:
        policy.train()
    return {"diffusion": diffusion, "first_action_err": float(err[:, 0].mean()),
            "chunk_err": float(err[:, :k].mean())}
