"""Closed-loop rollouts of a policy in the simulator, logged for the diagnostics (§IV-D).

``run_trial`` runs one trial and returns its trial log (one row per logged frame, schema
in ``docs/INTERFACES.md``); ``run_trials`` runs the paper's design of five placements x
two trials x three sessions = 30 trials; ``write_parquet_atomic`` stores a log.

Everything is injected: ``env`` follows ``sim.env.SimEnv`` (``calibration()``,
``reset(placement, seed)``, ``step(action)``, ``success()``, ``object_position()``, ``fps``),
``obs_builder(frame, calib) -> dict`` builds the policy inputs (bind
``observation.observation_from_frame``'s config with ``functools.partial``), and
``policy(obs_batch) -> dict`` returns ``action (1, 20, D)`` and, for the TACIT family,
``attention_centroid / attention_peak (1, arms, 3)``.

Control loop (paper §III-B/§IV-C): one observation conditions 20 predicted steps; the
first ``n_action_steps`` (the checkpoint's) are executed, then the policy is called again on the newest
frame. Diffusion noise is redrawn at every call: each trial owns a seeded
``torch.Generator`` that advances from call to call (passed as ``generator=`` when the
policy names a ``generator`` parameter; otherwise the global torch RNG is seeded for the trial inside
``torch.random.fork_rng`` so the caller's RNG state is left untouched).

Sensors on demand and lockstep (ours, for throughput; the logs do not change): with an env that has camera
modes (``SimEnv.set_camera_mode``) the camera renders only the frames the policy reads, each frame's noise from
its own generator, so the log equals the one of every frame rendered (``RolloutConfig.camera`` "every_frame")
bit for bit; "recorded" renders every frame from the reset's one noise stream, as a demonstration does (the
loop before sensors on demand; a run from a demonstration's start sees its first image). ``run_lockstep``
steps ``RolloutConfig.lockstep`` trials together, each in its own env, and calls the policy once per replan on
the batch of trials replanning at that step, each trial's noise drawn from its own generator
(``policies.policy.initial_noise``), so a trial's log depends on its batch only through the float reduction
order of the batched call; ``run_trial`` is the same loop with one trial.

Early stop: once ``env.success()`` reports True the task criterion has held for its
required consecutive steps, so trial-level success is decided and the remaining horizon
cannot change it; with ``stop_on_success`` (default) the trial ends there. Metrics that
use a window (reach, fingertip distance in the first 12 s) then see the frames up to that
point, which already contain the arrival.

Logged per frame, nothing from the policy's future: the trial keys, ``step``, ``time``,
palm origin, object position (object 0: ``obj_x/y/z``; a second object of a two-object task: ``obj1_x/y/z``),
the three sensed fingertip centres (a two-arm task, handover: arm 0's as ``palm_*`` / ``tip<k>_*`` and arm 1's as
``palm_<a>_arm1`` / ``tip<k>_<a>_arm1``; its object is the jug), ``tactile_now`` (any
valid taxel depth below the activation depth in this frame), ``tactile_active`` (activation seen in this
frame or before, as INTERFACES.md defines it), ``replan`` (the policy was called on this
frame), attention centroid/peak of arm 0 on replanning frames (NaN elsewhere and for
policies without attention), the trial-level ``success`` and the trial's ``horizon_s``. Simulator truth for
the stage rules (``trial_log._truth_row``; never a policy input): ``hand_contact`` (arm 0's hand touching a movable
object, ``env.hand_contacts()``; two-arm: ``hand_contact_arm1`` too), ``obj_speed`` (the largest object
speed, the env's quasi-static input) and ``obj_qw/qx/qy/qz`` (``obj1_q*``), the objects' orientations. Every
task has stage metrics (``sim.stages.stage_metrics``: ball, peg, fruit, cube, peg_grid, handover): one bool
column ``stage_<name>`` per stage, the stage reached by that step, computed once the trial ends from the
logged rows alone (``trial_log.log_stage_columns``: the object poses, hand contacts, ``tactile_now`` and ``obj_speed``,
and for handover the reset's ``env.basket_xy()``). Success is the env's own rule (``env.success()``: the task's
endpoint held while quasi-static); ball's ``stage_placed`` and peg's ``stage_inserted`` are that rule over the
logged poses and speeds.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from tacit_pipeline.evaluation.lockstep import lockstep_width, run_lockstep
from tacit_pipeline.evaluation.rollout_config import RolloutConfig


def trial_seed(session_seed: int, placement_index: int, rep: int, stream: int = 0) -> int:
    """Deterministic per-trial seed (ours): ``stream`` 0 = env reset (placement jitter),
    1 = diffusion-noise generator; drawn from ``np.random.SeedSequence``."""
    ss = np.random.SeedSequence([int(session_seed), int(placement_index), int(rep), int(stream)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _with_policy_steps(config: RolloutConfig, policy) -> RolloutConfig:
    """``config`` with ``n_action_steps`` set: its own, else the policy's (an ``n_action_steps``
    attribute of the callable or of the object a bound method belongs to)."""
    if config.n_action_steps is not None:
        return config
    for owner in (policy, getattr(policy, "__self__", None)):
        steps = getattr(owner, "n_action_steps", None)
        if steps is not None:
            return dataclasses.replace(config, n_action_steps=int(steps))
    raise ValueError("field 'n_action_steps': expected a number (RolloutConfig) or a policy that names its own, got "
                     "neither")



def run_trial(env, policy: Callable, obs_builder: Callable, placement: int, seed: int,
              meta: dict | None = None, config: RolloutConfig = RolloutConfig(),
              on_step: Callable | None = None) -> pd.DataFrame:
    """Run one closed-loop trial and return its trial log (paper §IV-D).

    Args: ``env`` (SimEnv-like), ``policy(obs_batch) -> dict``, ``obs_builder(frame, calib)
    -> dict``, ``placement`` passed to ``env.reset``, ``seed`` the env reset seed (placement
    jitter) and the noise-generator seed, ``meta`` constant columns (``task, policy, seed``
    = training seed, ``trial, session``, optional ``split``), ``on_step(step, frame, obs,
    out)`` an optional hook called on every logged frame, with the policy input and output
    on replanning frames and ``None, None`` elsewhere (e.g. ``AttentionRecorder``); with the camera on
    demand (``config.camera`` "on_demand" and an env with ``set_camera_mode``) only replanning frames
    carry the camera images.
    Returns one row per logged frame: the reset frame (step 0) and the frame after each
    executed action, up to ``horizon_s`` or early success.
    """
    meta = dict(meta or {})
    fps = float(getattr(env, "fps", config.fps))
    if abs(fps - config.fps) > 1e-9:
        raise ValueError(f"trial placement {placement}: field 'fps': expected env fps {config.fps}, got {fps}")
    config = _with_policy_steps(config, policy)
    if config.n_action_steps < 1:
        raise ValueError(f"field 'n_action_steps': expected >= 1, got {config.n_action_steps}")
    logs = []
    run_lockstep([env], [(placement, seed, meta)], policy, obs_builder, config, on_step,
                 on_done=lambda i, df, wall: logs.append(df))
    return logs[0]


def run_trials(env_factory: Callable, policy: Callable, obs_builder: Callable, meta: dict | None = None,
               config: RolloutConfig = RolloutConfig(), progress: Callable | None = None,
               on_step: Callable | None = None) -> pd.DataFrame:
    """Run the paper's trial design (§IV-D): for each session (one seed each), every
    placement ``trials_per_placement`` times: 5 x 2 x 3 = 30 trials per policy and task.

    ``env_factory()`` builds the envs of each session: one per trial run at a time (``lockstep_width``:
    ``config.lockstep`` for a policy that samples with one generator per trial, else 1); ``reset``
    re-initialises an env per trial. The per-trial reset and noise seeds come from ``trial_seed(session_seed,
    placement index, rep)``, so a trial's log does not depend on the lockstep width beyond the float
    reduction order of a batched policy call. ``trial`` numbers trials 0..N-1 in run order and the logs come
    in that order. ``progress(done, total, info)`` is called after each trial (as trials finish) with ``info``
    = trial keys, ``success``, ``wall_s`` (seconds from the trial's reset to its end) and ``log`` (its trial log).
    """
    meta = dict(meta or {})
    config = _with_policy_steps(config, policy)
    if config.n_action_steps < 1:
        raise ValueError(f"field 'n_action_steps': expected >= 1, got {config.n_action_steps}")
    per_session = len(config.placements) * config.trials_per_placement
    total = len(config.session_seeds) * per_session
    width = min(lockstep_width(policy, config), max(per_session, 1))
    logs: dict[int, pd.DataFrame] = {}
    for session, sseed in enumerate(config.session_seeds):
        envs = [env_factory() for _ in range(width)]
        for env in envs:
            fps = float(getattr(env, "fps", config.fps))
            if abs(fps - config.fps) > 1e-9:
                raise ValueError(f"session {session}: field 'fps': expected env fps {config.fps}, got {fps}")
        base = session * per_session
        specs = [(placement, trial_seed(sseed, pi, rep),
                  dict(meta, trial=base + pi * config.trials_per_placement + rep, session=session,
                       eval_seed=int(sseed)))
                 for pi, placement in enumerate(config.placements) for rep in range(config.trials_per_placement)]

        def done(index: int, df: pd.DataFrame, wall: float, specs=specs, base=base) -> None:
            logs[base + index] = df
            if progress is not None:
                placement, _, m = specs[index]
                progress(len(logs), total, dict(m, placement=placement, success=bool(df["success"].iloc[0]),
                                                wall_s=wall, log=df))

        run_lockstep(envs, specs, policy, obs_builder, config, on_step, on_done=done)
        for env in {id(e): e for e in envs}.values():
            close = getattr(env, "close", None)
            if callable(close):
                close()
    return pd.concat([logs[i] for i in sorted(logs)], ignore_index=True)


def write_parquet_atomic(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Write ``df`` to ``path`` as Parquet (pyarrow) via a temporary file and an atomic rename."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tacit_pipeline.common.atomic import atomic_path

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
    return Path(path)
