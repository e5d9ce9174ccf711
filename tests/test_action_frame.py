"""State-relative action chunks (PolicyConfig.action_frame): hand-built answers and a tiny training run."""
import dataclasses

import numpy as np
import pytest
import torch

from policies.config import PolicyConfig
from policies.dataset import BatchSampler, load_training_set, relative_chunks, window_indices
from policies.policy import VisuotactileDiffusionPolicy
from policies.train import load_policy, train
from policies.validation import open_loop_errors
from tests.policy_factories import identity_stats, make_batch, tiny_policy_config, tiny_train_config, write_training_set


def test_relative_chunks_subtract_the_observed_state():
    state = np.arange(12, dtype=np.float32).reshape(6, 2)  # s_t = (2t, 2t + 1)
    action = state + 100.0
    windows = np.array([[0, 1, 2], [2, 3, 4]])
    rel = relative_chunks(action, state, windows, obs_index=0)
    # a_{t+k} - s_t = (s_{t+k} + 100) - s_t = 2k + 100 for both joints
    expected = np.array([[[100, 100], [102, 102], [104, 104]]] * 2, np.float32)
    assert rel.shape == (2, 3, 2) and np.array_equal(rel, expected)
    assert np.array_equal(relative_chunks(action, state, windows, obs_index=1)[0, 0], [98.0, 98.0])


def test_relative_normaliser_spans_the_chunk_motion(tmp_path):
    cfg = dataclasses.replace(tiny_policy_config("a2_vt_fusion"), action_frame="relative")
    data = load_training_set(write_training_set(tmp_path / "t.zarr", cfg), cfg)
    win = window_indices(data.episode_ends, cfg.horizon, cfg.n_obs_steps - 1, cfg.n_action_steps - 1)
    rel = relative_chunks(data.action, data.state, win, cfg.n_obs_steps - 1).reshape(-1, cfg.action_dim)
    stats = data.fit_normalizer(win, cfg.n_obs_steps - 1)
    assert np.allclose(stats["action"]["min"], rel.min(0)) and np.allclose(stats["action"]["max"], rel.max(0))
    absolute = data.fit_normalizer()
    assert np.allclose(absolute["action"]["min"], data.action.min(0))
    assert np.allclose(stats["agent_pos"]["min"], absolute["agent_pos"]["min"])  # state stats unchanged


@pytest.mark.parametrize("frame", ["absolute", "relative"])
def test_loss_target_is_in_the_policy_frame(frame):
    cfg = dataclasses.replace(tiny_policy_config("a2_vt_fusion"), action_frame=frame)
    policy = VisuotactileDiffusionPolicy(cfg).eval()
    policy.set_normalizer(identity_stats(cfg))
    batch = make_batch(cfg, b=3)
    state = torch.as_tensor(batch["obs"]["agent_pos"], dtype=torch.float32)
    action = torch.as_tensor(batch["action"], dtype=torch.float32)
    framed = policy._to_frame(action, batch["obs"])
    shift = state[:, None, :] if frame == "relative" else 0.0
    assert torch.allclose(framed, action - shift)
    assert torch.allclose(policy._from_frame(framed, batch["obs"]), action, atol=1e-6)


def test_relative_prediction_is_the_absolute_one_plus_the_state():
    """Same weights, statistics, observation and noise: the relative policy's chunk is the absolute
    policy's sampled chunk plus s_t, so only the parameterisation differs."""
    base = tiny_policy_config("tacit")
    absolute = VisuotactileDiffusionPolicy(base).eval()
    relative = VisuotactileDiffusionPolicy(dataclasses.replace(base, action_frame="relative")).eval()
    relative.load_state_dict(absolute.state_dict())
    for p in (absolute, relative):
        p.set_normalizer(identity_stats(base))
    obs = make_batch(base, b=2)["obs"]
    pa = absolute.predict_action(obs, generator=torch.Generator().manual_seed(3))["action"]
    pr = relative.predict_action(obs, generator=torch.Generator().manual_seed(3))["action"]
    state = torch.as_tensor(obs["agent_pos"], dtype=torch.float32)[:, None, :]
    assert torch.allclose(pr, pa + state, atol=1e-5)
    assert not torch.allclose(pr, pa)


def test_bad_action_frame_is_refused():
    with pytest.raises(ValueError, match="action_frame"):
        dataclasses.replace(PolicyConfig(), action_frame="delta").validate()


@pytest.mark.slow
def test_relative_policy_trains_saves_and_loads(tmp_path):
    path = write_training_set(tmp_path / "t.zarr", tiny_policy_config("tacit"))
    tc = tiny_train_config(steps=4)
    tc = dataclasses.replace(tc, policy=dataclasses.replace(tc.policy, action_frame="relative"))
    res = train("tacit", path, tmp_path / "run", config=tc, seed=1)
    policy = load_policy(res.checkpoint_path)
    assert policy.config.action_frame == "relative"
    data = load_training_set(path, policy.config)
    errs = open_loop_errors(policy, BatchSampler(data, policy.config, 4, 0), 8, 0, torch.device("cpu"))
    assert all(np.isfinite(v) for v in errs.values())
