"""A synthetic training batch with the paper's cloud sizes, for timing a training step without data
(``make bench``, and the run-time choice of a step option, ``policies.step_options``)."""
from __future__ import annotations

import numpy as np
import torch

from tacit_pipeline.labels.targets import LabelConfig, gaussian_target

from .config import policy_config
from .normalizer import fit_stats


def synthetic_batch(name: str, profile: str, batch_size: int, seed: int = 0, arms: int = 1) -> dict:
    """A batch with the paper's cloud sizes (camera first, then each hand's tactile points), Gaussian targets
    per hand and the policy config's A1 cloud (1,500 points for one arm, 2,400 for two)."""
    cfg = policy_config(name, profile, arms)
    rng = np.random.default_rng(seed)
    m, n_tac = cfg.n_camera, cfg.n_tactile_per_arm * arms
    n_dp3 = policy_config("a1_dp3", profile, arms).n_points
    cloud = np.zeros((batch_size, m + n_tac, 6), np.float32)
    cloud[:, :m, :3] = rng.uniform(-0.3, 0.3, (batch_size, m, 3)) + [0.5, 0.0, 0.1]
    cloud[:, :m, 4] = 1.0
    cloud[:, m:, :3] = rng.uniform(-0.05, 0.05, (batch_size, n_tac, 3)) + [0.4, 0.1, 0.2]
    cloud[:, m:, 3] = rng.uniform(0, 2, (batch_size, n_tac))
    cloud[:, m:, 5] = 1.0
    centres = cloud[:, None, :arms, :3].transpose(0, 2, 1, 3)  # (B, arms, 1, 3): one camera point per hand
    target = gaussian_target(cloud[:, None, :m, :3], centres, LabelConfig().sigma)
    return {
        "obs": {"point_cloud": torch.as_tensor(cloud),
                "dp3_point_cloud": torch.as_tensor(rng.uniform(-0.3, 0.3, (batch_size, n_dp3, 3)).astype(np.float32)),
                "agent_pos": torch.as_tensor(rng.normal(size=(batch_size, cfg.state_dim)).astype(np.float32))},
        "action": torch.as_tensor(rng.normal(size=(batch_size, cfg.horizon, cfg.action_dim)).astype(np.float32)),
        "attn_target": torch.as_tensor(target.astype(np.float32)),
        "attn_mask": torch.as_tensor(rng.random((batch_size, arms)) < 0.4),
    }


def batch_stats(batch: dict) -> dict:
    """The normaliser statistics of ``batch`` (``fit_stats`` of its state, actions and clouds)."""
    pc = batch["obs"]["point_cloud"].numpy()
    return fit_stats({"agent_pos": batch["obs"]["agent_pos"].numpy(), "action": batch["action"].numpy(),
                      "point_xyz": pc[..., :3], "force": pc[..., 3:4],
                      "dp3_xyz": batch["obs"]["dp3_point_cloud"].numpy()})
