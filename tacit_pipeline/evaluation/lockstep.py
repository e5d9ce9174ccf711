"""The rollout loop (ours, for throughput; the logs do not change): ``run_lockstep`` steps several trials
together, each in its own env, and calls the policy once per replan on the batch of trials replanning at that
step, each trial's noise from its own generator; one trial is the same loop with one env (``rollout.run_trial``).
A trial's state is a ``_Trial``; ``log_step`` builds its log row per frame and ``trial_log`` finishes its log."""
from __future__ import annotations

import dataclasses
import inspect
import time
from typing import Callable

import numpy as np
import pandas as pd
import torch

from tacit_pipeline.evaluation.rollout_config import RolloutConfig
from tacit_pipeline.evaluation.trial_log import (
    AXES,
    _attention,
    _frame_row,
    _has_stages,
    _nan_attention,
    _numpy,
    _object_poses,
    _truth_row,
    log_stage_columns,
    tactile_now,
)


def _to_batch(obs: dict) -> dict:
    out = {}
    for k, v in obs.items():
        t = v if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v))
        if t.is_floating_point():
            t = t.to(torch.float32)
        out[k] = t.unsqueeze(0)
    return out



def _accepts_generator(policy) -> bool:
    """True when the policy callable (or an ``nn.Module``'s ``forward``) names a
    ``generator`` parameter; ``**kwargs`` alone does not count."""
    fn = policy.forward if isinstance(policy, torch.nn.Module) else policy
    try:
        return "generator" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False



class _Trial:
    """One trial's state while a rollout loop runs it: its env, seeds, the chunk it executes, and the log
    ``log_step`` builds and ``trial_log`` finishes (the single-trial and the lockstep loop share both)."""

    def __init__(self, env, placement, seed: int, meta: dict, config: RolloutConfig, hook: Callable | None,
                 index: int = 0):
        self.env, self.placement, self.seed, self.meta, self.config = env, placement, int(seed), meta, config
        self.hook, self.index = hook, index
        self.gen = torch.Generator().manual_seed(self.seed)
        self.calib = env.calibration()
        self.on_demand = getattr(env, "camera_mode", None) == "on_demand"
        self.rows: list[dict] = []
        self.seen = self.success = self.last = False
        self.chunk: np.ndarray | None = None
        self.used = self.step = 0
        self.row: dict = {}
        self.obs = self.out = None
        self.t0 = time.perf_counter()
        self.frame = env.reset(placement, self.seed)

    @property
    def replans(self) -> bool:
        """The policy is called on this step's frame."""
        return not self.last and (self.chunk is None or self.used >= self.config.n_action_steps)


def log_step(trial: _Trial) -> None:
    """The log row of ``trial``'s current frame (and the per-step arrays its end-of-trial columns need), and
    whether this is its last logged frame; the replan columns follow once the policy has been called."""
    env, frame, config = trial.env, trial.frame, trial.config
    row = _frame_row(frame, np.asarray(env.object_position(), dtype=np.float64), config)
    pose = _object_poses(env)
    if pose is not None and len(pose) > 1:
        row.update({f"obj1_{a}": pose[1, i] for i, a in enumerate(AXES)})
    row.update(_truth_row(env, pose))  # what the stage rules read (log_stage_columns), never a policy input
    now = tactile_now(frame, config)
    trial.seen = trial.seen or now
    row.update(step=trial.step, tactile_now=now, tactile_active=trial.seen)
    trial.last = trial.step == config.n_steps or (config.stop_on_success and trial.success)
    trial.row = row


def trial_log(trial: _Trial) -> pd.DataFrame:
    """The finished trial's log: its rows, the stage columns of its object trajectory, the trial keys."""
    env, config, meta = trial.env, trial.config, trial.meta
    df = pd.DataFrame(trial.rows)
    if _has_stages(env):  # from the logged rows alone (log_stage_columns)
        for name, col in log_stage_columns(env.task, df, env.config.task, basket_xy=env.basket_xy()).items():
            df[name] = col
    for k, v in meta.items():
        df[k] = v
    df["placement"] = trial.placement
    df["reset_seed"] = trial.seed
    df["success"] = trial.success
    df["horizon_s"] = float(config.horizon_s)  # the trial's own horizon: the summary trims the log there
    lead = [c for c in ("task", "split", "policy", "seed", "trial", "placement", "session") if c in df]
    return df[lead + [c for c in df.columns if c not in lead]]


def _set_chunk(trial: _Trial, obs: dict, out: dict) -> None:
    chunk = _numpy(out["action"])
    n = trial.config.n_action_steps
    if chunk.ndim != 3 or chunk.shape[0] != 1 or chunk.shape[1] < n:
        raise ValueError(f"trial placement {trial.placement}: field 'action': expected (1, >= {n}, D), got "
                         f"{chunk.shape}")
    trial.chunk, trial.used, trial.obs, trial.out = chunk, 0, obs, out
    trial.row.update(replan=True, **_attention(out))


def _cat_batches(batches: list[dict]) -> dict:
    return {k: torch.cat([b[k] for b in batches]) for k in batches[0]}


def _split_output(out: dict, n: int) -> list[dict]:
    """A batched policy output as ``n`` batch-1 outputs (entries without a leading batch axis are shared)."""
    def part(v, j):
        if isinstance(v, (torch.Tensor, np.ndarray)) and v.ndim >= 1 and v.shape[0] == n:
            return v[j:j + 1]
        return v
    return [{k: part(v, j) for k, v in out.items()} for j in range(n)]


def plan(trials: list[_Trial], policy: Callable, obs_builder: Callable, pass_gen: bool, batched: bool) -> None:
    """Call the policy on the current frames of ``trials`` (those that replan at this step): their camera
    images rendered now when on demand, one call on the batch of them when ``batched`` (each trial's
    diffusion noise from its own generator), else one call per trial."""
    for t in trials:
        if t.on_demand:
            t.frame = {**t.frame, **t.env.camera_images()}
    obs = [obs_builder(t.frame, t.calib) for t in trials]
    if batched and len(trials) > 1:
        out = policy(_cat_batches([_to_batch(o) for o in obs]), generator=[t.gen for t in trials])
        for t, o, part in zip(trials, obs, _split_output(out, len(trials))):
            _set_chunk(t, o, part)
        return
    for t, o in zip(trials, obs):
        _set_chunk(t, o, policy(_to_batch(o), generator=t.gen) if pass_gen else policy(_to_batch(o)))


def _advance(trial: _Trial) -> bool:
    """Hook, record and (unless it was the trial's last frame) execute the next action; True when finished."""
    if trial.obs is None:
        trial.row.update(replan=False, **_nan_attention())
    if trial.hook is not None:
        trial.hook(trial.step, trial.frame, trial.obs, trial.out)
    trial.rows.append(trial.row)
    trial.obs = trial.out = None
    if trial.last:
        return True
    trial.frame = trial.env.step(np.asarray(trial.chunk[0, trial.used], dtype=np.float64))
    trial.used += 1
    trial.step += 1
    trial.success = trial.success or bool(trial.env.success())
    return False


def _samples_per_generator(policy) -> bool:
    """True when the policy (or the object a bound method belongs to) declares ``per_sample_generators``: it
    takes a list of generators, one per batch sample, each sample's noise drawn from its own."""
    return any(bool(getattr(o, "per_sample_generators", False)) for o in (policy, getattr(policy, "__self__", None)))


def lockstep_width(policy, config: RolloutConfig) -> int:
    """Trials one loop steps together: ``config.lockstep``, or 1 for a policy that cannot sample a batch with
    one generator per trial (no ``per_sample_generators``; batching it would tie a trial's noise to its batch)
    or that keeps state between calls (a ``reset`` method: trials sharing it would disturb each other)."""
    if int(config.lockstep) < 1:
        raise ValueError(f"field 'lockstep': expected >= 1 trials, got {config.lockstep}")
    if not (_accepts_generator(policy) and _samples_per_generator(policy)) or callable(getattr(policy, "reset",
                                                                                              None)):
        return 1
    return int(config.lockstep)


def _hook_for(on_step, env):
    """The ``on_step`` hook of one trial: ``on_step.for_trial(env)`` where the hook keeps state per trial (as
    ``AttentionRecorder``), else ``on_step`` itself."""
    if on_step is None:
        return None
    for_trial = getattr(on_step, "for_trial", None)
    return for_trial(env) if callable(for_trial) else on_step


def run_lockstep(envs: list, specs, policy: Callable, obs_builder: Callable, config: RolloutConfig,
                 on_step: Callable | None = None, on_done: Callable | None = None) -> None:
    """Run the trials ``specs`` (an iterable of ``(placement, seed, meta)`` in run order) on ``len(envs)`` envs
    stepped together: at every control step each running trial logs its frame, the trials that replan there
    are passed to the policy together (``plan``), and each executes its next action. A finished trial (horizon
    or early success) leaves and the next trial starts in its env at the next replanning step of the others
    (every trial replans each ``n_action_steps`` steps from its reset, so the batch stays aligned).
    ``on_done(trial_index, log, wall_s)`` gets each trial's log as it finishes. ``config.n_action_steps`` must
    be set (``_with_policy_steps``)."""
    pass_gen = _accepts_generator(policy)
    if len(envs) > 1 and lockstep_width(policy, dataclasses.replace(config, lockstep=len(envs))) == 1:
        raise ValueError(f"field 'lockstep': {len(envs)} trials in lockstep need a policy that samples with one "
                         f"generator per trial and keeps no state (lockstep_width), got {policy!r}")
    if len({id(e) for e in envs}) != len(envs):
        raise ValueError(f"field 'lockstep': expected one env per trial run together, got {len(envs)} slots "
                         f"holding {len({id(e) for e in envs})} envs")
    stateful = callable(getattr(policy, "reset", None))
    batched = len(envs) > 1 and _samples_per_generator(policy)
    n = config.n_action_steps
    pending = iter(enumerate(specs))
    slots: list[_Trial | None] = [None] * len(envs)
    from tacit_pipeline.sim.env import CAMERA_MODES

    if config.camera not in CAMERA_MODES:
        raise ValueError(f"field 'camera': expected one of {CAMERA_MODES}, got {config.camera!r}")
    mode = config.camera
    before = [getattr(e, "camera_mode", None) for e in envs]
    for e in envs:
        if callable(getattr(e, "set_camera_mode", None)):
            e.set_camera_mode(mode)
    tick, exhausted = 0, False
    try:
        with torch.random.fork_rng(devices=[]), torch.inference_mode():
            while True:
                if tick % n == 0 and not exhausted:
                    for i, env in enumerate(envs):
                        if slots[i] is None:
                            nxt = next(pending, None)
                            if nxt is None:
                                exhausted = True
                                break
                            index, (placement, seed, meta) = nxt
                            if stateful:
                                policy.reset()
                            if not pass_gen:
                                torch.manual_seed(int(seed))
                            slots[i] = _Trial(env, placement, seed, dict(meta), config, _hook_for(on_step, env),
                                              index)
                running = [t for t in slots if t is not None]
                if not running:
                    if exhausted:
                        break
                    tick += n - tick % n
                    continue
                for t in running:
                    log_step(t)
                want = [t for t in running if t.replans]
                if want:
                    plan(want, policy, obs_builder, pass_gen, batched)
                for i, t in enumerate(slots):
                    if t is not None and _advance(t):
                        slots[i] = None
                        if on_done is not None:
                            on_done(t.index, trial_log(t), time.perf_counter() - t.t0)
                tick += 1
    finally:
        for e, m in zip(envs, before):
            if m is not None:
                e.set_camera_mode(m)
