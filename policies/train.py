"""Training loop of the five policies (paper §IV-C): Adam (or DP3's AdamW + cosine schedule), EMA,
atomic resumable checkpoints, an optional validation split of whole demonstrations and snapshots
at chosen step budgets (learning curves, issue 8).

``train`` is deterministic on CPU: the weights come from ``torch.manual_seed(seed)``, the
minibatch of step k is a pure function of (seed, k) and so are its diffusion noise and
timesteps (a generator seeded per step). The checkpoint (``<out_dir>/checkpoint.pt``)
holds model, EMA, optimiser, normaliser statistics, every RNG state, the step and the loss
history; it is written aside and moved into place with ``os.replace`` every
``checkpoint_every`` steps and at the end. A killed run resumes from it and finishes with the
same weights as an uninterrupted one.

TensorBoard (``TrainConfig.tensorboard``, on by default): every loss-history record is also written
as scalars to ``<out_dir>/tensorboard/`` (``tensorboard_tags``: losses, learning rate, validation and
training-split open-loop figures when a validation split is set, throughput). A resumed run appends
to the same directory with ``purge_step`` = the checkpoint's step + 1, so TensorBoard drops what a
killed run logged after its last checkpoint and shows one unbroken curve; a run from step 0 purges
every earlier event. The writer touches no random state: the weights are those of a run without it.

Resume says what it does. A checkpoint is resumed when its identity (policy, seed, training
data, every ``TrainConfig`` field except ``RESUME_COMPATIBLE_FIELDS``) matches the run: a
larger step budget extends a finished run from its last step, with the same weights as an
uninterrupted run of the larger budget. Any other difference is refused with one line naming
the setting, unless ``restart=True`` (settings.train_restart) trains from step 0.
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

from .config import TrainConfig, policy_config, policy_config_from_dict, profile_config, to_dict
from .dataset import BatchSampler, TrainingSet, load_training_set
from .policy import VisuotactileDiffusionPolicy

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "tacit-policy-checkpoint-v1"
SNAPSHOT_DIR = "snapshots"
TENSORBOARD_DIR = "tensorboard"
# TrainConfig fields a checkpoint may differ in and still be resumed: they do not change the
# weights of the steps already taken (the step budget, how often to checkpoint, log, validate or
# keep snapshots).
RESUME_COMPATIBLE_FIELDS = ("max_steps", "checkpoint_every", "observe_every", "val_every", "val_windows",
                            "snapshot_steps", "tensorboard")
RESTART_HINT = "set restart (settings.train_restart, TACIT_TRAIN_RESTART=1) to train from step 0"


class CheckpointMismatch(ValueError):
    """The checkpoint of ``out_dir`` cannot be resumed by this run (one line names why)."""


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


def snapshot_paths(out_dir: str | os.PathLike) -> dict[int, str]:
    """``{step: path}`` of the snapshots a run kept under ``<out_dir>/snapshots/``."""
    d = Path(out_dir) / SNAPSHOT_DIR
    if not d.is_dir():
        return {}
    return {int(p.stem[len("step"):]): str(p) for p in sorted(d.glob("step*.pt"))}


def tensorboard_tags(record: dict) -> dict[str, float]:
    """TensorBoard scalar tags of one loss-history record (or log dict): ``loss/<term>`` (total,
    diffusion, attention), ``lr``, ``validation/<figure>`` and ``train_split/<figure>`` (open-loop
    figures of the validation and training splits), ``perf/samples_per_second``."""
    names = {"loss": "loss/total", "diffusion": "loss/diffusion", "attention": "loss/attention", "lr": "lr",
             "samples_per_second": "perf/samples_per_second"}
    out = {}
    for key, value in record.items():
        if key in names:
            out[names[key]] = float(value)
        elif key.startswith("val_"):
            out[f"validation/{key[len('val_'):]}"] = float(value)
        elif key.startswith("train_"):
            out[f"train_split/{key[len('train_'):]}"] = float(value)
    return out


def tensorboard_writer(out_dir: str | os.PathLike, start_step: int):
    """A ``SummaryWriter`` on ``<out_dir>/tensorboard/`` that purges every event after ``start_step``
    (the step training continues from; 0 for a run from scratch)."""
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(Path(out_dir) / TENSORBOARD_DIR), purge_step=int(start_step) + 1)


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


def lr_factor(step: int, schedule: str, warmup: int, horizon: int) -> float:
    """Learning-rate multiplier at ``step``: linear warm-up over ``warmup`` steps, then constant or
    half-cosine decay to 0 at ``horizon`` (diffusers' get_cosine_schedule_with_warmup, as DP3 trains;
    clamped at 0 past the horizon). A pure function of the step, so a resumed run is exact."""
    if warmup > 0 and step < warmup:
        return float(step) / float(warmup)
    if schedule == "constant":
        return 1.0
    progress = min(1.0, max(0.0, (step - warmup) / max(1, horizon - warmup)))
    return 0.5 * (1.0 + float(np.cos(np.pi * progress)))


def augment_state(agent_pos: torch.Tensor, stats: dict, noise_std: float, dropout: float,
                  generator: torch.Generator) -> torch.Tensor:
    """Training-only proprioception augmentation (issue 8): Gaussian noise of ``noise_std`` in the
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


def split_episodes(data: TrainingSet, val_episodes: int) -> tuple[TrainingSet, TrainingSet | None]:
    """Hold out the last ``val_episodes`` whole demonstrations (store order) for validation.

    Returns (train, val); val is None when ``val_episodes`` is 0. At least one episode must remain.
    """
    n = len(data.episode_ends)
    if val_episodes <= 0:
        return data, None
    if val_episodes >= n:
        raise ValueError(f"training set {Path(data.path).name}: setting 'val_episodes' {val_episodes}: "
                         f"expected fewer than its {n} episodes")
    cut = int(data.episode_ends[n - val_episodes - 1])

    def part(lo: int, hi: int, ends: np.ndarray) -> TrainingSet:
        sl = slice(lo, hi)
        pick = lambda a: None if a is None else a[sl]  # noqa: E731
        return dataclasses.replace(data, episode_ends=ends, state=data.state[sl], action=data.action[sl],
                                   cloud=data.cloud[sl], attn_target=pick(data.attn_target),
                                   attn_mask=pick(data.attn_mask), object_position=pick(data.object_position))

    return (part(0, cut, data.episode_ends[: n - val_episodes]),
            part(cut, data.n_frames, data.episode_ends[n - val_episodes:] - cut))


@torch.no_grad()
def open_loop_errors(policy: VisuotactileDiffusionPolicy, sampler: BatchSampler, n_windows: int, seed: int,
                     device: torch.device) -> dict[str, float]:
    """Diffusion loss and open-loop action error (radians) on ``n_windows`` fixed, evenly spaced windows.

    ``first``: mean absolute joint error of the first predicted action against the recorded one;
    ``chunk``: the same over the ``n_action_steps`` actions a rollout executes before replanning.
    Noise and timesteps come from a generator seeded by ``seed`` alone, so records are comparable.
    """
    ids = np.unique(np.linspace(0, len(sampler) - 1, min(n_windows, len(sampler))).round().astype(np.int64))
    batch = sampler.collate(ids, device)
    was_training = policy.training
    policy.eval()
    gen = torch.Generator(device=device).manual_seed(int(seed))
    diffusion = float(policy.compute_loss(batch, generator=gen)["diffusion"])
    pred = policy.predict_action(batch["obs"], generator=gen)["action"]
    err = (pred - batch["action"]).abs()
    k = policy.config.n_action_steps
    if was_training:
        policy.train()
    return {"diffusion": diffusion, "first_action_err": float(err[:, 0].mean()),
            "chunk_err": float(err[:, :k].mean())}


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
    """torch.save to a temporary file beside ``path``, fsync, then ``os.replace`` into place.
    A full disk or a read-only directory is one ``OSError`` line naming the path."""
    from tacit_pipeline.common.atomic import atomic_path

    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
    except (OSError, RuntimeError) as exc:  # torch.save reports a full disk as RuntimeError (inline_container)
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        if isinstance(exc, OSError) and exc.strerror:
            reason = exc.strerror
        raise OSError(f"checkpoint {path}: could not write it ({type(exc).__name__}: {reason}); "
                      "expected a writable directory with free space") from exc


def identity_knobs(cfg: TrainConfig) -> dict:
    """Every ``TrainConfig`` knob that changes the weights (all but ``RESUME_COMPATIBLE_FIELDS``): the
    ``train_config`` of a checkpoint's identity."""
    return {k: v for k, v in to_dict(cfg).items() if k not in RESUME_COMPATIBLE_FIELDS}


def _identity(policy_name: str, cfg: TrainConfig, seed: int, fingerprint: str) -> dict:
    """What a checkpoint must match to be resumed: policy, seed, data and every knob that
    changes the weights (``RESUME_COMPATIBLE_FIELDS`` do not)."""
    return {"policy_name": policy_name, "train_config": identity_knobs(cfg), "seed": int(seed), "data": fingerprint}


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{key}."))
        else:
            out[key] = v
    return out


def identity_difference(saved: dict, wanted: dict) -> tuple[str, object, object] | None:
    """The first setting in which a checkpoint's identity differs from the run's:
    (setting, checkpoint value, run value), or None when they match."""
    a = _flatten({k: v for k, v in saved.items() if k != "train_config"} | dict(saved.get("train_config", {})))
    b = _flatten({k: v for k, v in wanted.items() if k != "train_config"} | dict(wanted.get("train_config", {})))
    for key in list(b) + [k for k in a if k not in b]:
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            name = {"policy_name": "policy", "data": "training set (fingerprint)"}.get(key, key)
            return name, a.get(key, "<absent>"), b.get(key, "<absent>")
    return None


def resume_refusal(ckpt_path: Path, ck: object, identity: dict, total: int) -> str | None:
    """Why the checkpoint at ``ckpt_path`` cannot be resumed by this run (one line), or None."""
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        found = ck.get("format") if isinstance(ck, dict) else type(ck).__name__
        return (f"checkpoint {ckpt_path}: field 'format': checkpoint has {found!r}, run expects "
                f"{CHECKPOINT_FORMAT!r}; {RESTART_HINT}")
    diff = identity_difference(ck.get("identity", {}), identity)
    if diff is not None:
        name, had, asks = diff
        return f"checkpoint {ckpt_path}: setting '{name}': checkpoint has {had!r}, run asks {asks!r}; {RESTART_HINT}"
    if int(ck["step"]) > total:
        return (f"checkpoint {ckpt_path}: setting 'max_steps': checkpoint is at step {int(ck['step'])}, run asks "
                f"{total} steps; a budget can be extended, not shortened; {RESTART_HINT}")
    return None


def train(policy_name: str, training_set_path: str | os.PathLike, out_dir: str | os.PathLike, profile: str = "cpu",
          seed: int = 1, arms: int | None = None, log: Callable[[dict], None] | None = None,
          observe_every: int | None = None, device: str = "auto", config: TrainConfig | None = None,
          restart: bool = False) -> TrainResult:
    """Train ``policy_name`` on a training-set zarr; resume from ``<out_dir>/checkpoint.pt``.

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
        import zarr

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
    identity = _identity(policy_name, cfg, seed, full.fingerprint())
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
        try:
            ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - a truncated or foreign file
            raise CheckpointMismatch(f"checkpoint {ckpt_path}: expected a readable torch checkpoint "
                                     f"({type(exc).__name__}); {RESTART_HINT}") from None
        refusal = resume_refusal(ckpt_path, ck, identity, total)
        if refusal is not None:
            raise CheckpointMismatch(refusal)
        policy.load_state_dict(ck["model"])
        if ema is not None:
            ema.load_state_dict(ck["ema"])
        opt.load_state_dict(ck["optimizer"])
        step, history, acc = int(ck["step"]), list(ck["loss_history"]), dict(ck["accumulator"])
        _set_rng_states(ck["rng"])
        resumed_from = step

    def checkpoint(path: Path = ckpt_path) -> None:
        save_checkpoint_atomic(path, {
            "format": CHECKPOINT_FORMAT, "identity": identity, "policy_config": to_dict(pcfg),
            "model": policy.state_dict(), "ema": ema.state_dict() if ema is not None else None,
            "optimizer": opt.state_dict(), "normalizer": policy.get_normalizer(), "rng": _rng_states(),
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
                checkpoint(Path(out_dir) / SNAPSHOT_DIR / f"step{step:07d}.pt")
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
        tensorboard_dir=str(Path(out_dir) / TENSORBOARD_DIR) if cfg.tensorboard else None,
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


def plot_loss_curve(history: list[dict], title: str = "training loss") -> bytes:
    """PNG bytes of the loss history (total, diffusion, attention; with a validation split also the
    validation diffusion loss and the open-loop first-action errors in radians), log-scale y."""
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
    for key, style in (("val_diffusion", "o-"), ("val_first_action_err", "s--"), ("train_first_action_err", "^:")):
        pts = [(r["step"], r[key]) for r in history if key in r]
        if pts:
            ax.plot([s for s, _ in pts], [max(v, 1e-12) for _, v in pts], style, ms=3,
                    label=key.replace("_err", " error (rad)"))
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    from tacit_pipeline.common.figures import figure_png

    return figure_png(fig)
