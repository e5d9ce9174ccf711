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
the stage rules (``_truth_row``; never a policy input): ``hand_contact`` (arm 0's hand touching a movable
object, ``env.hand_contacts()``; two-arm: ``hand_contact_arm1`` too), ``obj_speed`` (the largest object
speed, the env's quasi-static input) and ``obj_qw/qx/qy/qz`` (``obj1_q*``), the objects' orientations. Every
task has stage metrics (``sim.stages.stage_metrics``: ball, peg, fruit, cube, peg_grid, handover): one bool
column ``stage_<name>`` per stage, the stage reached by that step, computed once the trial ends from the
logged rows alone (``log_stage_columns``: the object poses, hand contacts, ``tactile_now`` and ``obj_speed``,
and for handover the reset's ``env.basket_xy()``). Success is the env's own rule (``env.success()``: the task's
endpoint held while quasi-static); ball's ``stage_placed`` and peg's ``stage_inserted`` are that rule over the
logged poses and speeds.
"""
from __future__ import annotations

import dataclasses
import inspect
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import EVAL_SEEDS, ROBOT_RATE
from tacit_pipeline.sim.families import BIMANUAL_TASKS, SINGLE_TASKS

AXES = ("x", "y", "z")
DEFAULT_LOCKSTEP = 10  # trials per lockstep loop: the fastest width measured (docs/performance.md)


@dataclass(frozen=True)
class RolloutConfig:
    """Closed-loop protocol (paper §IV-C, §IV-D; "ours" where the paper leaves it open)."""

    horizon_s: float = PROTOCOL.horizon_s  # policy-execution horizon (paper)
    fps: float = ROBOT_RATE.control_hz  # control rate (paper: hardware 20 Hz; closed loop: the task's own)
    # executed actions per policy call before replanning; None: the policy's own (its ``n_action_steps``
    # attribute; closed-loop evaluation passes the checkpoint's)
    n_action_steps: int | None = None
    placements: tuple[int, ...] = (0, 1, 2, 3, 4)  # evaluated placement regions (paper: five)
    trials_per_placement: int = 2  # per session (paper)
    session_seeds: tuple[int, ...] = EVAL_SEEDS  # one per session (paper's evaluation seeds)
    active_depth: float = PROTOCOL.active_depth  # m, taxel activation depth (closed loop: the checkpoint's)
    sensed_tips: tuple[int, ...] = (0, 1, 2)  # fingertip_poses rows of thumb, index, middle
    stop_on_success: bool = True  # end the trial once success is decided (ours)
    # trials one worker steps together, the policy called once per replan on the batch of those replanning
    # (run_lockstep; 1: one trial at a time). Default: the fastest width measured (docs/performance.md)
    lockstep: int = DEFAULT_LOCKSTEP
    # which frames the camera renders (sim.env camera modes): "on_demand", only those whose image is used (the
    # replanning frames), each frame's noise from its own generator; "every_frame", every frame with those
    # generators (the same log bit for bit); "recorded", every frame from the reset's one noise stream as a
    # demonstration (the loop before sensors on demand, kept to measure it side by side)
    camera: str = "on_demand"

    @property
    def n_steps(self) -> int:
        """Actions executed over the horizon (600 at 30 s x 20 Hz)."""
        return int(round(self.horizon_s * self.fps))


def trial_seed(session_seed: int, placement_index: int, rep: int, stream: int = 0) -> int:
    """Deterministic per-trial seed (ours): ``stream`` 0 = env reset (placement jitter),
    1 = diffusion-noise generator; drawn from ``np.random.SeedSequence``."""
    ss = np.random.SeedSequence([int(session_seed), int(placement_index), int(rep), int(stream)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _to_batch(obs: dict) -> dict:
    out = {}
    for k, v in obs.items():
        t = v if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v))
        if t.is_floating_point():
            t = t.to(torch.float32)
        out[k] = t.unsqueeze(0)
    return out


def _numpy(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def _accepts_generator(policy) -> bool:
    """True when the policy callable (or an ``nn.Module``'s ``forward``) names a
    ``generator`` parameter; ``**kwargs`` alone does not count."""
    fn = policy.forward if isinstance(policy, torch.nn.Module) else policy
    try:
        return "generator" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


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


def tactile_now(frame: dict, config: RolloutConfig = RolloutConfig()) -> bool:
    """Tactile activation in this frame (paper §IV-D): any taxel depth below the
    activation depth (``config.active_depth``) on a valid sensor stream."""
    depth = np.asarray(frame["tactile/depth"], dtype=np.float64)
    valid = np.asarray(frame.get("tactile/valid", np.ones(depth.shape[0], bool)), dtype=bool)
    return bool(np.any(depth[valid] < config.active_depth))


def _frame_row(frame: dict, obj: np.ndarray, config: RolloutConfig) -> dict:
    """One log row's poses: arm 0's palm and sensed tips as ``palm_*`` / ``tip<k>_*``; for a two-arm frame
    (``robot/palm_pose`` (2, 4, 4), ``robot/fingertip_poses`` (8, 4, 4), arm 0's four first) arm 1's as
    ``palm_<a>_arm1`` / ``tip<k>_<a>_arm1``."""
    palms = np.asarray(frame["robot/palm_pose"], dtype=np.float64)
    all_tips = np.asarray(frame["robot/fingertip_poses"], dtype=np.float64)
    per_arm = all_tips.shape[0] // max(len(palms), 1)  # fingertip frames per arm (4)
    row = {"time": float(frame["time"])}
    for arm in range(len(palms)):  # one-arm order as before: palm, obj, tips; then arm 1's palm and tips
        sfx = "" if arm == 0 else f"_arm{arm}"
        palm = palms[arm, :3, 3]
        tips = all_tips[[arm * per_arm + t for t in config.sensed_tips], :3, 3]
        row.update({f"palm_{a}{sfx}": palm[i] for i, a in enumerate(AXES)})
        if arm == 0:
            row.update({f"obj_{a}": obj[i] for i, a in enumerate(AXES)})
        for k in range(tips.shape[0]):
            row.update({f"tip{k}_{a}{sfx}": tips[k, i] for i, a in enumerate(AXES)})
    return row


def _object_poses(env) -> np.ndarray | None:
    """(K, 7) truth poses of the env's movable objects, or None for an env without ``object_poses``."""
    fn = getattr(env, "object_poses", None)
    return np.asarray(fn(), dtype=np.float64).reshape(-1, 7) if callable(fn) else None


QUATERNION = ("w", "x", "y", "z")


def _truth_row(env, pose: np.ndarray | None) -> dict:
    """One log row's simulator truth for the stage rules (never a policy input): ``hand_contact`` (arm 0's hand
    touching a movable object, ``env.hand_contacts()``; a two-arm env adds ``hand_contact_arm1``), ``obj_speed``
    (the largest object speed, m/s, the env's quasi-static input) and each object's orientation
    ``obj_qw/qx/qy/qz`` (``obj1_q*`` for a second object); an env without these methods gives none of them."""
    row: dict = {}
    contacts = getattr(env, "hand_contacts", None)
    if callable(contacts):
        c = np.asarray(contacts(), dtype=bool).reshape(-1)
        row.update({"hand_contact" if a == 0 else f"hand_contact_arm{a}": bool(v) for a, v in enumerate(c)})
    speed = getattr(env, "object_speed", None)
    if callable(speed):
        row["obj_speed"] = float(speed())
    for k, p in enumerate(() if pose is None else pose):
        row.update({f"{'obj' if k == 0 else f'obj{k}'}_q{a}": p[3 + i] for i, a in enumerate(QUATERNION)})
    return row


def _has_stages(env) -> bool:
    from tacit_pipeline.sim.stages import TASK_STAGES

    return getattr(env, "task", None) in TASK_STAGES and all(
        callable(getattr(env, m, None)) for m in ("object_poses", "hand_contacts", "object_speed"))


def log_objects(log: pd.DataFrame) -> np.ndarray:
    """(T, K, 7) object poses of one trial's log rows (step order): ``obj_x/y/z`` + ``obj_qw/qx/qy/qz``, then
    ``obj1_*`` when the log has a second object."""
    prefixes = ["obj"] + (["obj1"] if "obj1_x" in log else [])
    cols = [f"{p}_{a}" for p in prefixes for a in AXES + tuple(f"q{q}" for q in QUATERNION)]
    missing = [c for c in cols if c not in log]
    if missing:
        raise ValueError(f"trial log: column '{missing[0]}': missing (expected the object poses the stage rules read)")
    return log[cols].to_numpy(dtype=np.float64).reshape(len(log), len(prefixes), 7)


def log_stage_columns(task: str, log: pd.DataFrame, task_config, basket_xy=None) -> dict[str, np.ndarray]:
    """``stage_columns`` of one trial from its log rows alone (step order): the object poses (``log_objects``),
    the hand contacts ``hand_contact`` [``hand_contact_arm1``], ``tactile_now`` and ``obj_speed``; handover
    also takes the reset's ``basket_xy``."""
    cols = ["hand_contact"] + (["hand_contact_arm1"] if task in BIMANUAL_TASKS else [])
    cols += ["tactile_now", "obj_speed"] if task in SINGLE_TASKS else []
    missing = [c for c in cols if c not in log]
    if missing:
        raise ValueError(f"trial log ({task}): column '{missing[0]}': missing (expected the per-step truth the stage "
                         "rules read)")
    contacts = log[cols[:2 if task in BIMANUAL_TASKS else 1]].to_numpy(dtype=bool)
    extra = ({"tactile": log["tactile_now"].to_numpy(dtype=bool), "speeds": log["obj_speed"].to_numpy(dtype=float)}
             if task in SINGLE_TASKS else {})
    return stage_columns(task, log_objects(log), task_config, contacts=contacts,
                         basket_xy=basket_xy if task in BIMANUAL_TASKS else None, **extra)


def stage_columns(task: str, objects: np.ndarray, task_config, contacts=None,
                  basket_xy=None, tactile=None, speeds=None) -> dict[str, np.ndarray]:
    """Per-step ``stage_<name>`` flags (T,) of a trajectory ``objects`` (T, K, 7): True from the first
    step ``t`` where ``sim.stages.stage_metrics(task, objects[: t + 1], task_config)[name]`` holds (handover:
    with ``contacts[: t + 1]``, the per-step per-hand jug contacts (T, 2), and the reset's ``basket_xy``). The
    stage metrics are "reached at some frame" measures (a longer prefix never un-reaches one), so the first
    step is found by bisection over prefixes (O(T log T), not a metric call per step). Ball and peg
    (``sim.stages.stage_frames``, with ``contacts`` (T,) or (T, 1), ``tactile`` (T,) and ``speeds`` (T,)) give
    their per-step flags directly."""
    from tacit_pipeline.sim.stages import stage_frames, stage_metrics

    if task in SINGLE_TASKS:
        flags = stage_frames(task, objects, task_config, contacts=contacts, tactile=tactile, speeds=speeds)
        return {f"stage_{k}": v for k, v in flags.items()}
    o = np.asarray(objects, dtype=np.float64)
    T = o.shape[0]
    c = None if contacts is None else np.asarray(contacts, dtype=bool)

    def metrics(n: int) -> dict[str, bool]:
        if c is None:
            return stage_metrics(task, o[:n], task_config)
        return stage_metrics(task, o[:n], task_config, contacts=c[:n], basket_xy=basket_xy)

    final = metrics(T)
    out = {}
    for name, reached in final.items():
        col = np.zeros(T, dtype=bool)
        if reached:
            lo, hi = 0, T - 1  # the first prefix end where the stage holds lies in [lo, hi]
            while lo < hi:
                mid = (lo + hi) // 2
                if metrics(mid + 1)[name]:
                    hi = mid
                else:
                    lo = mid + 1
            col[lo:] = True
        out[f"stage_{name}"] = col
    return out


def _attention(out: dict) -> dict:
    row = {}
    for key, name in (("attention_centroid", "centroid"), ("attention_peak", "peak")):
        v = _numpy(out[key]).reshape(-1, 3)[0] if key in out else np.full(3, np.nan)
        row.update({f"attn_{name}_{a}": float(v[i]) for i, a in enumerate(AXES)})
    return row


def _nan_attention() -> dict:
    return {f"attn_{n}_{a}": np.nan for n in ("centroid", "peak") for a in AXES}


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


class AttentionRecorder:
    """``on_step`` hook that keeps one replanning frame for the attention-before-touch figure
    (paper Fig. 5): the first frame at or after ``at_time`` seconds with attention weights
    and no tactile activation yet. ``example`` is then a dict for
    ``report.render.render_report(attention_example=...)``: ``rgb, intrinsics, extrinsic,
    camera_points (n_camera, 3), weights (n_camera,), object_position, centroid, peak, time``.
    Camera points are the first ``n_camera`` rows of ``obs["point_cloud"]`` (INTERFACES.md).

    Over several trials the example is the one their run order gives (a touch in a trial ends the search, as
    if the trials ran one after the other), whether they run in sequence or in lockstep: the rollout loops
    take a per-trial view (``for_trial``), and ``example`` reads the views in run order."""

    def __init__(self, env, n_camera: int, at_time: float, config: RolloutConfig = RolloutConfig()):
        self.env, self.n_camera, self.at_time, self.config = env, n_camera, at_time, config
        self._views: list[_AttentionView] = []
        self._direct: _AttentionView | None = None

    def for_trial(self, env) -> "_AttentionView":
        """The hook of one trial run in ``env`` (the next in run order)."""
        view = _AttentionView(self, env)
        self._views.append(view)
        return view

    def __call__(self, step: int, frame: dict, obs: dict, out: dict) -> None:
        if self._direct is None:  # called as a plain hook: one view for every frame it is given
            self._direct = self.for_trial(self.env)
        self._direct(step, frame, obs, out)

    @property
    def example(self) -> dict | None:
        for view in self._views:
            if view.example is not None:
                return view.example
            if view.touched:
                return None
        return None


class _AttentionView:
    """``AttentionRecorder``'s state for one trial: touched yet, and its example frame."""

    def __init__(self, owner: AttentionRecorder, env):
        self.owner, self.env = owner, env
        self.example: dict | None = None
        self.touched = False

    def __call__(self, step: int, frame: dict, obs: dict, out: dict) -> None:
        rec = self.owner
        self.touched = self.touched or tactile_now(frame, rec.config)
        if self.example is not None or self.touched or out is None or "attention_weights" not in out:
            return
        if float(frame["time"]) < rec.at_time:
            return
        calib = self.env.calibration()
        cloud = _numpy(obs["point_cloud"])
        n_camera = rec.n_camera
        self.example = {
            "rgb": np.asarray(frame["camera/rgb"]), "intrinsics": np.asarray(calib["intrinsics"]),
            "extrinsic": np.asarray(calib["extrinsic"]), "camera_points": cloud[: n_camera, :3].copy(),
            "weights": _numpy(out["attention_weights"]).reshape(-1, n_camera)[0].copy(),
            "object_position": np.asarray(self.env.object_position(), dtype=np.float64),
            "centroid": _numpy(out["attention_centroid"]).reshape(-1,
                                                                  3)[0].copy() if "attention_centroid" in out else None,
            "peak": _numpy(out["attention_peak"]).reshape(-1, 3)[0].copy() if "attention_peak" in out else None,
            "time": float(frame["time"]), "step": int(step),
        }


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
