"""What a trained checkpoint is, for the record of the trials run with it (evaluation.trial_store)."""
from __future__ import annotations

import dataclasses
import os

from policies.config import TrainConfig
from tacit_pipeline.evaluation.trial_store import record_digest

UNKNOWN = "unknown"


def settings_record(knobs: dict, step: int, observation: dict | None) -> dict:
    """The settings a checkpoint's closed-loop results depend on, from its training identity's
    ``knobs`` (``policies.checkpoint.identity_knobs``), the ``step`` it was saved at and its
    ``observation`` record (``labels.observation.observation_record``, as the training set stores
    it): ``profile``, ``budget_steps``, ``schedule_steps`` (its LR schedule's horizon,
    ``TrainConfig.schedule_steps``), ``lr_schedule`` and digests of the knobs and of the
    observation config; ``action_frame`` (``PolicyConfig.action_frame``, by name: a reader tells the paper's
    absolute joint targets from state-relative actions without a digest); ``step_option``
    (``policies.step_options``) only where the run's training step
    is not the baseline, so that a baseline run's record, and the store's name for it, are those it had
    before options existed. A field the knobs do not carry (a checkpoint written before they were
    stored) is ``"unknown"``."""
    knobs = dict(knobs or {})
    horizon = UNKNOWN
    if all(k in knobs for k in ("lr_schedule_steps", "epochs", "batches_per_epoch")):
        horizon = dataclasses.replace(TrainConfig(), lr_schedule_steps=int(knobs["lr_schedule_steps"]),
                                      epochs=int(knobs["epochs"]),
                                      batches_per_epoch=int(knobs["batches_per_epoch"])).schedule_steps
    from policies.step_options import BASELINE, option_of

    record = {"profile": str(knobs.get("profile", UNKNOWN)), "budget_steps": int(step),
              "schedule_steps": horizon, "lr_schedule": str(knobs.get("lr_schedule", UNKNOWN)),
              "train_config": record_digest(knobs) if knobs else UNKNOWN,
              "observation": record_digest(observation.get("config")) if isinstance(observation, dict) else UNKNOWN,
              "action_frame": str((knobs.get("policy") or {}).get("action_frame", UNKNOWN))}
    option = option_of(knobs)
    if knobs and option != BASELINE:
        record["step_option"] = option
    return record


def checkpoint_settings(checkpoint: str | os.PathLike) -> dict:
    """``settings_record`` of a checkpoint file: its identity's training knobs, its step and the
    observation record it stores."""
    import torch

    name = os.path.basename(str(checkpoint))
    try:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a truncated or foreign file
        raise ValueError(f"checkpoint {name}: expected a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or "step" not in ck:
        raise ValueError(f"checkpoint {name}: field 'step': expected a training checkpoint with its step")
    return settings_record((ck.get("identity") or {}).get("train_config") or {}, int(ck["step"]), ck.get("observation"))


def planned_settings(cfg: TrainConfig, observation: dict | None) -> dict:
    """``settings_record`` of the checkpoint that training with ``cfg`` to its budget writes
    (``train.train`` saves its last checkpoint at ``cfg.total_steps``) from a training set built with
    the ``observation`` record, without training: what a finished run's stored summary records."""
    from policies.checkpoint import identity_knobs

    return settings_record(identity_knobs(cfg.validate()), cfg.total_steps, observation)
