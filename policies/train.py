"""Training loop of the five policies (paper §IV-C): Adam, EMA, atomic resumable checkpoints.

``train`` is deterministic on CPU: the weights come from ``torch.manual_seed(seed)``, the
minibatch of step k is a pure function of (seed, k) and so are its diffusion noise and
timesteps (a generator seeded per step). The checkpoint (``<out_dir>/checkpoint.pt``)
holds model, EMA, optimiser, normaliser statistics, every RNG state, the step and the loss
history; it is written aside and moved into place with ``os.replace`` every
``checkpoint_every`` steps and at the end. A killed run resumes from it and finishes with the
same weights as an uninterrupted one.
"""
from __future__ import annotations

import copy
import dataclasses
import io
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .config import TrainConfig, policy_config, policy_config_from_dict, profile_config, to_dict
from .dataset import BatchSampler, load_training_set
from .policy import VisuotactileDiffusionPolicy

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "tacit-policy-checkpoint-v1"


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


def ema_decay(step: int, power: float, inv_gamma: float, lo: float, hi: float) -> float:
    """diffusion_policy's EMAModel warm-up: decay = 1 - (1 + step / inv_gamma) ** -power, clipped."""
    value = 1.0 - (1.0 + step / inv_gamma) ** -power
    return float(min(max(value, lo), hi))


@torch.no_grad()
def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema <- decay * ema + (1 - decay) * model for parameters; buffers copied."""
    for pe, pm in zip(ema.parameters(), model.parameters()):
        pe.mul_(decay).add_(pm.detach(), alpha=1.0 - decay)
    for be, bm in zip(ema.buffers(), model.buffers()):
        be.copy_(bm)


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def step_generator(seed: int, step: int, device: torch.device) -> torch.Generator:
    """The generator of one step's diffusion noise and timesteps (a function of seed and step)."""
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), int(step)]).generate_state(1, dtype=np.uint64)[0] >> 1))
    return g


def _rng_states() -> dict:
    states = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def _set_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def save_checkpoint_atomic(path: Path, payload: dict) -> None:
    """torch.save to a temporary file beside ``path``, fsync, then ``os.replace`` into place."""
    from tacit_pipeline.common.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())


def _identity(policy_name: str, cfg: TrainConfig, seed: int, fingerprint: str) -> dict:
    """What a checkpoint must match to be resumed: policy, seed, data and every knob that
    changes the weights (how often to checkpoint or to log does not)."""
    knobs = {k: v for k, v in to_dict(cfg).items() if k not in ("checkpoint_every", "observe_every")}
    return {"policy_name": policy_name, "train_config": knobs, "seed": int(seed), "data": fingerprint}


def train(policy_name: str, training_set_path: str | os.PathLike, out_dir: str | os.PathLike, profile: str = "cpu",
          seed: int = 1, arms: int | None = None, log: Callable[[dict], None] | None = None,
          observe_every: int | None = None, device: str = "auto", config: TrainConfig | None = None) -> TrainResult:
    """Train ``policy_name`` on a training-set zarr; resume from ``<out_dir>/checkpoint.pt`` if it matches.

    ``config`` overrides the profile's ``TrainConfig`` (its ``policy`` gives the architecture);
    ``observe_every`` overrides its loss-history / log period. ``log`` receives one dict per
    record: step, total_steps, loss, diffusion, attention (when present), samples_per_second.
    """
    cfg = copy.deepcopy(config) if config is not None else profile_config(profile)
    if observe_every is not None:
        if observe_every < 1:
            raise ValueError(f"train {policy_name}: observe_every {observe_every}: expected >= 1")
        cfg = dataclasses.replace(cfg, observe_every=int(observe_every))
    if arms is None:
        import zarr

        try:
            arms = int(zarr.open_group(str(training_set_path), mode="r").attrs.get("arms", 1))
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"training set {Path(training_set_path).name}: expected a zarr group ({type(exc).__name__})") from None
    pcfg = policy_config(policy_name, cfg.policy, arms)
    dev = resolve_device(device)
    previous = torch.are_deterministic_algorithms_enabled()
    if dev.type == "cpu":
        torch.use_deterministic_algorithms(True)
    try:
        return _train(policy_name, training_set_path, out_dir, cfg, pcfg, seed, log, dev)
    finally:
        torch.use_deterministic_algorithms(previous)


def _train(policy_name: str, training_set_path, out_dir, cfg: TrainConfig, pcfg, seed: int,
           log: Callable[[dict], None] | None, dev: torch.device) -> TrainResult:
    data = load_training_set(training_set_path, pcfg)
    sampler = BatchSampler(data, pcfg, cfg.batch_size, seed)
    identity = _identity(policy_name, cfg, seed, data.fingerprint())
    ckpt_path = Path(out_dir) / CHECKPOINT_NAME

    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)
    policy = VisuotactileDiffusionPolicy(pcfg).to(dev)
    policy.set_normalizer(data.fit_normalizer())
    ema = copy.deepcopy(policy) if cfg.use_ema else None
    if ema is not None:
        ema.requires_grad_(False)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
    step, history, acc = 0, [], {}
    resumed_from = 0
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ck.get("format") == CHECKPOINT_FORMAT and ck.get("identity") == identity:
            policy.load_state_dict(ck["model"])
            if ema is not None:
                ema.load_state_dict(ck["ema"])
            opt.load_state_dict(ck["optimizer"])
            step, history, acc = int(ck["step"]), list(ck["loss_history"]), dict(ck["accumulator"])
            _set_rng_states(ck["rng"])
            resumed_from = step

    total = cfg.total_steps

    def checkpoint() -> None:
        save_checkpoint_atomic(ckpt_path, {
            "format": CHECKPOINT_FORMAT, "identity": identity, "policy_config": to_dict(pcfg),
            "model": policy.state_dict(), "ema": ema.state_dict() if ema is not None else None,
            "optimizer": opt.state_dict(), "normalizer": policy.get_normalizer(), "rng": _rng_states(),
            "step": step, "loss_history": history, "accumulator": acc,
            "parameter_counts": policy.parameter_counts(), "arms": pcfg.arms,
        })

    policy.train()
    t0 = time.perf_counter()
    for step_idx in range(step, total):
        batch = sampler.batch(step_idx, dev)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=cfg.autocast_bf16):
            losses = policy.compute_loss(batch, generator=step_generator(seed, step_idx, dev))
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
            record = {"step": step, **{k: v / n for k, v in acc.items()}}
            history.append(record)
            acc = {}
        if step % cfg.checkpoint_every == 0 or step == total:
            checkpoint()
        if record is not None and log is not None:
            elapsed = time.perf_counter() - t0
            log({**record, "total_steps": total,
                 "samples_per_second": (step - resumed_from) * cfg.batch_size / max(elapsed, 1e-9)})
    wall = time.perf_counter() - t0
    done = step - resumed_from
    return TrainResult(
        checkpoint_path=str(ckpt_path), policy_name=policy_name, profile=cfg.profile, seed=int(seed), steps=step,
        loss_history=history, samples_per_second=done * cfg.batch_size / wall if done and wall > 0 else 0.0,
        wall_time_s=wall, parameter_counts=policy.parameter_counts(), resumed_from_step=resumed_from, device=str(dev))


def load_policy(checkpoint_path: str | os.PathLike, use_ema: bool = True, device: str = "cpu") -> VisuotactileDiffusionPolicy:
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


def plot_loss_curve(history: list[dict], title: str = "training loss") -> bytes:
    """PNG bytes of the loss history (total, diffusion, attention), log-scale y (matplotlib Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not history:
        raise ValueError("loss curve: history: expected at least one record")
    fig = Figure(figsize=(6, 3.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    steps = [r["step"] for r in history]
    for key in ("loss", "diffusion", "attention"):
        if all(key in r for r in history):
            ax.plot(steps, [max(r[key], 1e-12) for r in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
