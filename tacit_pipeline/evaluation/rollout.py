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
task has stage metrics (``sim.tasks.stage_metrics``: ball, peg, fruit, cube, peg_grid, handover): one bool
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

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class RolloutConfig:
    """Closed-loop protocol (paper §IV-C, §IV-D; "ours" where the paper leaves it open)."""

    horizon_s: float = PROTOCOL.horizon_s  # policy-execution horizon (paper)
    fps: float = 20.0  # control rate (paper: hardware 20 Hz)
    # executed actions per policy call before replanning; None: the policy's own (its ``n_action_steps``
    # attribute; closed-loop evaluation passes the checkpoint's)
    n_action_steps: int | None = None
    placements: tuple[int, ...] = (0, 1, 2, 3, 4)  # evaluated placement regions (paper: five)
    trials_per_placement: int = 2  # per session (paper)
    session_seeds: tuple[int, ...] = (0, 1, 42)  # one per session (paper's evaluation seeds)
    active_depth: float = PROTOCOL.active_depth  # m, taxel activation depth (closed loop: the checkpoint's)
    sensed_tips: tuple[int, ...] = (0, 1, 2)  # fingertip_poses rows of thumb, index, middle
    stop_on_success: bool = True  # end the trial once success is decided (ours)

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
    from tacit_pipeline.sim.tasks import TASK_STAGES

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
    from tacit_pipeline.sim.tasks import BIMANUAL_TASKS, SINGLE_TASKS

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
    step ``t`` where ``sim.tasks.stage_metrics(task, objects[: t + 1], task_config)[name]`` holds (handover:
    with ``contacts[: t + 1]``, the per-step per-hand jug contacts (T, 2), and the reset's ``basket_xy``). The
    stage metrics are "reached at some frame" measures (a longer prefix never un-reaches one), so the first
    step is found by bisection over prefixes (O(T log T), not a metric call per step). Ball and peg
    (``sim.tasks.stage_frames``, with ``contacts`` (T,) or (T, 1), ``tactile`` (T,) and ``speeds`` (T,)) give
    their per-step flags directly."""
    from tacit_pipeline.sim.tasks import SINGLE_TASKS, stage_frames, stage_metrics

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


def run_trial(env, policy: Callable, obs_builder: Callable, placement: int, seed: int,
              meta: dict | None = None, config: RolloutConfig = RolloutConfig(),
              on_step: Callable | None = None) -> pd.DataFrame:
    """Run one closed-loop trial and return its trial log (paper §IV-D).

    Args: ``env`` (SimEnv-like), ``policy(obs_batch) -> dict``, ``obs_builder(frame, calib)
    -> dict``, ``placement`` passed to ``env.reset``, ``seed`` the env reset seed (placement
    jitter) and the noise-generator seed, ``meta`` constant columns (``task, policy, seed``
    = training seed, ``trial, session``, optional ``split``), ``on_step(step, frame, obs,
    out)`` an optional hook called on every logged frame, with the policy input and output
    on replanning frames and ``None, None`` elsewhere (e.g. ``AttentionRecorder``).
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
    calib = env.calibration()
    gen = torch.Generator().manual_seed(int(seed))
    pass_gen = _accepts_generator(policy)
    if callable(getattr(policy, "reset", None)):
        policy.reset()

    rows: list[dict] = []
    seen = False
    success = False
    with torch.random.fork_rng(devices=[]), torch.inference_mode():
        if not pass_gen:
            torch.manual_seed(int(seed))
        frame = env.reset(placement, int(seed))
        chunk: np.ndarray | None = None
        used = 0
        for step in range(config.n_steps + 1):
            row = _frame_row(frame, np.asarray(env.object_position(), dtype=np.float64), config)
            pose = _object_poses(env)
            if pose is not None and len(pose) > 1:
                row.update({f"obj1_{a}": pose[1, i] for i, a in enumerate(AXES)})
            row.update(_truth_row(env, pose))
            now = tactile_now(frame, config)
            seen = seen or now
            row.update(step=step, tactile_now=now, tactile_active=seen)
            last = step == config.n_steps or (config.stop_on_success and success)
            if not last and (chunk is None or used >= config.n_action_steps):
                obs = obs_builder(frame, calib)
                out = policy(_to_batch(obs), generator=gen) if pass_gen else policy(_to_batch(obs))
                chunk = _numpy(out["action"])
                if chunk.ndim != 3 or chunk.shape[0] != 1 or chunk.shape[1] < config.n_action_steps:
                    raise ValueError(f"trial placement {placement}: field 'action': expected (1, >= "
                                     f"{config.n_action_steps}, D), got {chunk.shape}")
                used = 0
                row.update(replan=True, **_attention(out))
            else:
                obs = out = None
                row.update(replan=False, **_nan_attention())
            if on_step is not None:
                on_step(step, frame, obs, out)
            rows.append(row)
            if last:
                break
            frame = env.step(np.asarray(chunk[0, used], dtype=np.float64))
            used += 1
            success = success or bool(env.success())

    df = pd.DataFrame(rows)
    if _has_stages(env):  # from the logged rows alone (log_stage_columns)
        for name, col in log_stage_columns(env.task, df, env.config.task, basket_xy=env.basket_xy()).items():
            df[name] = col
    for k, v in meta.items():
        df[k] = v
    df["placement"] = placement
    df["reset_seed"] = int(seed)
    df["success"] = success
    df["horizon_s"] = float(config.horizon_s)  # the trial's own horizon: the summary trims the log there
    lead = [c for c in ("task", "split", "policy", "seed", "trial", "placement", "session") if c in df]
    return df[lead + [c for c in df.columns if c not in lead]]


class AttentionRecorder:
    """``on_step`` hook that keeps one replanning frame for the attention-before-touch figure
    (paper Fig. 5): the first frame at or after ``at_time`` seconds with attention weights
    and no tactile activation yet. ``example`` is then a dict for
    ``report.render.render_report(attention_example=...)``: ``rgb, intrinsics, extrinsic,
    camera_points (n_camera, 3), weights (n_camera,), object_position, centroid, peak, time``.
    Camera points are the first ``n_camera`` rows of ``obs["point_cloud"]`` (INTERFACES.md)."""

    def __init__(self, env, n_camera: int, at_time: float, config: RolloutConfig = RolloutConfig()):
        self.env, self.n_camera, self.at_time, self.config = env, n_camera, at_time, config
        self.example: dict | None = None
        self._touched = False

    def __call__(self, step: int, frame: dict, obs: dict, out: dict) -> None:
        self._touched = self._touched or tactile_now(frame, self.config)
        if self.example is not None or self._touched or out is None or "attention_weights" not in out:
            return
        if float(frame["time"]) < self.at_time:
            return
        calib = self.env.calibration()
        cloud = _numpy(obs["point_cloud"])
        self.example = {
            "rgb": np.asarray(frame["camera/rgb"]), "intrinsics": np.asarray(calib["intrinsics"]),
            "extrinsic": np.asarray(calib["extrinsic"]), "camera_points": cloud[: self.n_camera, :3].copy(),
            "weights": _numpy(out["attention_weights"]).reshape(-1, self.n_camera)[0].copy(),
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

    ``env_factory()`` builds one env per session (``reset`` re-initialises it per trial);
    the per-trial reset and noise seeds come from ``trial_seed(session_seed, placement
    index, rep)``. ``trial`` numbers trials 0..N-1 in run order. ``progress(done, total,
    info)`` is called after each trial with ``info`` = trial keys, ``success``, ``wall_s`` (seconds
    the trial took) and ``log`` (its trial log).
    """
    meta = dict(meta or {})
    total = len(config.session_seeds) * len(config.placements) * config.trials_per_placement
    logs, done = [], 0
    for session, sseed in enumerate(config.session_seeds):
        env = env_factory()
        for pi, placement in enumerate(config.placements):
            for rep in range(config.trials_per_placement):
                m = dict(meta, trial=done, session=session, eval_seed=int(sseed))
                t0 = time.perf_counter()
                df = run_trial(env, policy, obs_builder, placement, trial_seed(sseed, pi, rep), m,
                               config, on_step=on_step)
                logs.append(df)
                done += 1
                if progress is not None:
                    progress(done, total, dict(m, placement=placement, success=bool(df["success"].iloc[0]),
                                               wall_s=time.perf_counter() - t0, log=df))
        close = getattr(env, "close", None)
        if callable(close):
            close()
    return pd.concat(logs, ignore_index=True)


def write_parquet_atomic(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Write ``df`` to ``path`` as Parquet (pyarrow) via a temporary file and an atomic rename."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tacit_pipeline.common.atomic import atomic_path

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
    return Path(path)
