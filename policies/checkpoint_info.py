"""What a trained checkpoint is, for the record of the trials run with it (evaluation.trial_store)."""
from __future__ import annotations

import dataclasses
import os

from policies.config import TrainConfig
from tacit_pipeline.evaluation.trial_store import record_digest

UNKNOWN = "unknown"


def checkpoint_settings(checkpoint: str | os.PathLike) -> dict:
    """The settings of a checkpoint that its closed-loop results depend on: ``profile``,
    ``budget_steps`` (the training step it was saved at), ``schedule_steps`` (its LR schedule's
    horizon, ``TrainConfig.schedule_steps``), ``lr_schedule``, and digests of its training identity
    (every weight-changing training knob) and of its observation config. A field the checkpoint
    does not carry (one written before it was stored) is ``"unknown"``."""
    import torch

    name = os.path.basename(str(checkpoint))
    try:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file
        raise ValueError(f"checkpoint {name}: expected a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or "step" not in ck:
        raise ValueError(f"checkpoint {name}: field 'step': expected a training checkpoint with its step")
    knobs = dict((ck.get("identity") or {}).get("train_config") or {})
    horizon = UNKNOWN
    if all(k in knobs for k in ("lr_schedule_steps", "epochs", "batches_per_epoch")):
        horizon = dataclasses.replace(TrainConfig(), lr_schedule_steps=int(knobs["lr_schedule_steps"]),
                                      epochs=int(knobs["epochs"]),
                                      batches_per_epoch=int(knobs["batches_per_epoch"])).schedule_steps
    obs = ck.get("observation")
    return {"profile": str(knobs.get("profile", UNKNOWN)), "budget_steps": int(ck["step"]),
            "schedule_steps": horizon, "lr_schedule": str(knobs.get("lr_schedule", UNKNOWN)),
            "train_config": record_digest(knobs) if knobs else UNKNOWN,
            "observation": record_digest(obs.get("config")) if isinstance(obs, dict) else UNKNOWN}
