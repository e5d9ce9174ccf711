"""What is bit-reproducible on one machine (docs/reproducibility.md "Determinism"): same seed, same thread count,
same bytes, for training and for the simulated-episode-to-labels chain."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from policies import train
from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.expert import generate_demo

from .policy_factories import tiny_policy_config, tiny_train_config, write_training_set


@pytest.mark.slow
def test_training_twice_with_one_thread_writes_identical_checkpoint_bytes(tmp_path):
    ts = write_training_set(tmp_path / "train.zarr", tiny_policy_config("tacit"), episode_lengths=(30, 25))
    cfg = tiny_train_config(steps=30, checkpoint_every=30, observe_every=10)
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # the thread count is part of the result: reductions split by thread
    try:
        runs = [train("tacit", ts, tmp_path / name, config=cfg, seed=1) for name in ("a", "b")]
        other = train("tacit", ts, tmp_path / "c", config=cfg, seed=2)
    finally:
        torch.set_num_threads(before)
    blobs = [open(r.checkpoint_path, "rb").read() for r in runs + [other]]
    assert blobs[0] == blobs[1]
    assert blobs[0] != blobs[2]  # the seed matters, so the equality above is not vacuous


@pytest.mark.slow
def test_a_fixed_seed_simulated_episode_and_its_labels_repeat_bit_for_bit():
    sim = SimConfig()
    sim.camera.width, sim.camera.height = 106, 60
    eps = [generate_demo("ball", 0, 3, sim) for _ in range(2)]
    for key in ("depth", "rgb", "tactile_depth", "tactile_force", "state", "action", "fingertip_poses"):
        a, b = getattr(eps[0], key), getattr(eps[1], key)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), key
    labels = [episode_labels(ep, ObservationConfig()) for ep in eps]
    for key in ("point_cloud", "dp3_points", "counts", "tacit_mask", "tacit_target", "contact_target"):
        assert np.asarray(getattr(labels[0], key)).tobytes() == np.asarray(getattr(labels[1], key)).tobytes(), key
    assert labels[0].tacit_mask.any()  # the episode has supervised frames, so the targets compared are not all zero
