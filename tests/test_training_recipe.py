"""Training recipe and diagnostics: LR schedule, state augmentation, validation split,
snapshots, oracle conditioning, start-pose variation, learning-curve rows and table."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
import zarr

from policies import load_policy, train
from policies.checkpoint import snapshot_paths
from policies.config import profile_config
from policies.dataset import load_training_set
from policies.learning_curve import curve_row, history_at
from policies.policy import VisuotactileDiffusionPolicy
from policies.schedule import lr_factor
from policies.train import augment_state
from policies.validation import split_episodes
from tacit_pipeline.evaluation.report.learning_curves import table_learning_curves

from .policy_factories import identity_stats, make_batch, tiny_policy_config, tiny_train_config, write_training_set

# --------------------------------------------------------------------------- LR schedule


def test_lr_factor_warmup_then_cosine_to_zero():
    assert lr_factor(0, "cosine", 10, 110) == 0.0
    assert lr_factor(5, "cosine", 10, 110) == pytest.approx(0.5)
    assert lr_factor(10, "cosine", 10, 110) == pytest.approx(1.0)
    assert lr_factor(60, "cosine", 10, 110) == pytest.approx(0.5)  # half way through the decay
    assert lr_factor(110, "cosine", 10, 110) == pytest.approx(0.0, abs=1e-12)
    assert lr_factor(500, "cosine", 10, 110) == pytest.approx(0.0, abs=1e-12)  # clamped past the horizon
    assert lr_factor(3, "constant", 0, 110) == 1.0
    assert lr_factor(3, "constant", 6, 110) == pytest.approx(0.5)


def test_profiles_paper_keeps_adam_cpu_uses_dp3_recipe():
    paper, cpu = profile_config("paper"), profile_config("cpu")
    assert (paper.optimizer, paper.lr, paper.batch_size, paper.lr_schedule) == ("adam", 1e-4, 16, "constant")
    assert paper.total_steps == 3000 * 500
    assert (cpu.optimizer, cpu.lr_schedule, cpu.lr_warmup_steps, cpu.betas) == ("adamw", "cosine", 500, (0.95, 0.999))


# --------------------------------------------------------------------------- augmentation


def test_augment_state_identity_noise_scale_and_dropout():
    stats = {"min": np.array([-2.0, 0.0], np.float32), "max": np.array([2.0, 10.0], np.float32)}
    x = torch.tensor([[1.0, 3.0]] * 4000)
    g = torch.Generator().manual_seed(0)
    assert torch.equal(augment_state(x, stats, 0.0, 0.0, g), x)
    noisy = augment_state(x, stats, 0.1, 0.0, torch.Generator().manual_seed(0))
    # std 0.1 in [-1, 1] units = 0.1 x half-range (2 and 5) in raw units
    assert (noisy - x).std(0).numpy() == pytest.approx([0.2, 0.5], rel=0.08)
    dropped = augment_state(x, stats, 0.0, 0.5, torch.Generator().manual_seed(0))
    mid = torch.tensor([0.0, 5.0])
    is_mid = (dropped == mid).all(1)
    assert 0.4 < is_mid.float().mean() < 0.6
    assert torch.equal(dropped[~is_mid], x[~is_mid])


# --------------------------------------------------------------------------- validation split / snapshots


@pytest.fixture
def training_set(tmp_path):
    return write_training_set(tmp_path / "train.zarr", tiny_policy_config("tacit"), episode_lengths=(30, 25, 28))


def test_split_holds_out_the_last_whole_episodes(training_set):
    data = load_training_set(training_set, tiny_policy_config("tacit"))
    tr, va = split_episodes(data, 1)
    assert list(tr.episode_ends) == [30, 55] and list(va.episode_ends) == [28]
    assert np.array_equal(va.state, data.state[55:]) and np.array_equal(tr.action, data.action[:55])
    assert split_episodes(data, 0)[1] is None
    with pytest.raises(ValueError, match="val_episodes"):
        split_episodes(data, 3)


@pytest.mark.slow
def test_validation_records_and_snapshots_load(tmp_path, training_set):
    cfg = dataclasses.replace(tiny_train_config(steps=6, checkpoint_every=3, observe_every=2), val_episodes=1,
                              val_every=2, val_windows=8, snapshot_steps=(2, 6), optimizer="adamw",
                              lr_schedule="cosine", lr_warmup_steps=2, lr_schedule_steps=6)
    res = train("tacit", training_set, tmp_path / "run", config=cfg, seed=1)
    recs = {r["step"]: r for r in res.loss_history}
    for step in (2, 4, 6):
        for key in ("val_diffusion", "val_first_action_err", "val_chunk_err", "train_first_action_err"):
            assert np.isfinite(recs[step][key]), (step, key)
    # the record's lr is the one the record's last step used (step index 5 of a 2 + 4 step schedule)
    assert recs[6]["lr"] == pytest.approx(cfg.lr * lr_factor(5, "cosine", 2, 6))
    assert recs[2]["lr"] == pytest.approx(cfg.lr * 0.5)  # step index 1 of a 2-step warm-up
    assert sorted(res.snapshots) == [2, 6] and snapshot_paths(tmp_path / "run") == res.snapshots
    final = load_policy(res.checkpoint_path)
    last = load_policy(res.snapshots[6])
    first = load_policy(res.snapshots[2])
    assert all(torch.equal(a, b) for a, b in zip(final.state_dict().values(), last.state_dict().values()))
    assert not all(torch.equal(a, b) for a, b in zip(first.state_dict().values(), last.state_dict().values()))


@pytest.mark.slow
def test_validation_split_changes_the_training_data(tmp_path, training_set):
    base = tiny_train_config(steps=3, checkpoint_every=3, observe_every=3)
    a = train("a2_vt_fusion", training_set, tmp_path / "a", config=base, seed=1)
    b = train("a2_vt_fusion", training_set, tmp_path / "b", config=dataclasses.replace(base, val_episodes=1), seed=1)
    wa, wb = load_policy(a.checkpoint_path).state_dict(), load_policy(b.checkpoint_path).state_dict()
    assert not all(torch.equal(wa[k], wb[k]) for k in wa)


# --------------------------------------------------------------------------- oracle conditioning


def test_oracle_policy_conditions_on_the_object_position():
    p = VisuotactileDiffusionPolicy(tiny_policy_config("tacit_oracle"))
    p.set_normalizer(identity_stats(p.config))
    batch = make_batch(p.config, 3)
    with pytest.raises(ValueError, match="object_position"):
        p.encode(batch["obs"])
    obs = dict(batch["obs"], object_position=torch.zeros(3, 3))
    cond0, heads0 = p.encode(obs)
    cond1, heads1 = p.encode(dict(obs, object_position=torch.full((3, 3), 0.5)))
    # the head's scores are untouched; only the pooled XYZ (and so c) follows the given position
    assert torch.equal(heads0[0]["logits"], heads1[0]["logits"])
    assert torch.allclose(heads1[0]["p_bar"][:, :3], torch.full((3, 3), 0.5))
    assert not torch.allclose(cond0, cond1)
    tacit = VisuotactileDiffusionPolicy(tiny_policy_config("tacit"))
    assert tacit.config.cond_dim == p.config.cond_dim


def test_oracle_reads_truth_from_the_training_set(tmp_path):
    cfg = tiny_policy_config("tacit_oracle")
    path = write_training_set(tmp_path / "t.zarr", cfg, episode_lengths=(30, 25))
    with pytest.raises(ValueError, match="object_position"):
        load_training_set(path, cfg)
    root = zarr.open_group(str(path), mode="a")
    truth = np.tile(np.array([0.5, 0.1, 0.035], np.float32), (55, 1))
    root.create_array("data/object_position", shape=truth.shape, dtype=truth.dtype)[...] = truth
    data = load_training_set(path, cfg)
    assert np.array_equal(data.object_position, truth)
    res = train("tacit_oracle", path, tmp_path / "run", config=tiny_train_config(steps=2), seed=1)
    assert res.steps == 2


# --------------------------------------------------------------------------- start pose


def test_start_pose_jitter_is_seeded_bounded_and_off_by_default():
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.env import start_pose
    from tacit_pipeline.sim.robot import home_q

    cfg = SimConfig()
    lo, hi = np.full(23, -10.0), np.full(23, 10.0)
    home = home_q(cfg.robot)
    assert np.array_equal(start_pose(cfg, np.random.default_rng(0), lo, hi), home)
    jit = dataclasses.replace(cfg, start_arm_jitter=0.08)
    a = start_pose(jit, np.random.default_rng([3, 4]), lo, hi)
    b = start_pose(jit, np.random.default_rng([3, 4]), lo, hi)
    c = start_pose(jit, np.random.default_rng([5, 4]), lo, hi)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(np.abs(a[:7] - home[:7]) <= 0.08) and np.array_equal(a[7:], home[7:])


# --------------------------------------------------------------------------- curve rows and table


def test_curve_row_and_table_from_known_trials():
    summary = pd.DataFrame({"reach": [True, False, True, True], "success": [False, False, True, False],
                            "min_tip_distance": [0.05, 0.2, 0.03, 0.07]})
    slopes = pd.DataFrame({"axis": ["x", "y"], "beta": [0.9, 0.1], "ci_low": [0.5, -0.4], "ci_high": [1.2, 0.6]})
    history = [{"step": 50, "loss": 0.3}, {"step": 100, "loss": 0.2, "val_diffusion": 0.25}]
    assert history_at(history, 99) == {"step": 50, "loss": 0.3} and history_at(history, 10) == {}
    row = curve_row("tacit", 100, summary, slopes, history_at(history, 100))
    assert (row["trials"], row["reach"], row["success"]) == (4, 3, 1)
    assert row["min_tip_distance_mm"] == pytest.approx(60.0)
    assert (row["slope_x"], row["slope_y_lo"], row["val_diffusion"]) == (0.9, -0.4, 0.25)
    table = table_learning_curves(pd.DataFrame([row, dict(row, steps=50, policy="a1_dp3")]))
    assert list(table["Policy"]) == ["A1 DP3", "TACIT"]
    assert list(table["Reach"]) == ["3/4", "3/4"] and table["β x"].iloc[1] == "0.90 [0.50, 1.20]"
    assert table_learning_curves(None).empty


def test_curve_row_counts_each_stage_and_the_table_shows_them():
    # ball stages of four trials: two touched, one of them lifted; the fourth trial's log carries no stages
    summary = pd.DataFrame({"reach": [True] * 4, "success": [False] * 4, "min_tip_distance": [0.01] * 4,
                            "stage_touched": [True, True, False, None], "stage_lifted": [False, True, False, None]})
    row = curve_row("tacit", 2000, summary, pd.DataFrame(columns=["axis"]), {})
    assert (row["stage_touched"], row["stage_lifted"]) == (2, 1)
    table = table_learning_curves(pd.DataFrame([row]))
    assert list(table.columns[:6]) == ["Policy", "Steps", "Reach", "Success", "Touched", "Lifted"]
    assert (table["Touched"].iloc[0], table["Lifted"].iloc[0]) == ("2/4", "1/4")
    # a curve without stage columns (an older run) keeps the table it had
    assert "Touched" not in table_learning_curves(pd.DataFrame([dict(row, stage_touched=None)]).drop(
        columns=["stage_touched", "stage_lifted"])).columns


def test_curve_refuses_budgets_past_the_schedule(tmp_path):
    from policies.learning_curve import learning_curve

    cfg = dataclasses.replace(tiny_train_config(), lr_schedule="cosine", lr_schedule_steps=4)
    with pytest.raises(ValueError, match="schedule's horizon 4"):
        learning_curve("tacit", tmp_path / "unused.zarr", tmp_path / "out", "ball", (2, 8), cfg, 1, None)


def test_cpu_profile_trains_the_chosen_snapshot_of_the_curve_run():
    cpu = profile_config("cpu")
    # `make run`'s budget (docs/results.md): 2,000 steps of the 4,000-step schedule, in the paper's action frame
    # (DP3's absolute joint targets) like the paper profile; state-relative actions are a setting
    assert (cpu.total_steps, cpu.schedule_steps, cpu.policy.action_frame) == (2000, 4000, "absolute")
    assert profile_config("paper").policy.action_frame == "absolute"
