"""Training loop of the five policies (paper §IV-C): Adam (or DP3's AdamW + cosine schedule), EMA,
atomic resumable checkpoints, an optional validation split of whole demonstrations and snapshots
at chosen step budgets (learning curves); ``load_policy`` restores a trained policy.

``train`` is deterministic on CPU: the weights come from ``torch.manual_seed(seed)``, the
minibatch of step k is a pure function of (seed, k) and so are its diffusion noise and
timesteps (a generator seeded per step). The checkpoint (``<out_dir>/checkpoint.pt``,
``checkpoint.CHECKPOINT_NAME``) holds model, EMA, optimiser, normaliser statistics, every RNG
state, the step and the loss history; it is written aside and moved into place with
``os.replace`` every ``checkpoint_every`` steps and at the end. A killed run resumes from it and
finishes with the same weights as an uninterrupted one; which checkpoint is resumed and which is
refused (one line naming the setting) is ``checkpoint.resume_refusal``'s rule, and ``restart=True``
(settings.train_restart) trains from step 0.

The pieces live beside it: ``schedule`` (learning rate, EMA), ``validation`` (the held-out split
and its open-loop figures), ``tensorboard_log`` (curves, ``TrainConfig.tensorboard``) and
``plots`` (the loss-curve figure).
"""
from __future__ import annotations

import copy
import dataclasses
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import zarr

from .checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    checkpoint_identity,
    read_resumable,
    rng_states,
    save_checkpoint_atomic,
    set_rng_states,
    snapshot_path,
    snapshot_paths,
)
from .config import TrainConfig, policy_config, policy_config_from_dict, profile_config, to_dict
from .dataset import BatchSampler, load_training_set
from .policy import VisuotactileDiffusionPolicy
from .schedule import ema_decay, ema_update, lr_factor
from .tensorboard_log import tensorboard_path, tensorboard_tags, tensorboard_writer
from .validation import open_loop_errors, split_episodes


@dataclass
class TrainResult:
    checkpoint_path: str
    policy_name: str
    profile: str
    seed: int
    steps: int
    loss_history: list[dict] = field(default_factory=list)
    samples_per_second: float = 0.0
    wall_time_s: float = 0.0
    parameter_counts: dict = field(default_factory=dict)
    resumed_from_step: int = 0
    device: str = "cpu"
    snapshots: dict = field(default_factory=dict)  # step -> checkpoint path of each kept snapshot
    tensorboard_dir: str | None = None  # TensorBoard event files of the run (None: TrainConfig.tensorboard off)


def augment_state(agent_pos: torch.Tensor, stats: dict, noise_std: float, dropout: float,
                  generator: torch.Generator) -> torch.Tensor:
    """Training-only proprioception augmentation: Gaussian noise of ``noise_std`` in the
    normaliser's [-1, 1] units, and with probability ``dropout`` a sample's whole state replaced by
    the mid-range value (0 after normalisation). Identity when both are 0."""
    if noise_std <= 0 and dropout <= 0:
        return agent_pos
    lo = torch.as_tensor(stats["min"], dtype=agent_pos.dtype, device=agent_pos.device)
    hi = torch.as_tensor(stats["max"], dtype=agent_pos.dtype, device=agent_pos.device)
    half, mid = (hi - lo) / 2, (hi + lo) / 2
    out = agent_pos
    if noise_std > 0:
        noise = torch.randn(agent_pos.shape, generator=generator, device=agent_pos.device, dtype=agent_pos.dtype)
        out = out + noise * noise_std * half
    if dropout > 0:
        drop = torch.rand((agent_pos.shape[0], 1), generator=generator, device=agent_pos.device) < dropout
        out = torch.where(drop, mid.expand_as(out), out)
    return out


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def step_generator(seed: int, step: int, device: torch.device) -> torch.Generator:
    """The generator of one step's diffusion noise and timesteps (a function of seed and step)."""
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), int(step)]).generate_state(1, dtype=np.uint64)[0] >> 1))
    return g


def train(policy_name: str, training_set_path: str | os.PathLike, out_dir: str | os.PathLike, profile: str = "cpu",
          seed: int = 1, arms: int | None = None, log: Callable[[dict], None] | None = None,
          observe_every: int | None = None, device: str = "auto", config: TrainConfig | None = None,
          restart: bool = False) -> TrainResult:
    """Train ``policy_name`` on a training-set zarr; resume from ``<out_dir>/checkpoint.pt`` (``CHECKPOINT_NAME``).

    A checkpoint of another setting raises ``CheckpointMismatch`` (one line naming it) unless
    ``restart`` (then training starts at step 0 and replaces the checkpoint); a checkpoint of
    a smaller step budget is extended.

    ``config`` overrides the profile's ``TrainConfig`` (its ``policy`` gives the architecture);
    ``observe_every`` overrides its loss-history / log period. ``log`` receives one dict per
    record: step, total_steps, loss, diffusion, attention (when present), samples_per_second.
    """
    cfg = (copy.deepcopy(config) if config is not None else profile_config(profile)).validate()
    if observe_every is not None:
        if observe_every < 1:
            raise ValueError(f"train {policy_name}: observe_every {observe_every}: expected >= 1")
        cfg = dataclasses.replace(cfg, observe_every=int(observe_every))
    if cfg.checkpoint_every < 1:
        raise ValueError(f"train {policy_name}: setting 'checkpoint_every' {cfg.checkpoint_every}: expected >= 1 steps")
    if arms is None:
        try:
            arms = int(zarr.open_group(str(training_set_path), mode="r").attrs.get("arms", 1))
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"training set {Path(training_set_path).name}: expected a zarr group "
                             f"({type(exc).__name__})") from None
    pcfg = policy_config(policy_name, cfg.policy, arms)
    dev = resolve_device(device)
    previous = torch.are_deterministic_algorithms_enabled()
    if dev.type == "cpu":
        torch.use_deterministic_algorithms(True)
    try:
        return _train(policy_name, training_set_path, out_dir, cfg, pcfg, seed, log, dev, restart)
    finally:
        torch.use_deterministic_algorithms(previous)


def _train(policy_name: str, training_set_path, out_dir, cfg: TrainConfig, pcfg, seed: int,
           log: Callable[[dict], None] | None, dev: torch.device, restart: bool = False) -> TrainResult:
    full = load_training_set(training_set_path, pcfg)
    data, val_data = split_episodes(full, cfg.val_episodes)
    sampler = BatchSampler(data, pcfg, cfg.batch_size, seed)
    val_sampler = BatchSampler(val_data, pcfg, cfg.batch_size, seed) if val_data is not None else None
    identity = checkpoint_identity(policy_name, cfg, seed, full.fingerprint())
    ckpt_path = Path(out_dir) / CHECKPOINT_NAME

    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)
    policy = VisuotactileDiffusionPolicy(pcfg).to(dev)
    relative = pcfg.action_frame == "relative"
    stats = data.fit_normalizer(sampler.windows if relative else None, pcfg.n_obs_steps - 1)
    policy.set_normalizer(stats)
    ema = copy.deepcopy(policy) if cfg.use_ema else None
    if ema is not None:
        ema.requires_grad_(False)
    opt_cls = torch.optim.AdamW if cfg.optimizer == "adamw" else torch.optim.Adam
    opt = opt_cls(policy.parameters(), lr=cfg.lr, betas=cfg.betas, eps=cfg.eps, weight_decay=cfg.weight_decay)
    state_stats = stats["agent_pos"]
    step, history, acc = 0, [], {}
    resumed_from = 0
    total = cfg.total_steps
    if ckpt_path.exists() and not restart:
        ck = read_resumable(ckpt_path, identity, total)
        policy.load_state_dict(ck["model"])
        if ema is not None:
            ema.load_state_dict(ck["ema"])
        opt.load_state_dict(ck["optimizer"])
        step, history, acc = int(ck["step"]), list(ck["loss_history"]), dict(ck["accumulator"])
        set_rng_states(ck["rng"])
        resumed_from = step

    def checkpoint(path: Path = ckpt_path) -> None:
        save_checkpoint_atomic(path, {
            "format": CHECKPOINT_FORMAT, "identity": identity, "policy_config": to_dict(pcfg),
            "model": policy.state_dict(), "ema": ema.state_dict() if ema is not None else None,
            "optimizer": opt.state_dict(), "normalizer": policy.get_normalizer(), "rng": rng_states(),
            "step": step, "loss_history": history, "accumulator": acc,
            "parameter_counts": policy.parameter_counts(), "arms": pcfg.arms,
            "observation": data.attrs.get("observation"),  # how the training clouds were built (closed loop checks it)
        })

    def validation() -> dict:
        """Validation and training-split open-loop figures of the current (EMA) weights."""
        if val_sampler is None:
            return {}
        model = ema if ema is not None else policy
        out = {f"val_{k}": v for k, v in open_loop_errors(model, val_sampler, cfg.val_windows, seed, dev).items()}
        out.update({f"train_{k}": v for k, v in open_loop_errors(model, sampler, cfg.val_windows, seed, dev).items()
                    if k != "diffusion"})
        return out

    policy.train()
    writer = tensorboard_writer(out_dir, step) if cfg.tensorboard else None
    t0 = time.perf_counter()
    try:
        for step_idx in range(step, total):
            batch = sampler.batch(step_idx, dev)
            gen = step_generator(seed, step_idx, dev)
            batch["obs"]["agent_pos"] = augment_state(batch["obs"]["agent_pos"], state_stats, cfg.state_noise_std,
                                                      cfg.state_dropout, gen)
            for group in opt.param_groups:
                group["lr"] = cfg.lr * lr_factor(step_idx, cfg.lr_schedule, cfg.lr_warmup_steps, cfg.schedule_steps)
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=cfg.autocast_bf16):
                losses = policy.compute_loss(batch, generator=gen)
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            opt.step()
            if ema is not None:
                ema_update(ema, policy, ema_decay(step_idx, cfg.ema_power, cfg.ema_inv_gamma, cfg.ema_min, cfg.ema_max))
            step = step_idx + 1
            for k, v in losses.items():
                acc[k] = acc.get(k, 0.0) + float(v.detach())
            acc["n"] = acc.get("n", 0) + 1
            record = None
            if step % cfg.observe_every == 0 or step == total:
                n = acc.pop("n")
                record = {"step": step, "lr": opt.param_groups[0]["lr"], **{k: v / n for k, v in acc.items()}}
                if val_sampler is not None and ((cfg.val_every and step % cfg.val_every == 0) or step == total):
                    record.update(validation())
                history.append(record)
                acc = {}
                if writer is not None:
                    rate = (step - resumed_from) * cfg.batch_size / max(time.perf_counter() - t0, 1e-9)
                    for tag, value in tensorboard_tags({**record, "samples_per_second": rate}).items():
                        writer.add_scalar(tag, value, step)
            if step % cfg.checkpoint_every == 0 or step == total:
                if writer is not None:
                    writer.flush()  # on disk whatever the checkpoint covers
                checkpoint()
            if step in cfg.snapshot_steps:
                checkpoint(snapshot_path(out_dir, step))
            if record is not None and log is not None:
                elapsed = time.perf_counter() - t0
                log({**record, "total_steps": total,
                     "samples_per_second": (step - resumed_from) * cfg.batch_size / max(elapsed, 1e-9)})
    finally:
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - t0
    done = step - resumed_from
    return TrainResult(
        checkpoint_path=str(ckpt_path), policy_name=policy_name, profile=cfg.profile, seed=int(seed), steps=step,
        loss_history=history, samples_per_second=done * cfg.batch_size / wall if done and wall > 0 else 0.0,
        snapshots=snapshot_paths(out_dir),
        tensorboard_dir=str(tensorboard_path(out_dir)) if cfg.tensorboard else None,
        wall_time_s=wall, parameter_counts=policy.parameter_counts(), resumed_from_step=resumed_from, device=str(dev))


def load_policy(checkpoint_path: str | os.PathLike, use_ema: bool = True,
                device: str = "cpu") -> VisuotactileDiffusionPolicy:
    """The trained policy of a checkpoint (EMA weights by default), in eval mode."""
    path = Path(checkpoint_path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"checkpoint {path.name}: expected a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint {path.name}: field 'format': expected {CHECKPOINT_FORMAT!r}")
    policy = VisuotactileDiffusionPolicy(policy_config_from_dict(ck["policy_config"]))
    state = ck["ema"] if use_ema and ck.get("ema") is not None else ck["model"]
    policy.load_state_dict(state)
    return policy.to(resolve_device(device)).eval()

