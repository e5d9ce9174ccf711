"""Hand-built inputs for the policy tests: tiny configs, batches and training-set stores."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
import zarr

from policies.config import PolicyConfig, TrainConfig, policy_config


def tiny_arch(n_camera: int = 24, n_tactile_per_arm: int = 12, a1_single: int = 30,
              a1_bimanual: int = 40) -> PolicyConfig:
    """A small backbone and small clouds (tests run in seconds); feature sizes stay the paper's."""
    return PolicyConfig(down_dims=(16, 32, 64), diffusion_step_embed_dim=16, n_groups=4, kernel_size=3,
                        n_camera=n_camera, n_tactile_per_arm=n_tactile_per_arm,
                        a1_points_single=a1_single, a1_points_bimanual=a1_bimanual)


def tiny_policy_config(name: str, arms: int = 1, **arch) -> PolicyConfig:
    return policy_config(name, tiny_arch(**arch), arms)


def tiny_train_config(steps: int = 6, checkpoint_every: int = 2, observe_every: int = 1, batch_size: int = 4,
                      **arch) -> TrainConfig:
    return TrainConfig(profile="test", policy=tiny_arch(**arch), batch_size=batch_size, lr=1e-3, max_steps=steps,
                       checkpoint_every=checkpoint_every, observe_every=observe_every)


def six_channel_cloud(rng: np.random.Generator, b: int, n_camera: int, n_tactile: int) -> np.ndarray:
    """(b, n_camera + n_tactile, 6): camera points (force 0, visual 1) first, then tactile points."""
    cam = np.zeros((b, n_camera, 6), np.float32)
    cam[..., :3] = rng.uniform(-0.3, 0.3, (b, n_camera, 3)) + np.array([0.5, 0.0, 0.1])
    cam[..., 4] = 1.0
    tac = np.zeros((b, n_tactile, 6), np.float32)
    tac[..., :3] = rng.uniform(-0.05, 0.05, (b, n_tactile, 3)) + np.array([0.4, 0.1, 0.2])
    tac[..., 3] = rng.uniform(0.0, 2.0, (b, n_tactile))
    tac[..., 5] = 1.0
    return np.concatenate([cam, tac], axis=1)


def make_batch(config: PolicyConfig, b: int = 4, seed: int = 0, supervised: np.ndarray | None = None) -> dict:
    """A batch in the layout of docs/INTERFACES.md for ``config``; targets are Gaussians around a point."""
    rng = np.random.default_rng(seed)
    arms, m = config.arms, config.n_camera
    cloud = six_channel_cloud(rng, b, m, config.n_tactile_per_arm * arms)
    n_a1 = config.a1_points_single if arms == 1 else config.a1_points_bimanual
    dp3 = rng.uniform(-0.3, 0.3, (b, n_a1, 3)).astype(np.float32)
    centre = cloud[:, :1, :3]
    h = np.exp(-np.sum((cloud[:, :m, :3] - centre) ** 2, axis=-1) / (2 * 0.025**2)).astype(np.float32)
    mask = np.ones((b, arms), bool) if supervised is None else np.asarray(supervised, bool).reshape(b, arms)
    target = np.repeat(h[:, None], arms, axis=1) * mask[..., None]
    t = torch.as_tensor
    return {
        "obs": {"point_cloud": t(cloud), "dp3_point_cloud": t(dp3),
                "agent_pos": t(rng.normal(size=(b, config.state_dim)).astype(np.float32))},
        "action": t(rng.normal(size=(b, config.horizon, config.action_dim)).astype(np.float32)),
        "attn_target": t(target.astype(np.float32)),
        "attn_mask": t(mask),
    }


def identity_stats(config: PolicyConfig) -> dict:
    """Normaliser statistics that map [-1, 1] to itself in every field."""
    dims = {"agent_pos": config.state_dim, "action": config.action_dim, "point_xyz": 3, "force": 1, "dp3_xyz": 3}
    return {k: {"min": -np.ones(d, np.float32), "max": np.ones(d, np.float32)} for k, d in dims.items()}


def write_training_set(path: str | Path, config: PolicyConfig, episode_lengths=(30, 25), seed: int = 0) -> Path:
    """A synthetic training-set zarr (docs/INTERFACES.md layout) whose action follows the state."""
    rng = np.random.default_rng(seed)
    arms, m = config.arms, config.n_camera
    T = int(sum(episode_lengths))
    cloud = six_channel_cloud(rng, T, m, config.n_tactile_per_arm * arms)
    n_a1 = config.a1_points_single if arms == 1 else config.a1_points_bimanual
    dp3 = rng.uniform(-0.3, 0.3, (T, n_a1, 3)).astype(np.float32)
    phase = np.concatenate([np.linspace(0, 1, n) for n in episode_lengths])
    state = (np.sin(phase[:, None] * np.arange(1, config.state_dim + 1)[None]) * 0.5).astype(np.float32)
    action = np.roll(state, -1, axis=0)
    h = np.exp(-np.sum((cloud[:, :m, :3] - cloud[:, :1, :3]) ** 2, axis=-1) / (2 * 0.025**2))
    tmask = np.zeros((T, arms), bool)
    tmask[::3] = True
    cmask = np.zeros((T, arms), bool)
    cmask[1::4] = True
    arrays = {
        "data/point_cloud": cloud,
        "data/dp3_point_cloud": dp3,
        "data/state": state,
        "data/action": action,
        "data/tacit_target": (np.repeat(h[:, None], arms, 1) * tmask[..., None]).astype(np.float32),
        "data/tacit_mask": tmask,
        "data/contact_target": (np.repeat(h[:, None], arms, 1) * cmask[..., None] * 0.5).astype(np.float32),
        "data/contact_mask": cmask,
        "meta/episode_ends": np.cumsum(episode_lengths).astype(np.int64),
    }
    root = zarr.open_group(str(path), mode="w")
    for key, arr in arrays.items():
        z = root.create_array(key, shape=arr.shape, dtype=arr.dtype)
        z[...] = arr
    root.attrs.update({"n_camera": m, "arms": arms, "task": "synthetic", "fps": 20.0})
    return Path(path)


def with_policy(cfg: PolicyConfig, **changes) -> PolicyConfig:
    return dataclasses.replace(cfg, **changes)
