"""Every knob of the five policies (§III-B, §IV-C) and of their training loop, in one place.

``PolicyConfig`` holds the architecture (backbone, attention head, diffusion schedule);
``TrainConfig`` holds the optimiser, budget, EMA and checkpointing, and nests the
``PolicyConfig`` of its profile. Two profiles exist: ``paper`` (DP3's UNet widths and the
paper's 3000 x 500 budget) and ``cpu`` (a narrower UNet and a budget of minutes on a laptop).
Values marked "paper" are the paper's (docs/method.md); the others are DP3's defaults or ours.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from tacit_pipeline.episodes.format import SENSED, TAXEL_GRID
from tacit_pipeline.labels.clouds import CloudConfig

POLICY_NAMES = ("a1_dp3", "a2_vt_fusion", "a2_5_attention_unsupervised", "tacit", "tacit_contact")
# Diagnostic variants, not among the paper's five: never part of Table II-VI.
DIAGNOSTIC_NAMES = ("tacit_oracle",)
ALL_POLICY_NAMES = POLICY_NAMES + DIAGNOSTIC_NAMES
PROFILES = ("paper", "cpu")
OPTIMIZERS = ("adam", "adamw")
LR_SCHEDULES = ("constant", "cosine")
ACTION_FRAMES = ("absolute", "relative")  # PolicyConfig.action_frame

# What distinguishes the five policies (paper §IV-C, Table I).
VARIANTS: dict[str, dict] = {
    "a1_dp3": dict(cloud_key="dp3_point_cloud", point_channels=3, use_attention=False, lambda_att=0.0,
                   target_source="none"),
    "a2_vt_fusion": dict(cloud_key="point_cloud", point_channels=6, use_attention=False, lambda_att=0.0,
                         target_source="none"),
    "a2_5_attention_unsupervised": dict(cloud_key="point_cloud", point_channels=6, use_attention=True,
                                        lambda_att=0.0, target_source="tacit"),
    "tacit": dict(cloud_key="point_cloud", point_channels=6, use_attention=True, lambda_att=0.05,
                  target_source="tacit"),
    "tacit_contact": dict(cloud_key="point_cloud", point_channels=6, use_attention=True, lambda_att=0.05,
                          target_source="contact"),
    # TACIT's upper bound: TACIT with the XYZ of the attention-pooled point p_bar replaced by
    # the simulator's true object position (training and evaluation). Simulation only.
    "tacit_oracle": dict(cloud_key="point_cloud", point_channels=6, use_attention=True, lambda_att=0.05,
                         target_source="tacit", oracle_object=True),
}


@dataclass
class PolicyConfig:
    """Architecture of one policy. Resolve a named variant with ``policy_config``."""

    name: str = "tacit"
    arms: int = 1
    # --- inputs (paper §IV-C, docs/method.md) ---
    joints_per_arm: int = 23  # paper: 7 arm joints + 16 LEAP hand joints
    n_camera: int = CloudConfig.n_camera  # paper: camera points of A2 / TACIT (shared by both hands): 600
    n_tactile_per_arm: int = len(SENSED) * TAXEL_GRID[0] * TAXEL_GRID[1]  # paper: 3 sensed tips x 300 taxels: 900
    a1_points_single: int = CloudConfig.n_dp3  # paper: A1 camera points, one arm: 1500
    a1_points_bimanual: int = 2400  # paper: A1 camera points, handover
    cloud_key: str = "point_cloud"  # which observation cloud feeds the encoder
    point_channels: int = 6  # x, y, z, force, visual_mask, tactile_mask
    visual_mask_channel: int = 4
    force_channel: int = 3
    # --- DP3 PointNet encoder ---
    pointnet_hidden: tuple[int, ...] = (64, 128, 256)  # DP3
    encoder_dim: int = 64  # paper / DP3 encoder_output_dim
    # --- attention head (paper §III-B) ---
    use_attention: bool = True
    attn_hidden: tuple[int, ...] = (64, 64)  # paper: phi 6 -> 64 -> 64 -> 1
    attn_temperature: float = 1.0  # paper: tau = 1
    attn_summary_dim: int = 8  # [p_bar (6), rho, H]
    attn_feature_dim: int = 16  # paper: g: 8 -> 16
    lambda_att: float = 0.05  # paper
    target_source: str = "tacit"  # "tacit" (pre-contact), "contact" (TACIT-contact), "none"
    oracle_object: bool = False  # diagnostic: p_bar's XYZ := true object position (obs key "object_position")
    # --- action parameterisation (ours where the paper is silent; DP3 predicts absolute joint targets) ---
    # "absolute": the chunk is the 23-D joint targets themselves (DP3). "relative": the chunk is predicted as
    # offsets a_{t+k} - s_t from the observed joint state (same 23 joints, same order) and s_t is added back
    # at inference, so holding still is 0 and the normaliser spans the per-chunk motion instead of the
    # joints' whole range. The executed actions are absolute joint targets either way.
    action_frame: str = "absolute"
    # --- horizon (paper §IV-C) ---
    n_obs_steps: int = 1
    horizon: int = 20
    n_action_steps: int = 10
    # --- conditional UNet (DP3 / diffusion_policy ConditionalUnet1D) ---
    down_dims: tuple[int, ...] = (512, 1024, 2048)  # DP3 default
    diffusion_step_embed_dim: int = 128  # DP3 default
    kernel_size: int = 5  # DP3 default
    n_groups: int = 8  # DP3 default
    # --- DDIM (paper: 100 training, 10 inference steps; the rest DP3's scheduler config) ---
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    trace_inference: bool = True  # ours: DDIM sampling through a frozen TorchScript trace of the UNet (CPU latency)
    beta_start: float = 0.0001
    beta_end: float = 0.02
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    set_alpha_to_one: bool = True
    steps_offset: int = 0
    prediction_type: str = "sample"
    # --- normaliser ---
    norm_eps: float = 1e-4  # ranges below this are treated as constant
    # --- speed of a step (ours) ---
    pointnet_pool: str = "amax"  # "max": DP3's torch.max pooling, same forward, cheaper backward (pointnet.py)

    @property
    def state_dim(self) -> int:
        return self.joints_per_arm * self.arms

    @property
    def action_dim(self) -> int:
        return self.joints_per_arm * self.arms

    @property
    def n_points(self) -> int:
        """Points of the encoder's cloud (camera + tactile, or A1's camera-only cloud)."""
        if self.cloud_key == "dp3_point_cloud":
            return self.a1_points_single if self.arms == 1 else self.a1_points_bimanual
        return self.n_camera + self.n_tactile_per_arm * self.arms

    @property
    def obs_feature_dim(self) -> int:
        """z_obs: PointNet encoding + proprioception (87-D for one arm)."""
        return self.encoder_dim + self.state_dim

    @property
    def cond_dim(self) -> int:
        """z = [z_obs, c_1..c_arms] (103-D for one arm with attention), per observation step."""
        extra = self.attn_feature_dim * self.arms if self.use_attention else 0
        return (self.obs_feature_dim + extra) * self.n_obs_steps

    def validate(self) -> "PolicyConfig":
        if self.name not in VARIANTS:
            raise ValueError(f"policy config: name {self.name!r}: expected one of {ALL_POLICY_NAMES}")
        if self.oracle_object and not self.use_attention:
            raise ValueError(f"policy config {self.name}: oracle_object: expected use_attention (it replaces p_bar)")
        if self.arms not in (1, 2):
            raise ValueError(f"policy config {self.name}: arms {self.arms}: expected 1 or 2")
        if self.cloud_key not in ("point_cloud", "dp3_point_cloud"):
            raise ValueError(f"policy config {self.name}: cloud_key {self.cloud_key!r}: expected point_cloud or "
                             "dp3_point_cloud")
        if self.target_source not in ("tacit", "contact", "none"):
            raise ValueError(f"policy config {self.name}: target_source {self.target_source!r}: expected tacit, "
                             "contact or none")
        if self.action_frame not in ACTION_FRAMES:
            raise ValueError(f"policy config {self.name}: action_frame {self.action_frame!r}: expected one of "
                             f"{ACTION_FRAMES}")
        if self.use_attention and self.point_channels != 6:
            raise ValueError(f"policy config {self.name}: point_channels {self.point_channels}: attention needs 6")
        factor = 2 ** (len(self.down_dims) - 1)
        if self.horizon % factor:
            raise ValueError(f"policy config {self.name}: horizon {self.horizon}: expected a multiple of {factor}")
        if self.n_action_steps > self.horizon:
            raise ValueError(f"policy config {self.name}: n_action_steps {self.n_action_steps}: expected <= horizon")
        return self


@dataclass
class TrainConfig:
    """Training loop knobs; ``policy`` is the architecture of the same profile."""

    profile: str = "cpu"
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    batch_size: int = 16  # paper
    optimizer: str = "adam"  # paper: Adam; "adamw" is DP3's / diffusion_policy's choice
    lr: float = 1e-4  # paper (Adam)
    betas: tuple[float, float] = (0.9, 0.999)  # torch Adam defaults (the paper names Adam only)
    eps: float = 1e-8  # torch default (and DP3's)
    weight_decay: float = 0.0
    lr_schedule: str = "constant"  # paper names none; DP3: "cosine" with warm-up
    lr_warmup_steps: int = 0  # linear warm-up from 0 (DP3: 500)
    lr_schedule_steps: int = 0  # cosine horizon in steps; 0: the profile's epochs x batches_per_epoch.
    #   Never derived from max_steps here; ``with_budget`` applies the one rule that settings use (a budget
    #   past a fixed horizon is refused, one past the profile's stretches it).
    epochs: int = 3000  # paper
    batches_per_epoch: int = 500  # paper
    use_ema: bool = True  # DP3 / diffusion_policy EMAModel
    ema_power: float = 0.75
    ema_inv_gamma: float = 1.0
    ema_min: float = 0.0
    ema_max: float = 0.9999
    checkpoint_every: int = 5000  # steps; a killed run loses at most this many
    observe_every: int = 100  # steps per loss-history record / log call
    max_steps: int | None = None  # overrides epochs x batches_per_epoch when set
    # --- training-only augmentation of the proprioceptive input (off in both profiles) ---
    state_noise_std: float = 0.0  # std of Gaussian noise added to agent_pos, in normalised units ([-1, 1] range)
    state_dropout: float = 0.0  # probability that a sample's whole agent_pos is replaced by zeros (normalised)
    # --- validation split and diagnostics during training ---
    val_episodes: int = 0  # whole demonstrations held out of training (0: train on all)
    val_every: int = 0  # steps between validation records (0: only at the end when val_episodes > 0)
    val_windows: int = 64  # windows per split evaluated open loop (fixed, evenly spaced)
    snapshot_steps: tuple[int, ...] = ()  # keep a loadable checkpoint copy at each of these steps
    tensorboard: bool = True  # TensorBoard event files of every loss-history record in <out_dir>/tensorboard/
    # --- speed of a step (ours, opt-in: changes the numerics) ---
    autocast_bf16: bool = False  # forward + loss under torch.autocast(bfloat16) (AMX-BF16 CPUs, CUDA)

    @property
    def total_steps(self) -> int:
        return self.max_steps if self.max_steps is not None else self.epochs * self.batches_per_epoch

    @property
    def schedule_steps(self) -> int:
        """Horizon of the LR schedule: ``lr_schedule_steps``, else the profile's nominal budget."""
        return self.lr_schedule_steps or self.epochs * self.batches_per_epoch

    def validate(self) -> "TrainConfig":
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"train config: optimizer {self.optimizer!r}: expected one of {OPTIMIZERS}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"train config: lr_schedule {self.lr_schedule!r}: expected one of {LR_SCHEDULES}")
        if not 0.0 <= self.state_dropout < 1.0 or self.state_noise_std < 0:
            raise ValueError(f"train config: state_dropout {self.state_dropout} / state_noise_std "
                             f"{self.state_noise_std}: expected dropout in [0, 1) and noise >= 0")
        if self.val_episodes < 0 or self.val_every < 0 or self.val_windows < 1:
            raise ValueError("train config: val_episodes / val_every: expected >= 0, val_windows >= 1")
        if any(s < 1 for s in self.snapshot_steps):
            raise ValueError(f"train config: snapshot_steps {self.snapshot_steps}: expected steps >= 1")
        if self.lr_schedule != "constant" and self.total_steps > self.schedule_steps:
            raise ValueError(f"train config: budget {self.total_steps} steps: expected <= the {self.lr_schedule} "
                             f"schedule's horizon {self.schedule_steps} (past it the learning rate is 0; set "
                             f"lr_schedule_steps, TACIT_LR_SCHEDULE_STEPS)")
        return self


def with_budget(cfg: TrainConfig, budget: int | None, horizon: int = 0) -> TrainConfig:
    """The run's step budget and LR-schedule horizon, one rule for every run (ours; the paper trains
    3,000 epochs on a constant rate).

    ``horizon`` > 0 fixes the schedule's horizon: a budget past it is refused in one line
    (``TrainConfig.validate``) rather than trained at learning rate 0. ``horizon`` 0: the profile's
    horizon, stretched to the budget when the budget is larger, so that a longer run decays over
    its whole length; a budget within the profile's horizon keeps it (the ``cpu`` profile trains
    2,000 steps of a 4,000-step cosine). ``budget`` None: the profile's own budget.
    """
    if horizon < 0 or (budget is not None and budget < 1):
        raise ValueError(f"train config: budget {budget} / lr_schedule_steps {horizon}: expected steps >= 1 / >= 0")
    changes: dict = {}
    if budget is not None:
        changes["max_steps"] = int(budget)
    steps = int(budget) if budget is not None else cfg.total_steps
    if horizon > 0:
        changes["lr_schedule_steps"] = int(horizon)
    elif cfg.lr_schedule != "constant" and steps > cfg.schedule_steps:
        changes["lr_schedule_steps"] = steps
    return dataclasses.replace(cfg, **changes).validate()


def _paper() -> TrainConfig:
    return TrainConfig(profile="paper", policy=PolicyConfig(down_dims=(512, 1024, 2048), diffusion_step_embed_dim=128))


def _cpu() -> TrainConfig:
    # The action frame is the paper's (DP3's absolute joint targets, ``PolicyConfig.action_frame``'s default):
    # state-relative actions removed the failure the method exists to fix (A1 and A2 not reaching the object)
    # and stay a setting (``TACIT_ACTION_FRAME=relative``), reported as that recipe's (docs/results.md). The
    # budget and the schedule's horizon were chosen from the ball learning curves (docs/results.md "Learning
    # curves"): ``epochs x batches_per_epoch`` = 2,000 steps on a 4,000-step schedule, `make run`'s budget.
    return TrainConfig(
        profile="cpu",
        policy=PolicyConfig(down_dims=(64, 128, 256), diffusion_step_embed_dim=64),
        epochs=8,
        batches_per_epoch=250,  # 2,000 steps x batch 16
        lr_schedule_steps=4000,  # the learning-curve run's horizon (its largest budget)
        lr=1e-4 * 3,  # ours: the short budget needs a larger step than the paper's 1e-4
        # where the paper is silent, DP3's training recipe (diffusion_policy's AdamW, cosine with warm-up)
        optimizer="adamw",
        betas=(0.95, 0.999),
        weight_decay=1e-6,
        lr_schedule="cosine",
        lr_warmup_steps=500,
        checkpoint_every=250,
        observe_every=50,
    )


# The step budget the study trains every policy for, per profile and action frame (ours: the paper's 3,000
# epochs do not fit this CPU), each chosen from a ball learning curve of A1, A2 and TACIT by a rule written before
# that curve ran (docs/results.md "The budget question"). Relative actions: 8,000 (the rule met at 4,000 and 8,000,
# and 8,000 placed 6 more trials than 4,000, past the margin of 5). `make run` keeps the profile's 2,000 steps to
# stay within its time; a (profile, frame) without an entry trains the profile's own budget.
STUDY_BUDGET_STEPS: dict[tuple[str, str], int] = {("cpu", "relative"): 8000}


def study_budget(profile: str, action_frame: str = "") -> int | None:
    """The study's budget of ``profile`` under ``action_frame`` ("": the profile's own frame), or None."""
    frame = action_frame or profile_config(profile).policy.action_frame
    return STUDY_BUDGET_STEPS.get((profile, frame))


# The training-step option of the study (policies.step_options) where ``train_step_option`` is left at
# ``auto``: the baseline, the step its first cells (Table VI seed 1, Table IV's first) were trained with, so
# that a table compares policies trained alike; another option starts a study of its own (its own run profile
# and stored settings).
STUDY_STEP_OPTION: str = "baseline"


def profile_config(profile: str) -> TrainConfig:
    """The ``TrainConfig`` (with its ``PolicyConfig``) of a named profile."""
    if profile == "paper":
        return _paper()
    if profile == "cpu":
        return _cpu()
    raise ValueError(f"profile {profile!r}: expected one of {PROFILES}")


def policy_config(name: str, profile: str | PolicyConfig = "cpu", arms: int = 1) -> PolicyConfig:
    """Resolve policy ``name`` over a profile's architecture (a profile name or a ``PolicyConfig``)."""
    if name not in VARIANTS:
        raise ValueError(f"policy {name!r}: expected one of {ALL_POLICY_NAMES}")
    base = profile_config(profile).policy if isinstance(profile, str) else profile
    variant = {"oracle_object": False, **VARIANTS[name]}
    return dataclasses.replace(base, name=name, arms=int(arms), **variant).validate()


def to_dict(cfg) -> dict:
    """Plain-dict form of a config (tuples kept), for checkpoints."""
    return dataclasses.asdict(cfg)


def policy_config_from_dict(d: dict) -> PolicyConfig:
    d = dict(d)
    for k in ("pointnet_hidden", "attn_hidden", "down_dims"):
        d[k] = tuple(d[k])
    return PolicyConfig(**d).validate()
