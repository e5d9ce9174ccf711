"""The five policies of the TACIT paper (§III-B, §IV-C) and their training loop.

``make_policy(name, profile="cpu", arms=1)`` builds A1 DP3 (``a1_dp3``), A2 3D visuotactile
fusion (``a2_vt_fusion``), A2.5 (``a2_5_attention_unsupervised``), TACIT (``tacit``) and
TACIT-contact (``tacit_contact``); ``train`` fits one on a training-set zarr and
``load_policy`` restores it from its checkpoint.
"""
from .config import POLICY_NAMES, PROFILES, PolicyConfig, TrainConfig, policy_config, profile_config
from .plots import plot_loss_curve
from .policy import VisuotactileDiffusionPolicy, make_policy
from .train import TrainResult, load_policy, train

__all__ = [
    "POLICY_NAMES", "PROFILES", "PolicyConfig", "TrainConfig", "policy_config", "profile_config",
    "VisuotactileDiffusionPolicy", "make_policy", "TrainResult", "load_policy", "plot_loss_curve", "train",
]
