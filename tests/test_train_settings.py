"""The policy and learning-curve assets build their training config in one place, from the settings."""
import pytest

from assets.resources import TacitSettings
from assets.training import train_config
from policies.config import profile_config


def test_train_config_applies_every_setting():
    s = TacitSettings(root="/nonexistent", train_state_noise_std=0.1, train_state_dropout=0.2, train_max_steps=700,
                      train_checkpoint_every=70, val_every=300)
    cfg = train_config(s, val_episodes=2)
    assert (cfg.state_noise_std, cfg.state_dropout) == (0.1, 0.2)
    assert (cfg.max_steps, cfg.checkpoint_every) == (700, 70)
    assert (cfg.val_episodes, cfg.val_every) == (2, 300)
    # everything else is the profile's
    base = profile_config(s.profile)
    assert (cfg.lr, cfg.optimizer, cfg.lr_schedule_steps, cfg.batch_size) == (
        base.lr, base.optimizer, base.lr_schedule_steps, base.batch_size)


def test_train_config_defaults_leave_the_profile_alone():
    s = TacitSettings(root="/nonexistent")
    assert train_config(s, val_episodes=0) == profile_config(s.profile)


def test_train_config_refuses_a_bad_augmentation():
    with pytest.raises(ValueError, match="state_dropout"):
        train_config(TacitSettings(root="/nonexistent", train_state_dropout=1.5), val_episodes=0)


def test_a_budget_past_the_profile_horizon_stretches_the_schedule():
    # one rule for the policy and curve assets (policies.config.with_budget): never trained at learning rate 0
    base = profile_config("cpu")
    assert (base.total_steps, base.schedule_steps) == (2000, 4000)
    s = TacitSettings(root="/nonexistent", train_max_steps=8000)
    cfg = train_config(s, val_episodes=0)
    assert (cfg.total_steps, cfg.schedule_steps) == (8000, 8000)
    # a learning curve's largest budget is the run's budget
    curve = train_config(TacitSettings(root="/nonexistent"), val_episodes=0, budget=8000)
    assert (curve.total_steps, curve.schedule_steps) == (8000, 8000)
    # within the profile's horizon the profile's schedule is kept (the cpu profile's 2,000 of a 4,000-step cosine)
    assert train_config(TacitSettings(root="/nonexistent"), val_episodes=0, budget=4000).schedule_steps == 4000


def test_a_budget_past_a_fixed_horizon_is_refused_in_one_line():
    s = TacitSettings(root="/nonexistent", train_max_steps=8000, train_lr_schedule_steps=4000)
    with pytest.raises(ValueError, match=r"budget 8000 steps: expected <= the cosine schedule's horizon 4000") as e:
        train_config(s, val_episodes=0)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="horizon 4000"):
        train_config(TacitSettings(root="/nonexistent", train_lr_schedule_steps=4000), val_episodes=0, budget=8000)
    # a fixed horizon at or past the budget is used as given
    cfg = train_config(TacitSettings(root="/nonexistent", train_lr_schedule_steps=6000), val_episodes=0, budget=5000)
    assert (cfg.total_steps, cfg.schedule_steps) == (5000, 6000)


def test_runs_at_another_budget_keep_their_own_checkpoints_and_logs():
    from assets.evaluation import rollout_path
    from assets.training import checkpoint_dir

    base = TacitSettings(root="/data", profile="cpu", train_max_steps=0, train_lr_schedule_steps=0)
    study = TacitSettings(root="/data", profile="cpu", train_max_steps=8000, train_lr_schedule_steps=0)
    fixed = TacitSettings(root="/data", profile="cpu", train_max_steps=6000, train_lr_schedule_steps=8000)
    assert [s.run_profile for s in (base, study, fixed)] == ["cpu", "cpu-8000steps", "cpu-6000steps-lr8000"]
    assert str(checkpoint_dir(base, "ball", "tacit", 1)) == "/data/ball/policies/cpu/tacit/seed1"
    assert str(checkpoint_dir(study, "ball", "tacit", 1)) == "/data/ball/policies/cpu-8000steps/tacit/seed1"
    assert str(rollout_path(study, "ball", "primary", "tacit", 1)) == \
        "/data/ball/rollouts/cpu-8000steps/primary/tacit_seed1.parquet"
