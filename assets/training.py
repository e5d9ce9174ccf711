"""Training assets (§IV-C): one per task, partitioned by policy x training seed."""
import dataclasses
from pathlib import Path

import dagster as dg
import pandas as pd

from policies.config import POLICY_NAMES, TrainConfig, profile_config, with_budget
from policies.plots import plot_loss_curve
from policies.step_options import BASELINE, apply_step_option
from policies.train import train

from .compute import GPU_POOL, GPU_STEP_TAGS
from .labels import training_set_path
from .plots import png_markdown
from .resources import TacitSettings

SEEDS = ("1", "2", "3")
POLICY_PARTITIONS = dg.MultiPartitionsDefinition({
    "policy": dg.StaticPartitionsDefinition(list(POLICY_NAMES)),
    "seed": dg.StaticPartitionsDefinition(list(SEEDS)),
})


def partition_policy_seed(context) -> tuple[str, int]:
    keys = context.partition_key.keys_by_dimension
    return keys["policy"], int(keys["seed"])


def train_config(settings: TacitSettings, val_episodes: int, budget: int | None = None) -> TrainConfig:
    """The profile's training config with this run's settings applied: the one place where the policy
    and learning-curve assets build it, so that both train every policy alike. ``val_episodes``
    whole demonstrations are held out for validation figures (0: none). ``budget``: the run's step
    budget (the learning curve's largest); None: ``train_max_steps``, else the profile's. Budget and
    schedule horizon follow ``policies.config.with_budget`` (a budget past a fixed
    ``train_lr_schedule_steps`` is refused in one line)."""
    cfg = profile_config(settings.profile)
    changes: dict = {"state_noise_std": settings.train_state_noise_std, "state_dropout": settings.train_state_dropout}
    if settings.train_checkpoint_every > 0:
        changes["checkpoint_every"] = settings.train_checkpoint_every
    if settings.action_frame:
        changes["policy"] = dataclasses.replace(cfg.policy, action_frame=settings.action_frame).validate()
    if val_episodes > 0:  # validation figures beside the training loss
        changes.update(val_episodes=val_episodes, val_every=settings.val_every)
    if budget is None and settings.train_max_steps > 0:
        budget = settings.train_max_steps
    cfg = dataclasses.replace(cfg, **changes)
    option = settings.step_option()
    if option != BASELINE:  # a speed option of the step (policies.step_options); it is part of the identity
        cfg = apply_step_option(cfg, option)
    return with_budget(cfg, budget, settings.train_lr_schedule_steps)


def checkpoint_dir(settings: TacitSettings, task: str, policy: str, seed: int) -> Path:
    return settings.layout().checkpoint_dir(task, settings.run_profile, policy, seed)


def policy_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "policy"], deps=[dg.AssetKey([task, "training_set"])], group_name=task,
              partitions_def=POLICY_PARTITIONS, kinds={"pytorch"}, pool=GPU_POOL, op_tags=GPU_STEP_TAGS,
              description="A trained policy checkpoint (A1 DP3, A2 fusion, A2.5, TACIT, TACIT-contact) per training "
                          "seed; resumes from its last checkpoint when re-run.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        name, seed = partition_policy_seed(context)
        out = checkpoint_dir(settings, task, name, seed)
        every = max(1, settings.observe_every)

        def log(rec: dict) -> None:
            losses = {k: round(float(v), 5) for k, v in rec.items()
                      if k in ("loss", "diffusion", "attention", "val_diffusion", "val_first_action_err")}
            context.log.info(f"{task}/{name}/seed{seed}: step {rec['step']}/{rec['total_steps']} {losses} "
                             f"{rec['samples_per_second']:.0f} samples/s")
            context.log_event(dg.AssetObservation(asset_key=context.asset_key, partition=context.partition_key,
                                                  metadata={"step": int(rec["step"]), **losses}))

        cfg = train_config(settings, settings.train_val_episodes)
        result = train(name, training_set_path(settings, task), out, profile=settings.profile, seed=seed,
                       log=log, observe_every=every, device="auto", config=cfg, restart=settings.train_restart)
        hist = pd.DataFrame(result.loss_history)
        curves = {}
        if result.tensorboard_dir is not None:  # TensorBoard event files of the same records (TrainConfig.tensorboard)
            curves = {"tensorboard": dg.MetadataValue.path(result.tensorboard_dir),
                      "tensorboard_command": dg.MetadataValue.md(
                          f"`tensorboard --logdir {Path(result.tensorboard_dir).resolve()}`")}
        return dg.MaterializeResult(metadata={
            "policy": name, "seed": seed, "profile": result.profile, "steps": result.steps,
            "resumed_from_step": result.resumed_from_step,
            "samples_per_second": float(result.samples_per_second), "wall_time_s": float(result.wall_time_s),
            "device": result.device,
            "parameters": dg.MetadataValue.md(pd.Series(result.parameter_counts,
                                                        name="parameters").to_frame().to_markdown()),
            "final_losses": dg.MetadataValue.md(hist.tail(1).to_markdown(index=False)) if len(hist) else "none",
            "loss_curve": png_markdown(plot_loss_curve(result.loss_history, f"{task} {name} seed {seed}"),
                                       "loss curve"),
            "checkpoint": dg.MetadataValue.path(result.checkpoint_path),
            **curves,
        })

    return _asset

