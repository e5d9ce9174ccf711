"""The five policies against the definitions of paper §III-A/§III-B/§IV-C (hand-built inputs)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from policies import POLICY_NAMES, make_policy, policy_config, profile_config
from policies.attention import (
    AttentionHead,
    attention_bce,
    attention_weights,
    masked_logits,
    peak_relevance,
    pooled_feature,
    scaled_entropy,
)
from policies.dataset import BatchSampler, load_training_set, window_indices
from policies.normalizer import Normalizer, fit_stats, range_scale_offset
from policies.policy import VisuotactileDiffusionPolicy

from .policy_factories import identity_stats, make_batch, tiny_policy_config, write_training_set


def tiny(name: str, arms: int = 1, stats=None) -> VisuotactileDiffusionPolicy:
    torch.manual_seed(0)
    p = VisuotactileDiffusionPolicy(tiny_policy_config(name, arms))
    p.set_normalizer(stats if stats is not None else identity_stats(p.config))
    return p


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------- sizes
@pytest.mark.parametrize("name,arms,z_obs,z", [
    ("a1_dp3", 1, 87, 87), ("a2_vt_fusion", 1, 87, 87), ("tacit", 1, 87, 103),
    ("a2_5_attention_unsupervised", 1, 87, 103), ("tacit_contact", 1, 87, 103),
    ("a1_dp3", 2, 110, 110), ("a2_vt_fusion", 2, 110, 110), ("tacit", 2, 110, 142),
])
def test_feature_sizes(name, arms, z_obs, z):
    p = tiny(name, arms)
    assert p.config.obs_feature_dim == z_obs
    cond, heads = p.encode(make_batch(p.config, 3)["obs"])
    assert cond.shape == (3, z)
    assert len(heads) == (arms if p.config.use_attention else 0)


def test_paper_point_budgets():
    assert policy_config("a1_dp3", "cpu", 1).n_points == 1500
    assert policy_config("a1_dp3", "cpu", 2).n_points == 2400
    assert policy_config("tacit", "cpu", 1).n_points == 600 + 900
    assert policy_config("a2_vt_fusion", "cpu", 2).n_points == 600 + 1800
    assert policy_config("tacit", "cpu", 2).action_dim == 46


def test_profiles_hold_paper_values():
    paper = profile_config("paper")
    assert paper.policy.down_dims == (512, 1024, 2048)
    assert (paper.batch_size, paper.lr, paper.total_steps) == (16, 1e-4, 3000 * 500)
    assert (paper.policy.num_train_timesteps, paper.policy.num_inference_steps) == (100, 10)
    assert (paper.policy.horizon, paper.policy.n_action_steps, paper.policy.n_obs_steps) == (20, 10, 1)
    assert paper.policy.beta_schedule == "squaredcos_cap_v2" and paper.policy.prediction_type == "sample"
    assert profile_config("cpu").policy.down_dims == (64, 128, 256)
    with pytest.raises(ValueError, match="profile"):
        profile_config("gpu-farm")


def test_attention_mlp_has_4673_parameters():
    for arms in (1, 2):
        p = make_policy("tacit", "cpu", arms)
        assert [sum(x.numel() for x in h.phi.parameters()) for h in p.heads] == [4673] * arms
        assert all(sum(x.numel() for x in h.g.parameters()) == 8 * 16 + 16 for h in p.heads)
    assert 6 * 64 + 64 + 64 * 64 + 64 + 64 + 1 == 4673
    assert len(make_policy("a2_vt_fusion", "cpu").heads) == 0


# ---------------------------------------------------------------- attention equations
def test_masked_logits_give_tactile_points_exactly_zero_weight():
    torch.manual_seed(1)
    head = AttentionHead()
    pts = torch.randn(2, 10, 6)
    visual = torch.zeros(2, 10, dtype=torch.bool)
    visual[:, :4] = True
    visual[1, 2] = False  # a camera slot without a camera point is masked too
    out = head(pts, visual, n_camera=6)
    w = out["weights"]
    assert torch.all(w[~visual] == 0.0)
    assert torch.all(w[visual] > 0)
    assert torch.allclose(w.sum(-1), torch.ones(2))
    assert torch.all(torch.isinf(out["logits"][~visual]))
    # tactile points cannot move the pooled feature
    pts2 = pts.clone()
    pts2[:, 4:] += 100.0
    assert torch.allclose(head(pts2, visual, 6)["p_bar"], out["p_bar"])


def test_entropy_is_scaled_by_the_whole_cloud():
    # 4 camera points with equal logits among N = 10 points: H = log 4 / log 10
    logits = masked_logits(torch.zeros(1, 10), torch.arange(10)[None] < 4)
    vis = torch.arange(10)[None] < 4
    assert scaled_entropy(logits, 1.0, vis, 10).item() == pytest.approx(math.log(4) / math.log(10), rel=1e-6)
    # weights (1/2, 1/4, 1/4): -sum w log w = 1.5 log 2; N = 7 (3 camera + 4 tactile)
    raw = torch.tensor([[math.log(2.0), 0.0, 0.0, 5.0, 5.0, 5.0, 5.0]])
    vis = torch.tensor([[True, True, True, False, False, False, False]])
    lg = masked_logits(raw, vis)
    assert torch.allclose(attention_weights(lg, 1.0)[0, :3], torch.tensor([0.5, 0.25, 0.25]))
    assert scaled_entropy(lg, 1.0, vis, 7).item() == pytest.approx(1.5 * math.log(2) / math.log(7), rel=1e-6)


def test_pooling_peak_and_temperature():
    raw = torch.tensor([[0.0, math.log(3.0), 9.0]])
    vis = torch.tensor([[True, True, False]])
    lg = masked_logits(raw, vis)
    w = attention_weights(lg, 1.0)
    assert torch.allclose(w, torch.tensor([[0.25, 0.75, 0.0]]))
    pts = torch.tensor([[[1.0, 0, 0, 0, 1, 0], [0, 1.0, 0, 0, 1, 0], [0, 0, 1.0, 5, 0, 1]]])
    assert torch.allclose(pooled_feature(w, pts), torch.tensor([[0.25, 0.75, 0, 0, 1, 0]]))
    assert peak_relevance(lg).item() == pytest.approx(0.75)  # sigmoid(log 3), the tactile 9.0 ignored
    assert torch.allclose(attention_weights(lg, 2.0)[0, :2], torch.softmax(torch.tensor([0.0, math.log(3.0) / 2]), 0))


def test_bce_hand_value_and_masking():
    logits = torch.tensor([[[0.0, 2.0]], [[1.0, -1.0]]])  # (B=2, H=1, M=2)
    target = torch.tensor([[[0.5, 1.0]], [[0.3, 0.9]]])
    frames = torch.tensor([[True], [False]])
    points = torch.ones(2, 1, 2, dtype=torch.bool)
    s = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    expected = (-(0.5 * math.log(0.5) + 0.5 * math.log(0.5)) - math.log(s(2.0))) / 2
    assert attention_bce(logits, target, frames, points).item() == pytest.approx(expected, rel=1e-5)
    assert attention_bce(logits, target, torch.zeros(2, 1, dtype=torch.bool), points).item() == 0.0


# ---------------------------------------------------------------- losses
def test_bce_only_on_supervised_frames():
    p = tiny("tacit")
    sup = np.array([True, False, True, False])
    batch = make_batch(p.config, 4, supervised=sup)
    base = p.compute_loss(batch, generator=gen())
    changed = dict(batch, attn_target=batch["attn_target"].clone())
    changed["attn_target"][~torch.as_tensor(sup)] = 0.9  # targets of unsupervised frames
    same = p.compute_loss(changed, generator=gen())
    assert same["attention"].item() == base["attention"].item()
    assert same["loss"].item() == base["loss"].item()
    changed["attn_target"][0] = 0.9  # a supervised frame's target does matter
    assert p.compute_loss(changed, generator=gen())["attention"].item() != base["attention"].item()


def test_validity_masks_only_the_attention_loss():
    p = tiny("tacit")
    batch = make_batch(p.config, 4)
    none = dict(batch, attn_mask=torch.zeros_like(batch["attn_mask"]))
    a, b = p.compute_loss(batch, generator=gen()), p.compute_loss(none, generator=gen())
    assert a["diffusion"].item() == b["diffusion"].item()
    assert b["attention"].item() == 0.0 and a["attention"].item() > 0
    assert b["loss"].item() == b["diffusion"].item()


def test_lambda_zero_leaves_the_diffusion_loss():
    a25, tacit = tiny("a2_5_attention_unsupervised"), tiny("tacit")
    assert a25.config.lambda_att == 0.0 and tacit.config.lambda_att == 0.05
    batch = make_batch(a25.config, 4)
    out = a25.compute_loss(batch, generator=gen())
    assert out["loss"].item() == out["diffusion"].item()
    assert out["attention"].item() > 0  # still reported, never trained
    t = tacit.compute_loss(batch, generator=gen())
    assert t["loss"].item() == pytest.approx(t["diffusion"].item() + 0.05 * t["attention"].item(), rel=1e-6)
    # A2.5's head is trained through the action objective only: the BCE target has no gradient path
    a25.zero_grad()
    out["loss"].backward()
    assert all(p.grad is not None for p in a25.heads[0].phi.parameters())


def test_bimanual_heads_are_supervised_by_their_own_hand():
    p = tiny("tacit", arms=2)
    sup = np.array([[True, False], [False, True], [True, True]])
    batch = make_batch(p.config, 3, supervised=sup)
    base = p.compute_loss(batch, generator=gen())["attention"].item()
    changed = dict(batch, attn_target=batch["attn_target"].clone())
    changed["attn_target"][0, 1] = 0.7  # hand 1 of frame 0 is unsupervised
    changed["attn_target"][1, 0] = 0.7  # hand 0 of frame 1 is unsupervised
    assert p.compute_loss(changed, generator=gen())["attention"].item() == base
    changed["attn_target"][0, 0] = 0.7
    assert p.compute_loss(changed, generator=gen())["attention"].item() != base
    # each head has its own weights and scores the shared camera cloud
    assert not torch.equal(p.heads[0].phi[0].weight, p.heads[1].phi[0].weight)


# ---------------------------------------------------------------- normaliser
def test_normalizer_round_trip_and_masks():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, (50, 4)).astype(np.float32)
    x[:, 3] = 7.0  # a constant dimension
    stats = fit_stats({"agent_pos": x})
    assert np.allclose(stats["agent_pos"]["min"], x.min(0)) and np.allclose(stats["agent_pos"]["max"], x.max(0))
    n = Normalizer({"agent_pos": 4})
    n.set_stats(stats)
    y = n.normalize("agent_pos", torch.as_tensor(x))
    assert torch.allclose(y[:, :3].amin(0), -torch.ones(3), atol=1e-6)
    assert torch.allclose(y[:, :3].amax(0), torch.ones(3), atol=1e-6)
    assert torch.all(y[:, 3] == 0.0)
    assert torch.allclose(n.unnormalize("agent_pos", y), torch.as_tensor(x), atol=1e-5)
    for k in ("min", "max"):
        assert np.array_equal(n.get_stats()["agent_pos"][k], stats["agent_pos"][k])
    scale, offset = range_scale_offset(np.array([2.0]), np.array([6.0]), 1e-4)
    assert scale[0] == pytest.approx(0.5) and offset[0] == pytest.approx(-2.0)


def test_cloud_normalisation_leaves_masks_unchanged():
    p = tiny("tacit")
    stats = identity_stats(p.config)
    stats["point_xyz"] = {"min": np.zeros(3, np.float32), "max": np.full(3, 2.0, np.float32)}
    stats["force"] = {"min": np.zeros(1, np.float32), "max": np.full(1, 4.0, np.float32)}
    p.set_normalizer(stats)
    cloud = torch.tensor([[[1.0, 2.0, 0.0, 4.0, 0.0, 1.0], [0.0, 0.0, 2.0, 0.0, 1.0, 0.0]]])
    out = p.normalizer.normalize_cloud(cloud, "point_xyz")
    assert torch.allclose(out, torch.tensor([[[0.0, 1.0, -1.0, 1.0, 0.0, 1.0], [-1.0, -1.0, 1.0, -1.0, 1.0, 0.0]]]))
    with pytest.raises(ValueError, match="force"):
        p.set_normalizer({k: v for k, v in stats.items() if k != "force"})


# ---------------------------------------------------------------- inference
@pytest.mark.parametrize("name,arms", [("a1_dp3", 1), ("a2_vt_fusion", 1), ("tacit", 1), ("tacit", 2)])
def test_predict_action_shapes_and_units(name, arms):
    cfg = tiny_policy_config(name, arms)
    stats = identity_stats(cfg)
    stats["action"] = {"min": np.full(cfg.action_dim, 10.0, np.float32), "max": np.full(cfg.action_dim, 20.0,
                                                                                        np.float32)}
    p = tiny(name, arms, stats).eval()
    obs = make_batch(cfg, 2)["obs"]
    out = p.predict_action(obs, generator=gen(3))
    assert out["action"].shape == (2, 20, 23 * arms)
    # DDIM clips the sampled x0 to [-1, 1]: actions come back inside the data range, in its units
    assert torch.all(out["action"] >= 10.0 - 1e-4) and torch.all(out["action"] <= 20.0 + 1e-4)
    assert out["action"].mean().item() > 12.0
    again = p.predict_action(obs, generator=gen(3))
    assert torch.equal(again["action"], out["action"])
    if not cfg.use_attention:
        assert set(out) == {"action"}
        return
    m = cfg.n_camera
    xyz = obs["point_cloud"][:, :m, :3]
    assert out["attention_weights"].shape == (2, arms, m)
    assert torch.allclose(out["attention_weights"].sum(-1), torch.ones(2, arms))
    assert torch.allclose(out["attention_centroid"], torch.einsum("bam,bmc->bac", out["attention_weights"], xyz),
                          atol=1e-6)
    lo, hi = xyz.amin(1), xyz.amax(1)
    assert torch.all(out["attention_centroid"] >= lo[:, None] - 1e-6)
    assert torch.all(out["attention_centroid"] <= hi[:, None] + 1e-6)
    top = out["attention_weights"].argmax(-1)
    for b in range(2):
        for a in range(arms):
            assert torch.equal(out["attention_peak"][b, a], xyz[b, top[b, a]])


@pytest.mark.parametrize("arms", [1, 2])
def test_attention_weights_accessor_matches_predict_action(arms):
    """The encoder-only accessor gives predict_action's weights (softmax over camera points, per hand)."""
    p = tiny("tacit", arms).eval()
    obs = make_batch(p.config, 3, seed=5)["obs"]
    w = p.attention_weights(obs)
    assert w.shape == (3, arms, p.config.n_camera)
    assert torch.equal(w, p.predict_action(obs, generator=gen(0))["attention_weights"])
    assert torch.allclose(w.sum(-1), torch.ones(3, arms))
    single = {"point_cloud": obs["point_cloud"][0].numpy(), "agent_pos": obs["agent_pos"][0].numpy()}
    assert torch.equal(p.attention_weights(single), w[:1])
    with pytest.raises(ValueError, match="attention head"):
        tiny("a2_vt_fusion").attention_weights(obs)


def test_bad_inputs_raise_value_error():
    with pytest.raises(ValueError, match="policy"):
        make_policy("a3_magic")
    p = tiny("tacit")
    obs = make_batch(p.config, 2)["obs"]
    with pytest.raises(ValueError, match="point_cloud"):
        p.predict_action(dict(obs, point_cloud=obs["point_cloud"][:, :5]))
    with pytest.raises(ValueError, match="agent_pos"):
        p.predict_action(dict(obs, agent_pos=obs["agent_pos"][:, :5]))


def test_all_names_build():
    assert set(POLICY_NAMES) == {"a1_dp3", "a2_vt_fusion", "a2_5_attention_unsupervised", "tacit", "tacit_contact"}
    for name in POLICY_NAMES:
        assert tiny(name).name == name


# ---------------------------------------------------------------- dataset / sampler
def test_window_indices_pad_by_repetition():
    w = window_indices(np.array([5, 8]), horizon=4, pad_before=0, pad_after=2)
    assert w.tolist() == [[0, 1, 2, 3], [1, 2, 3, 4], [2, 3, 4, 4], [3, 4, 4, 4], [5, 6, 7, 7], [6, 7, 7, 7]]
    assert window_indices(np.array([3]), 4, 1, 0).tolist() == [[0, 0, 1, 2]]
    assert window_indices(np.array([2]), 4, 0, 1).shape == (0, 4)


def test_dataset_picks_targets_by_policy(tmp_path):
    cfg = tiny_policy_config("tacit")
    path = write_training_set(tmp_path / "ts.zarr", cfg, episode_lengths=(30, 25))
    tacit = load_training_set(path, cfg)
    contact = load_training_set(path, tiny_policy_config("tacit_contact"))
    a1 = load_training_set(path, tiny_policy_config("a1_dp3"))
    a2 = load_training_set(path, tiny_policy_config("a2_vt_fusion"))
    assert np.array_equal(tacit.attn_mask[:, 0], np.arange(55) % 3 == 0)
    assert np.array_equal(contact.attn_mask[:, 0], np.arange(55) % 4 == 1)
    assert a1.cloud.shape == (55, 30, 3) and a1.attn_target is None
    assert a2.cloud.shape == (55, 36, 6) and a2.attn_target is None
    with pytest.raises(ValueError, match="arms"):
        load_training_set(path, tiny_policy_config("tacit", arms=2))


def test_batch_sampler_is_a_seeded_function_of_the_step(tmp_path):
    cfg = tiny_policy_config("tacit")
    data = load_training_set(write_training_set(tmp_path / "ts.zarr", cfg, episode_lengths=(30, 25)), cfg)
    s1, s2 = BatchSampler(data, cfg, 4, seed=1), BatchSampler(data, cfg, 4, seed=1)
    n = len(s1)
    assert n == (30 - 20 + 9 + 1) + (25 - 20 + 9 + 1)
    ids = np.concatenate([s1.window_ids(k) for k in range(n // 4)])
    assert len(set(ids.tolist())) == len(ids)  # one epoch draws each window at most once
    assert np.array_equal(s1.window_ids(7), s2.window_ids(7))
    assert not np.array_equal(BatchSampler(data, cfg, 4, seed=2).window_ids(0), s1.window_ids(0))
    batch = s1.batch(0)
    win = s1.windows[s1.window_ids(0)]
    assert torch.equal(batch["action"], torch.as_tensor(data.action[win]))
    assert torch.equal(batch["obs"]["agent_pos"], torch.as_tensor(data.state[win[:, 0]]))
    assert torch.equal(batch["attn_mask"], torch.as_tensor(data.attn_mask[win[:, 0]]))
    assert batch["attn_target"].shape == (4, 1, cfg.n_camera)


def test_one_unbatched_observation_is_a_batch_of_one():
    p = tiny("tacit").eval()
    obs = make_batch(p.config, 1)["obs"]
    single = {"point_cloud": obs["point_cloud"][0].numpy(), "agent_pos": obs["agent_pos"][0].numpy()}
    a = p.predict_action(single, generator=gen(1))
    b = p.predict_action(obs, generator=gen(1))
    assert a["action"].shape == (1, 20, 23) and torch.equal(a["action"], b["action"])
    assert torch.equal(a["attention_peak"], b["attention_peak"])


def test_traced_inference_matches_eager_sampling():
    """The frozen TorchScript UNet used for DDIM sampling gives the eager module's actions."""
    import dataclasses

    import torch

    from policies.policy import VisuotactileDiffusionPolicy

    from .policy_factories import identity_stats, make_batch, tiny_policy_config

    cfg = tiny_policy_config("tacit")
    eager = VisuotactileDiffusionPolicy(dataclasses.replace(cfg, trace_inference=False))
    eager.set_normalizer(identity_stats(cfg))
    traced = VisuotactileDiffusionPolicy(cfg)
    traced.load_state_dict(eager.state_dict())
    traced.eval(), eager.eval()
    obs = {k: v[:1] for k, v in make_batch(cfg, b=2)["obs"].items()}
    outs = []
    for p in (eager, traced):
        g = torch.Generator().manual_seed(3)
        outs.append(p.predict_action(obs, generator=g)["action"])
    assert len(traced.__dict__["_traced"]) == 1 and not eager.__dict__.get("_traced")
    torch.testing.assert_close(outs[0], outs[1], rtol=1e-5, atol=1e-6)
    traced.train()
    assert not traced.__dict__["_traced"]  # training clears the frozen copy
