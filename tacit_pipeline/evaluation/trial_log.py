"""The per-step trial log of a closed-loop rollout (§IV-D): the columns of one logged frame (poses, simulator
truth for the stage rules, tactile activation, attention on replanning frames) and the ``stage_<name>`` columns
computed from a trial's logged rows alone. The columns are listed in ``rollout``'s docstring and
``docs/INTERFACES.md``."""
from __future__ import annotations

import numpy as np
import pandas as pd
import torch

from tacit_pipeline.evaluation.rollout_config import RolloutConfig
from tacit_pipeline.sim.families import BIMANUAL_TASKS, SINGLE_TASKS

AXES = ("x", "y", "z")


def _numpy(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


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
