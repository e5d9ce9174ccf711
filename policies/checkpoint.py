"""The training checkpoint: its file name and format, the identity a resume must match, and its
atomic write (paper §IV-C training; resumable runs).

A run keeps one checkpoint, ``<out_dir>/CHECKPOINT_NAME``, and snapshots at chosen step budgets
under ``<out_dir>/SNAPSHOT_DIR/`` (``snapshot_path``). A checkpoint holds model, EMA, optimiser,
normaliser statistics, every RNG state (``rng_states``), the step and the loss history; it is
written aside and moved into place with ``os.replace`` (``save_checkpoint_atomic``).

Resume says what it does. A checkpoint is resumed when its identity (``checkpoint_identity``:
policy, seed, training data, every ``TrainConfig`` field except ``RESUME_COMPATIBLE_FIELDS``)
matches the run: a larger step budget extends a finished run from its last step. Any other
difference is refused with one line naming the setting (``resume_refusal``), unless the run
restarts from step 0 (settings.train_restart).
"""
from __future__ import annotations

import os
import random
from pathlib import Path

import numpy as np
import torch

from tacit_pipeline.common.atomic import atomic_path

from .config import TrainConfig, to_dict

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = "tacit-policy-checkpoint-v1"
SNAPSHOT_DIR = "snapshots"
# TrainConfig fields a checkpoint may differ in and still be resumed: they do not change the
# weights of the steps already taken (the step budget, how often to checkpoint, log, validate or
# keep snapshots).
RESUME_COMPATIBLE_FIELDS = ("max_steps", "checkpoint_every", "observe_every", "val_every", "val_windows",
                            "snapshot_steps", "tensorboard")
RESTART_HINT = "set restart (settings.train_restart, TACIT_TRAIN_RESTART=1) to train from step 0"


class CheckpointMismatch(ValueError):
    """The checkpoint of ``out_dir`` cannot be resumed by this run (one line names why)."""


def snapshot_path(out_dir: str | os.PathLike, step: int) -> Path:
    """Where a run keeps the snapshot of ``step``: ``<out_dir>/snapshots/step<step, 7 digits>.pt``."""
    return Path(out_dir) / SNAPSHOT_DIR / f"step{step:07d}.pt"


def snapshot_paths(out_dir: str | os.PathLike) -> dict[int, str]:
    """``{step: path}`` of the snapshots a run kept under ``<out_dir>/snapshots/``."""
    d = Path(out_dir) / SNAPSHOT_DIR
    if not d.is_dir():
        return {}
    return {int(p.stem[len("step"):]): str(p) for p in sorted(d.glob("step*.pt"))}


def rng_states() -> dict:
    """Every RNG state a resumed run restores (torch, numpy, python; CUDA where present)."""
    states = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict) -> None:
    """Restore the RNG states ``rng_states`` saved."""
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def save_checkpoint_atomic(path: Path, payload: dict) -> None:
    """torch.save to a temporary file beside ``path``, fsync, then ``os.replace`` into place.
    A full disk or a read-only directory is one ``OSError`` line naming the path."""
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


def checkpoint_identity(policy_name: str, cfg: TrainConfig, seed: int, fingerprint: str) -> dict:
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


def read_resumable(ckpt_path: Path, identity: dict, total: int) -> dict:
    """The checkpoint at ``ckpt_path``, read to resume a run of ``identity`` and ``total`` steps;
    ``CheckpointMismatch`` (one line) when it is unreadable or ``resume_refusal`` refuses it."""
    try:
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file
        raise CheckpointMismatch(f"checkpoint {ckpt_path}: expected a readable torch checkpoint "
                                 f"({type(exc).__name__}); {RESTART_HINT}") from None
    refusal = resume_refusal(ckpt_path, ck, identity, total)
    if refusal is not None:
        raise CheckpointMismatch(refusal)
    return ck
