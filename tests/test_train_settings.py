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
