"""Closed-loop evaluation of a trained checkpoint in the built-in simulator (§IV-D).

``evaluate_checkpoint`` runs the paper's trial design (five placements x two trials x three
sessions) with ``tacit_pipeline.evaluation.rollout``; sessions run in parallel worker processes (one
core each), each loading the checkpoint itself and stepping ``RolloutConfig.lockstep`` trials together
(one policy call per replan on their batch, the camera rendered only on the frames the policy reads).
The policy sees exactly what a recorded demonstration gives the training set: ``observation_from_frame``
of each simulator frame, with the observation config stored in the checkpoint (a different one is refused), and the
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
    max_placements: int = 0  # only the first N placements of the split (0: all of them; a short run's design)


class HeldoutEnv:
    """A SimEnv whose placement index i resets the object at held-out xy ``HELDOUT[task][i]``."""

    def __init__(self, env, task: str):
        from tacit_pipeline.sim.tasks import HELDOUT

        self._env, self._xy = env, HELDOUT[task]

    def reset(self, placement, seed):
        return self._env.reset(self._xy[int(placement)], seed)

    def __getattr__(self, name):
        return getattr(self._env, name)


def primary_placements(task: str) -> tuple[int, ...]:
    """Every demonstrated placement index of ``task``: the five regions of ball and peg, the 25 joint
    configurations of fruit and cube (``sim.tasks.PLACEMENTS``)."""
    from tacit_pipeline.sim.tasks import PLACEMENTS, check_task

    check_task(task)
    return tuple(range(len(PLACEMENTS[task])))


def trial_configs(task: str, cfg: ClosedLoopConfig):
    """The rollout and observation configs a closed loop of ``task`` runs with: the task's control rate, the
    split's placements (all held-out cases, or the primary indices checked), ``max_placements`` applied. The
    study's planner reads the same rule to know which design a rollout will store (``assets.stored_runs``)."""
    from tacit_pipeline.evaluation.rollout import RolloutConfig
    from tacit_pipeline.labels.observation import ObservationConfig
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.tasks import HELDOUT

    rc = cfg.rollout or RolloutConfig(placements=primary_placements(task))
    rc = dataclasses.replace(rc, fps=(cfg.sim or SimConfig()).for_task(task).fps)  # the task's control rate
    if cfg.split == "heldout":
        rc = dataclasses.replace(rc, placements=tuple(range(len(HELDOUT[task]))))
    elif cfg.split == "primary":
        n = len(primary_placements(task))
        bad = [p for p in rc.placements if not 0 <= int(p) < n]
        if bad:
            raise ValueError(f"closed loop {task}: field 'placements': expected indices 0..{n - 1}, got {bad}")
    else:
        raise ValueError(f"closed loop {task}: field 'split': expected 'primary' or 'heldout', got {cfg.split!r}")
    if cfg.max_placements < 0:
        raise ValueError(f"closed loop {task}: field 'max_placements': expected >= 0, got {cfg.max_placements}")
    if cfg.max_placements:
        rc = dataclasses.replace(rc, placements=tuple(rc.placements)[: cfg.max_placements])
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
    rc, _ = trial_configs(task, cfg)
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


def observation_builder(observation_config, oracle: bool = False):
    """``obs_builder(frame, calib)`` of the rollouts: ``observation_from_frame`` with the run's
    observation config; for the oracle-conditioning diagnostic it adds the simulator's true
    object position (``truth/objects`` row 0), which no other policy ever sees."""
    from tacit_pipeline.labels.observation import observation_from_frame

    base = functools.partial(observation_from_frame, config=observation_config)
    if not oracle:
        return base

    def build(frame: dict, calib: dict) -> dict:
        obs = base(frame, calib)
        obs["object_position"] = np.asarray(frame["truth/objects"], dtype=np.float32)[0, :3]
        return obs

    return build


def _trial_reporter(queue, session_index: int):
    """``progress(done, total, info)`` of a session's ``run_trials``: each finished trial's record (session,
    placement, reach, success, min tip distance, wall time) put on ``queue`` (None: nothing reported)."""
    def trial_done(done: int, total: int, info: dict) -> None:
        if queue is None:
            return
        from tacit_pipeline.evaluation.metrics import summarise_trials

        row = summarise_trials(info["log"]).iloc[0]
        queue.put({"session": session_index, "done": done, "total": total, "placement": info["placement"],
                   "reach": bool(row["reach"]), "success": bool(info["success"]),
                   "min_tip_distance_mm": float(1000 * row["min_tip_distance"]), "seconds": float(info["wall_s"])})

    return trial_done


def _tag_session(df: pd.DataFrame, rc, session_index: int, per_session: int) -> pd.DataFrame:
    """A session's trial logs with its session index and evaluation seed, trials numbered across sessions."""
    df["session"] = session_index
    df["eval_seed"] = int(rc.session_seeds[0])
    df["trial"] = df["trial"] + session_index * per_session
    return df


def _run_session(args) -> tuple[pd.DataFrame, dict | None]:
    checkpoint, task, meta, cfg, session_index, queue = args
    import torch

    from tacit_pipeline.evaluation.attention_recorder import AttentionRecorder
    from tacit_pipeline.evaluation.rollout import run_trials
    from tacit_pipeline.sim.env import SimEnv

    from .train import load_policy

    torch.set_num_threads(cfg.torch_threads)
    rc, oc = trial_configs(task, cfg)
    rc = dataclasses.replace(rc, session_seeds=(rc.session_seeds[session_index],))
    policy = load_policy(checkpoint)

    def make_env():  # one per trial the session runs at a time (RolloutConfig.lockstep)
        env = SimEnv(task, cfg.sim)
        return HeldoutEnv(env, task) if cfg.split == "heldout" else env

    # the recorder follows each trial in its own env (AttentionRecorder.for_trial)
    recorder = AttentionRecorder(None, n_camera=policy.config.n_camera, at_time=cfg.attention_at_s, config=rc) \
        if policy.config.use_attention and session_index == 0 else None
    per_session = len(rc.placements) * rc.trials_per_placement

    trial_done = _trial_reporter(queue, session_index)

    df = run_trials(make_env, policy.predict_action, observation_builder(oc, policy.config.oracle_object),
                    meta, rc, on_step=recorder, progress=trial_done)
    return _tag_session(df, rc, session_index, per_session), (recorder.example if recorder is not None else None)


class _Direct:
    """A queue stand-in for in-process sessions: ``put`` hands the trial record straight on."""

    def __init__(self, fn):
        self.fn = fn

    def put(self, item):
        if self.fn is not None:
            self.fn(item)


def _run_sessions(worker, job, n_sessions: int, config: ClosedLoopConfig, progress=None, on_trial=None) -> list:
    """``worker(job(queue, s))`` for every session s, in order: in this process where ``config.workers`` <= 1,
    else in a pool of spawned processes (``config.torch_threads`` OpenMP threads each), every finished trial's
    record handed to ``on_trial`` through a queue as it comes and ``progress(done, total)`` per finished session."""
    import queue as queue_mod
    import time

    if config.workers <= 1:
        direct, results = _Direct(on_trial), []
        for s in range(n_sessions):
            results.append(worker(job(direct, s)))
            if progress:
                progress(s + 1, n_sessions)
        return results
    ctx = mp.get_context("spawn")
    env = {"OMP_NUM_THREADS": str(config.torch_threads)}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with ctx.Manager() as manager, ctx.Pool(min(config.workers, n_sessions)) as pool:
            q = manager.Queue()
            pending = [pool.apply_async(worker, (job(q, s),)) for s in range(n_sessions)]
            done = 0
            while done < len(pending) or not q.empty():
                try:
                    item = q.get(timeout=0.5)
                    if on_trial is not None:
                        on_trial(item)
                except queue_mod.Empty:
                    pass
                finished = sum(r.ready() for r in pending)
                if finished > done and progress:
                    for k in range(done, finished):
                        progress(k + 1, len(pending))
                done = finished
                time.sleep(0.01 if done < len(pending) else 0)
            return [r.get() for r in pending]
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def evaluate_checkpoint(checkpoint: str, task: str, meta: dict, config: ClosedLoopConfig = ClosedLoopConfig(),
                        progress=None, on_trial=None) -> tuple[pd.DataFrame, dict | None]:
    """Trial logs of every session of the design (one row per step) and, for attention
    policies, one attention-before-touch example frame. ``progress(done, total)`` is called
    per finished session; ``on_trial(info)`` per finished trial (keys: session, placement, reach,
    success, min_tip_distance_mm, seconds), from worker processes through a queue. The observation
    config and ``n_action_steps`` are the checkpoint's (``checkpoint_protocol``)."""

    config = checkpoint_protocol(checkpoint, task, config)
    rc, _ = trial_configs(task, config)
    meta = dict(meta, split=config.split, **config.extra_meta)
    results = _run_sessions(_run_session, lambda q, s: (str(checkpoint), task, meta, config, s, q),
                            len(rc.session_seeds), config, progress, on_trial)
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


def replay_protocol(task: str, cfg: ClosedLoopConfig, n_action_steps: int) -> ClosedLoopConfig:
    """``cfg`` for the object-blind reference (``evaluation.blind_replay``): the rollout config of ``trial_configs``
    with the given ``n_action_steps`` (a trained policy's, so that the design equals the one it sits beside)."""
    rc, _ = trial_configs(task, cfg)
    return dataclasses.replace(cfg, rollout=dataclasses.replace(rc, n_action_steps=int(n_action_steps)))


def _run_replay_session(args) -> pd.DataFrame:
    actions, task, meta, cfg, session_index, queue = args
    import torch

    from tacit_pipeline.evaluation.blind_replay import BlindReplay, clock_builder
    from tacit_pipeline.evaluation.rollout import run_trials
    from tacit_pipeline.sim.env import SimEnv

    torch.set_num_threads(cfg.torch_threads)
    rc, _ = trial_configs(task, cfg)
    rc = dataclasses.replace(rc, session_seeds=(rc.session_seeds[session_index],))
    per_session = len(rc.placements) * rc.trials_per_placement

    def make_env():
        env = SimEnv(task, cfg.sim)
        return HeldoutEnv(env, task) if cfg.split == "heldout" else env

    trial_done = _trial_reporter(queue, session_index)

    policy = BlindReplay(actions, rc.n_action_steps)
    df = run_trials(make_env, policy, clock_builder(rc.fps), meta, rc, progress=trial_done)
    return _tag_session(df, rc, session_index, per_session)


def evaluate_replay(actions, task: str, meta: dict, config: ClosedLoopConfig, n_action_steps: int,
                    progress=None, on_trial=None) -> pd.DataFrame:
    """Trial logs (one row per step) of the object-blind reference (``evaluation.blind_replay.BlindReplay`` over
    ``actions``, one demonstration's recorded joint targets) on the trial design of ``config`` with
    ``n_action_steps`` (``replay_protocol``): the sessions, placements, seeds, horizon and simulator of a trained
    policy's rollouts (§IV-D), run in ``config.workers`` processes. ``progress`` / ``on_trial`` as
    ``evaluate_checkpoint``'s."""

    config = replay_protocol(task, config, n_action_steps)
    rc, _ = trial_configs(task, config)
    meta = dict(meta, split=config.split, **config.extra_meta)
    actions = np.asarray(actions, dtype=np.float64)
    results = _run_sessions(_run_replay_session, lambda q, s: (actions, task, meta, config, s, q),
                            len(rc.session_seeds), config, progress, on_trial)
    return pd.concat(results, ignore_index=True)
