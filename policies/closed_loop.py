"""Closed-loop evaluation of a trained checkpoint in the built-in simulator (§IV-D).

``evaluate_checkpoint`` runs the paper's trial design (five placements x two trials x three
sessions) with ``tacit_pipeline.evaluation.rollout``; sessions run in parallel worker processes (one
core each), each loading the checkpoint itself. The policy sees exactly what a recorded
demonstration gives the training set: ``observation_from_frame`` of each simulator frame,
with the observation config stored in the checkpoint (a different one is refused), and the
rollout executes the checkpoint's ``n_action_steps`` per policy call.
"""
from __future__ import annotations

import dataclasses
import functools
import multiprocessing as mp
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class ClosedLoopConfig:
    """What to evaluate and how; the protocol itself is ``RolloutConfig``."""

    split: str = "primary"  # "primary": the five demonstrated regions; "heldout": in-hull held-out placements
    workers: int = 2  # worker processes (sessions run in parallel)
    torch_threads: int = 1  # per worker
    attention_at_s: float = 4.0  # time of the attention-before-touch example frame
    rollout: object = None  # tacit_pipeline.evaluation.rollout.RolloutConfig (None: the paper's)
    sim: object = None  # tacit_pipeline.sim.config.SimConfig (None: defaults)
    # tacit_pipeline.labels.observation.ObservationConfig; None: the checkpoint's. One that differs from the
    # checkpoint's is refused.
    observation: object = None
    extra_meta: dict = field(default_factory=dict)


class HeldoutEnv:
    """A SimEnv whose placement index i resets the object at held-out xy ``HELDOUT[task][i]``."""

    def __init__(self, env, task: str):
        from tacit_pipeline.sim.tasks import HELDOUT

        self._env, self._xy = env, HELDOUT[task]

    def reset(self, placement, seed):
        return self._env.reset(self._xy[int(placement)], seed)

    def __getattr__(self, name):
        return getattr(self._env, name)


def _configs(task: str, cfg: ClosedLoopConfig):
    from tacit_pipeline.evaluation.rollout import RolloutConfig
    from tacit_pipeline.labels.observation import ObservationConfig
    from tacit_pipeline.sim.tasks import HELDOUT

    rc = cfg.rollout or RolloutConfig()
    if cfg.split == "heldout":
        rc = dataclasses.replace(rc, placements=tuple(range(len(HELDOUT[task]))))
    elif cfg.split != "primary":
        raise ValueError(f"closed loop {task}: field 'split': expected 'primary' or 'heldout', got {cfg.split!r}")
    return rc, cfg.observation or ObservationConfig()


def checkpoint_protocol(checkpoint: str, task: str, cfg: ClosedLoopConfig) -> ClosedLoopConfig:
    """``cfg`` with the checkpoint's observation config and its ``n_action_steps`` (and the
    observation's activation depth) in the rollout config. ValueError, one line, when
    ``cfg.observation`` or ``cfg.rollout.n_action_steps`` differs from the checkpoint's.
    A checkpoint written before configs were stored keeps ``cfg.observation`` (or defaults)."""
    import torch

    from tacit_pipeline.labels.observation import (
        ObservationConfig,
        config_from_record,
        observation_record,
        record_difference,
        with_calibration_workspace,
    )
    from tacit_pipeline.sim.config import SimConfig

    name = os.path.basename(str(checkpoint))
    try:
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"checkpoint {name}: expected a torch checkpoint ({type(exc).__name__})") from None
    rc, _ = _configs(task, cfg)
    task_cfg = (cfg.sim or SimConfig()).task
    workspace = {"workspace_min": task_cfg.workspace_min, "workspace_max": task_cfg.workspace_max}
    stored = ck.get("observation") if isinstance(ck, dict) else None
    if stored is not None:
        oc = config_from_record(stored)
        if cfg.observation is not None:
            given = observation_record(with_calibration_workspace(cfg.observation, workspace))
            diff = record_difference(stored["config"], given["config"])
            if diff is not None:
                raise ValueError(f"checkpoint {name}: observation config differs from the one the policy was trained "
                                 f"with ({diff}); evaluate with the stored one (ClosedLoopConfig.observation=None)")
    else:
        oc = with_calibration_workspace(cfg.observation or ObservationConfig(), workspace)
    steps = int(ck["policy_config"]["n_action_steps"])
    if rc.n_action_steps is not None and int(rc.n_action_steps) != steps:
        raise ValueError(f"checkpoint {name}: field 'n_action_steps': the checkpoint executes {steps} actions per "
                         f"call, got {rc.n_action_steps}")
    rc = dataclasses.replace(rc, n_action_steps=steps, active_depth=oc.contact.active_depth)
    return dataclasses.replace(cfg, observation=oc, rollout=rc)


def _run_session(args) -> tuple[pd.DataFrame, dict | None]:
    checkpoint, task, meta, cfg, session_index = args
    import torch

    from tacit_pipeline.evaluation.rollout import AttentionRecorder, run_trials
    from tacit_pipeline.labels.observation import observation_from_frame
    from tacit_pipeline.sim.env import SimEnv

    from .train import load_policy

    torch.set_num_threads(cfg.torch_threads)
    rc, oc = _configs(task, cfg)
    rc = dataclasses.replace(rc, session_seeds=(rc.session_seeds[session_index],))
    policy = load_policy(checkpoint)

    def make_env():
        env = SimEnv(task, cfg.sim)
        return HeldoutEnv(env, task) if cfg.split == "heldout" else env

    env = make_env()
    recorder = AttentionRecorder(env, n_camera=policy.config.n_camera, at_time=cfg.attention_at_s, config=rc) \
        if policy.config.use_attention and session_index == 0 else None
    df = run_trials(lambda: env, policy.predict_action, functools.partial(observation_from_frame, config=oc),
                    meta, rc, on_step=recorder)
    per_session = len(rc.placements) * rc.trials_per_placement
    df["session"] = session_index
    df["eval_seed"] = int(rc.session_seeds[0])
    df["trial"] = df["trial"] + session_index * per_session
    return df, (recorder.example if recorder is not None else None)


def evaluate_checkpoint(checkpoint: str, task: str, meta: dict, config: ClosedLoopConfig = ClosedLoopConfig(),
                        progress=None) -> tuple[pd.DataFrame, dict | None]:
    """Trial logs of every session of the design (one row per step) and, for attention
    policies, one attention-before-touch example frame. ``progress(done, total)`` is called
    per finished session. The observation config and ``n_action_steps`` are the checkpoint's
    (``checkpoint_protocol``)."""
    config = checkpoint_protocol(checkpoint, task, config)
    rc, _ = _configs(task, config)
    meta = dict(meta, split=config.split, **config.extra_meta)
    jobs = [(str(checkpoint), task, meta, config, s) for s in range(len(rc.session_seeds))]
    results = []
    if config.workers <= 1:
        for i, j in enumerate(jobs):
            results.append(_run_session(j))
            if progress:
                progress(i + 1, len(jobs))
    else:
        ctx = mp.get_context("spawn")
        env = {"OMP_NUM_THREADS": str(config.torch_threads)}
        old = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            with ctx.Pool(min(config.workers, len(jobs))) as pool:
                for i, r in enumerate(pool.imap(_run_session, jobs)):
                    results.append(r)
                    if progress:
                        progress(i + 1, len(jobs))
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    logs = pd.concat([r[0] for r in results], ignore_index=True)
    example = next((r[1] for r in results if r[1] is not None), None)
    return logs, example


def example_to_npz(example: dict | None, path) -> None:
    """Persist the attention example (arrays) next to the trial logs."""
    if example is None:
        return
    from tacit_pipeline.common.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **{k: np.asarray(v) for k, v in example.items() if v is not None})


def example_from_npz(path) -> dict | None:
    if not os.path.exists(path):
        return None
    with np.load(path) as z:
        return {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}
