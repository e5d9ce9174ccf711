"""Closed-loop diagnostics of the paper (§IV-D, Evaluation Protocol and Metrics; docs/evaluation.md): the per-trial
metrics.

Pure functions over arrays, plus thin wrappers over trial-log DataFrames (one row per
step, schema in ``docs/INTERFACES.md``). All positions are metres in the robot base
frame; times are seconds measured from the first logged frame of each trial.

Metrics (one function each):

* ``reach``: palm origin within 150 mm (3-D) of the object during the first 12 s.
* ``min_fingertip_distance``: minimum fingertip-centre to object distance over the first
  12 s and the three sensed fingertips.
* ``failure_phase``: success / pre-arrival / post-arrival.
* ``closest_approach``: palm at the minimum 3-D distance to the object's located start position o_j (the
  per-placement median of the first-frame object position) over the whole rollout.
* ``attention_error``: object-to-attention-centroid and object-to-peak distances on the
  frames of the first 9 s strictly before the first tactile activation.

``summarise_trials`` turns a per-step log into one row per trial (these metrics, the stages reached, and the
failure category of ``evaluation.failures``); ``attention_error_summary`` pools the attention errors per
checkpoint. Beside this module: ``evaluation.slopes`` (the tracking slope with its placement bootstrap),
``evaluation.failures`` (the paper's failure categories from the stages) and ``evaluation.statistics`` (the
Wilson interval and Fisher exact test of the counts). ``EvalConfig`` holds the parameters of all four.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.evaluation.failures import failure_category, last_stage
from tacit_pipeline.sim.stages import displaced_frames, grasp_frames
from tacit_pipeline.sim.task_config import TaskConfig

AXES = ("x", "y", "z")
TIP_COUNT = 3


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation parameters (paper §IV-D; "ours" where the paper leaves a value open)."""

    reach_radius: float = 0.150  # m, 3-D grasp-approach region (paper)
    reach_window: float = 12.0  # s, reach / fingertip-distance window (paper)
    horizon: float = PROTOCOL.horizon_s  # s, horizon of trial logs that do not record their own ``horizon_s``
    attention_window: float = 9.0  # s, attention-localisation window (paper)
    success_hold: int = TaskConfig.success_hold_steps  # consecutive steps the endpoint criterion must hold (paper)
    moved_threshold: float = TaskConfig.moved_threshold  # m, object counted as moved (ours; Table VI "peg moved")
    n_resamples: int = 10000  # cluster-bootstrap resamples (ours)
    confidence: float = 0.95  # bootstrap interval level (paper)
    count_confidence: float = 0.95  # level of the Wilson score interval given with every count (ours)
    seed: int = 0  # bootstrap RNG seed (ours)
    slope_axes: tuple[str, ...] = ("x", "y")  # horizontal axes of the tracking slope (paper)


# --------------------------------------------------------------------------- helpers


def _as_time(time, name: str = "time") -> np.ndarray:
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"field '{name}': expected a non-empty (T,) array, got shape {t.shape}")
    return t - t[0]


def _as_points(x, n: int, name: str) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.shape != (n, 3):
        raise ValueError(f"field '{name}': expected shape ({n}, 3), got {p.shape}")
    return p


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


# --------------------------------------------------------------------------- per-trial metrics


def reach(time, palm, obj, config: EvalConfig = EvalConfig()) -> bool:
    """Reach (paper §IV-D): palm origin within ``reach_radius`` (3-D) of the object at some
    frame of the first ``reach_window`` seconds.

    Args: ``time (T,)`` s, ``palm (T,3)`` m, ``obj (T,3)`` m. Time is taken relative to the
    first frame; frames with ``t <= reach_window`` count, and "within" is ``d <= radius``.
    """
    t = _as_time(time)
    d = _distance(_as_points(palm, t.size, "palm"), _as_points(obj, t.size, "obj"))
    return bool(np.any(d[t <= config.reach_window] <= config.reach_radius))


def min_fingertip_distance(time, tips, obj, config: EvalConfig = EvalConfig()) -> float:
    """Minimum fingertip distance (paper §IV-D): minimum over the frames of the first
    ``reach_window`` seconds and the three sensed fingertips of the fingertip-centre to
    object-centre distance.

    Args: ``time (T,)``, ``tips (T,3,3)`` (frame, sensed tip, xyz), ``obj (T,3)``. Returns m.
    """
    t = _as_time(time)
    tp = np.asarray(tips, dtype=np.float64)
    if tp.shape != (t.size, TIP_COUNT, 3):
        raise ValueError(f"field 'tips': expected shape ({t.size}, {TIP_COUNT}, 3), got {tp.shape}")
    o = _as_points(obj, t.size, "obj")
    d = _distance(tp, o[:, None, :])[t <= config.reach_window]
    if d.size == 0:
        raise ValueError(f"field 'time': expected at least one frame within the first {config.reach_window} s")
    return float(np.min(d))


def failure_phase(reached: bool, success: bool) -> str:
    """Failure phase (paper §IV-D/§V-A): ``"success"``; else ``"pre-arrival"`` when the
    trial never reached the object, ``"post-arrival"`` when it reached but failed."""
    if success:
        return "success"
    return "post-arrival" if reached else "pre-arrival"


APPROACH_RULE = "located_start"  # the summaries' ``approach_rule``: q_j against o_j, not the moving object
APPROACH_RULE_COLUMN = "approach_rule"


def closest_approach_index(palm, located) -> int:
    """Index of the frame at which the palm is closest (3-D) to the object's located start position
    ``located`` (3,) over the whole rollout (paper §IV-D: q_j, "the palm at closest approach", with o_j the
    evaluator's geometric location of the object per placement, before it moves). Against the simulated object
    of each frame instead, a carried object would pick a frame of carrying, far from where it was located."""
    p = np.asarray(palm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"field 'palm': expected a non-empty (T, 3) array, got {p.shape}")
    o = np.asarray(located, dtype=np.float64)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise ValueError(f"field 'located': expected a finite (3,) object position, got {o.shape}")
    return int(np.argmin(_distance(p, o[None, :])))


def closest_approach(palm, located) -> np.ndarray:
    """Palm at closest approach q_j (paper §IV-D, Eq. 5): the palm position (3,) at the frame of minimum 3-D
    distance to the located object position o_j (``located`` (3,)) over the whole rollout. ``palm (T,3)``."""
    return np.asarray(palm, dtype=np.float64)[closest_approach_index(palm, located)].copy()


def located_positions(df: pd.DataFrame) -> pd.DataFrame:
    """o_j of every trial's placement (paper §IV-D): the per-placement median of the first-frame object position
    (x, y, z) over the trials of one task / split / policy / seed / placement; one row per trial (the trial keys,
    ``lx, ly, lz``). The simulator knows each trial's object exactly; the median is the paper's evaluator (a
    geometric detector per placement, robust to occlusion), so a trial's own start jitter stays in its error."""
    keys = trial_keys(df)
    first = df.sort_values(keys + ["step"]).groupby(keys, sort=True).head(1)
    med_keys = [k for k in keys if k != "trial"] + ["placement"]
    cols = {f"obj_{a}": f"l{a}" for a in AXES}
    med = first.groupby(med_keys)[list(cols)].transform("median").rename(columns=cols)
    return pd.concat([first[keys].reset_index(drop=True), med.reset_index(drop=True)], axis=1)


def moved_frames(obj, config: EvalConfig = EvalConfig()) -> np.ndarray:
    """Per frame (T,) bool: the 3-D displacement of the object from its first logged position
    exceeds ``moved_threshold`` in that frame (the stage rules' ``sim.stages.displaced_frames``). ``obj (T,3)``."""
    return displaced_frames(obj, config.moved_threshold)


def object_moved(obj, config: EvalConfig = EvalConfig()) -> bool:
    """Object moved (ours, Table VI "peg moved"): the 3-D displacement of the object from
    its first logged position exceeds ``moved_threshold`` at some frame (``moved_frames``). ``obj (T,3)``."""
    return bool(moved_frames(obj, config).any())


def held_success(criterion, config: EvalConfig = EvalConfig()) -> bool:
    """Simulation success (paper §IV-D): the endpoint criterion (T,) bool holds for
    ``success_hold`` consecutive steps."""
    c = np.asarray(criterion, dtype=bool)
    run = 0
    for ok in c:
        run = run + 1 if ok else 0
        if run >= config.success_hold:
            return True
    return False


def first_activation_index(tactile_active) -> int | None:
    """Index of the first frame with any active taxel (None if none). Works for both the
    per-step flag and the cumulative "activation seen" flag of the trial log."""
    a = np.asarray(tactile_active, dtype=bool)
    hits = np.flatnonzero(a)
    return int(hits[0]) if hits.size else None


def attention_frames(time, tactile_active, config: EvalConfig = EvalConfig()) -> np.ndarray:
    """Boolean mask (T,) of the frames kept for attention localisation (paper §IV-D): frames
    of the first ``attention_window`` seconds (``t <= window``) and strictly before the first
    tactile activation (any taxel depth below the activation depth)."""
    t = _as_time(time)
    a = np.asarray(tactile_active, dtype=bool)
    if a.shape != t.shape:
        raise ValueError(f"field 'tactile_active': expected shape {t.shape}, got {a.shape}")
    keep = t <= config.attention_window
    first = first_activation_index(a)
    if first is not None:
        keep[first:] = False
    return keep


def attention_error(time, obj, centroid, peak, tactile_active,
                    config: EvalConfig = EvalConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Attention localisation error (paper §IV-D): per kept frame, the 3-D distance from
    the object to the attention centroid p̄ (XYZ) and to the highest-weight camera point.

    Args: ``time (T,)``, ``obj (T,3)``, ``centroid (T,3)``, ``peak (T,3)``,
    ``tactile_active (T,)`` bool. Frames are those of ``attention_frames``; frames where the
    policy produced no attention (NaN rows, e.g. between replanning calls) are dropped.
    Returns ``(centroid_errors (F,), peak_errors (F,))`` in metres.
    """
    t = np.asarray(time)
    n = t.shape[0] if t.ndim == 1 else -1
    keep = attention_frames(time, tactile_active, config)
    o = _as_points(obj, n, "obj")
    c = _as_points(centroid, n, "centroid")
    p = _as_points(peak, n, "peak")
    keep &= np.isfinite(c).all(axis=1) & np.isfinite(p).all(axis=1)
    return _distance(c[keep], o[keep]), _distance(p[keep], o[keep])


# --------------------------------------------------------------------------- trial logs

POSITION_GROUPS = ("palm", "obj", "tip0", "tip1", "tip2")
REQUIRED = ("task", "policy", "seed", "trial", "placement", "step", "time", "tactile_active", "success",
            *(f"{g}_{a}" for g in POSITION_GROUPS for a in AXES))
ATTENTION_COLUMNS = tuple(f"attn_{k}_{a}" for k in ("centroid", "peak") for a in AXES)
OPTIONAL_KEYS = ("split", "session")

STAGE_PREFIX = "stage_"  # per-step stage flags of a multi-stage task's log (e.g. stage_cube1_stack)
TIME_PREFIX = "t_"  # the summary's first-reached time of each stage (e.g. t_cube1_stack, s; NaN if never)


def _check_columns(df: pd.DataFrame, columns, what: str = "trial log") -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what}: column '{missing[0]}': missing (expected the INTERFACES.md trial-log schema)")


def trial_keys(df: pd.DataFrame) -> list[str]:
    """Columns that identify one trial: task, [split], policy, seed, trial."""
    keys = ["task", "split", "policy", "seed", "trial"]
    return [k for k in keys if k in df.columns]


def group_keys(df: pd.DataFrame) -> list[str]:
    """Columns that identify one evaluated checkpoint: task, [split], policy, seed."""
    return [k for k in trial_keys(df) if k != "trial"]


def _xyz(g: pd.DataFrame, prefix: str) -> np.ndarray:
    return g[[f"{prefix}_{a}" for a in AXES]].to_numpy(dtype=np.float64)


def summarise_trials(df: pd.DataFrame, config: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Per-trial metrics from a per-step trial log (paper §IV-D).

    One row per trial with the trial keys and placement/session plus: ``reach``,
    ``min_tip_distance`` (m), ``success``, ``phase``, ``moved``, ``q_x, q_y`` (palm at closest
    approach to o_j, ``located_positions``), ``off_x, off_y`` (q minus o_j), ``approach_rule``
    (``APPROACH_RULE``: which closest approach a stored summary holds), ``obj0_x, obj0_y``
    (object at the first frame), ``o_x, o_y`` (per-placement median of ``obj0`` over the trials
    of the same task/split/policy/seed/placement), ``first_activation_time`` (s, NaN if none),
    ``duration`` (s) and ``n_steps``. Frames after the trial's horizon (its ``horizon_s``
    column, written by the rollout; ``config.horizon`` for logs without one) are ignored;
    ``success`` is the trial-level flag of the log. ``eval_seed`` is carried when the log has it,
    and every ``stage_<name>`` column becomes a per-trial flag (reached at any step within the horizon) and a
    first-reached time ``t_<name>`` (s from the first frame, NaN if never). ``held_at_end`` (a hand still
    holding an object at the last frame; None without contact columns), ``last_stage`` (``failures.last_stage``:
    the furthest stage of the task's chain reached, ``"none"``, or None without the stage columns) and
    ``failure`` (``failures.failure_category``) complete each row.
    """
    _check_columns(df, REQUIRED)
    if df.empty:
        raise ValueError("trial log: expected at least one row, got none")
    keys = trial_keys(df)
    located = located_positions(df).set_index(keys)
    rows, o_rows = [], []
    for key, g in df.sort_values(keys + ["step"]).groupby(keys, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        o = located.loc[key if len(keys) > 1 else key[0], [f"l{a}" for a in AXES]].to_numpy(dtype=np.float64)
        o_rows.append(o)
        try:
            rows.append(_summarise_one(g, dict(zip(keys, key)), config, o))
        except ValueError as exc:
            raise ValueError(f"trial {dict(zip(keys, key))}: {exc}") from None
    out = pd.DataFrame(rows)
    if "held_at_end" in out:  # True / False, or missing without contact columns: a nullable bool column
        out["held_at_end"] = out["held_at_end"].astype("boolean")
    if "last_stage" in out:  # a stage name, or missing (NaN) when no stage was reached
        out["last_stage"] = out["last_stage"].astype("str")
    for i, a in enumerate(("x", "y")):  # o_j: the located position the closest approach was taken against
        out[f"o_{a}"] = [o[i] for o in o_rows]
    return out


def _summarise_one(g: pd.DataFrame, row: dict, config: EvalConfig, located: np.ndarray) -> dict:
    """Metrics of one trial's rows (sorted by step), ``located`` its placement's o_j (x, y, z); see
    ``summarise_trials``."""
    t_all = g["time"].to_numpy(dtype=np.float64)
    horizon = float(g["horizon_s"].iloc[0]) if "horizon_s" in g else config.horizon
    g = g[t_all - t_all[0] <= horizon + 1e-9]  # the rollout's own horizon
    t = g["time"].to_numpy(dtype=np.float64)
    palm, obj = _xyz(g, "palm"), _xyz(g, "obj")
    tips = np.stack([_xyz(g, f"tip{i}") for i in range(TIP_COUNT)], axis=1)
    r = reach(t, palm, obj, config)
    s = bool(g["success"].any())
    k = closest_approach_index(palm, located)
    first = first_activation_index(g["tactile_active"].to_numpy(dtype=bool))
    row.update(
        placement=g["placement"].iloc[0],
        session=g["session"].iloc[0] if "session" in g else 0,
        reach=r, min_tip_distance=min_fingertip_distance(t, tips, obj, config), success=s,
        phase=failure_phase(r, s), moved=object_moved(obj, config),
        q_x=palm[k, 0], q_y=palm[k, 1], off_x=palm[k, 0] - located[0], off_y=palm[k, 1] - located[1],
        **{APPROACH_RULE_COLUMN: APPROACH_RULE},
        obj0_x=obj[0, 0], obj0_y=obj[0, 1],
        first_activation_time=(t[first] - t[0]) if first is not None else np.nan,
        duration=t[-1] - t[0], n_steps=len(g),
    )
    if "eval_seed" in g:
        row["eval_seed"] = int(g["eval_seed"].iloc[0])
    stages = {}
    # a stage reached at any step (Table V); a column empty in this trial's rows (logs of several tasks or code
    # versions concatenated) is a stage its log does not carry, never a stage reached
    for c in (c for c in g.columns if c.startswith(STAGE_PREFIX) and g[c].notna().all()):
        name = c[len(STAGE_PREFIX):]
        hit = first_activation_index(g[c].to_numpy(dtype=bool))
        stages[name] = row[c] = hit is not None
        row[f"{TIME_PREFIX}{name}"] = (t[hit] - t[0]) if hit is not None else np.nan  # first reached, s
    held = held_at_end(g)
    task = str(row.get("task"))
    row.update(held_at_end=held, last_stage=last_stage(task, stages),
               failure=failure_category(task, r, s, stages, held))
    return row


def held_at_end(g: pd.DataFrame) -> bool | None:
    """Whether a hand still holds an object at a trial's last logged frame: ``sim.stages.grasp_frames`` there (a
    hand contact, ``hand_contact`` or ``hand_contact_arm1``, with an object's centre over ``grasp_rise`` above
    its first-frame height). None for a log without the contact columns."""
    contacts = [c for c in ("hand_contact", "hand_contact_arm1") if c in g.columns and g[c].notna().all()]
    if not contacts:
        return None
    heights = g[[c for c in ("obj_z", "obj1_z") if c in g.columns]].to_numpy(dtype=np.float64)
    return bool(grasp_frames(heights, g[contacts].to_numpy(dtype=bool), TaskConfig())[-1])


ATTENTION_FRAME_FIELDS = ("trial", "time", "centroid_err", "peak_err")  # one kept frame (s, m, m)


def attention_frame_errors(df: pd.DataFrame, config: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Attention localisation per kept frame (paper §IV-D): every frame of ``attention_frames`` (first
    ``attention_window`` s, before the first tactile activation) of every trial with attention outputs (NaN rows
    dropped, as ``attention_error``), one row each: the checkpoint's keys (task, [split], policy, seed), then
    ``trial``, ``time`` (s, as logged), ``centroid_err`` and ``peak_err`` (m). What ``attention_error_summary``
    pools, and what a stored trial summary keeps of the per-step log (``trial_store``'s ``attention.csv``)."""
    _check_columns(df, REQUIRED + ATTENTION_COLUMNS)
    tk, gk = trial_keys(df), group_keys(df)
    parts = []
    for key, g in df.sort_values(tk + ["step"]).groupby(tk, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        t, active = g["time"].to_numpy(dtype=np.float64), g["tactile_active"].to_numpy(dtype=bool)
        c, p = _xyz(g, "attn_centroid"), _xyz(g, "attn_peak")
        ce, pe = attention_error(t, _xyz(g, "obj"), c, p, active, config)
        if not ce.size:
            continue
        keep = attention_frames(t, active, config) & np.isfinite(c).all(axis=1) & np.isfinite(p).all(axis=1)
        parts.append(pd.DataFrame({**dict(zip(tk, key)), "time": t[keep], "centroid_err": ce,
                                   "peak_err": pe}))
    cols = gk + list(ATTENTION_FRAME_FIELDS)
    return pd.concat(parts, ignore_index=True)[cols] if parts else pd.DataFrame(columns=cols)


def attention_summary_from_frames(frames: pd.DataFrame) -> pd.DataFrame:
    """The framewise medians (paper §V-A) of the kept frames of ``attention_frame_errors`` (from a per-step log or
    from a stored summary's frames), pooled per checkpoint (task, [split], policy, seed): ``centroid_median,
    peak_median`` (m), ``n_frames``, ``n_trials`` (trials with at least one kept frame)."""
    gk = [k for k in ("task", "split", "policy", "seed") if k in frames.columns]
    rows = []
    for key, g in (frames.groupby(gk, sort=True) if len(frames) else []):
        key = key if isinstance(key, tuple) else (key,)
        rows.append(dict(zip(gk, key), centroid_median=float(np.median(g["centroid_err"].to_numpy(np.float64))),
                         peak_median=float(np.median(g["peak_err"].to_numpy(np.float64))), n_frames=int(len(g)),
                         n_trials=int(g["trial"].nunique())))
    return pd.DataFrame(rows, columns=gk + ["centroid_median", "peak_median", "n_frames", "n_trials"])


def attention_error_summary(df: pd.DataFrame, config: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Attention localisation (paper §IV-D/§V-A): framewise medians per checkpoint.

    Pools the kept frames (``attention_frame_errors``) of all trials of each (task, [split], policy,
    seed) and returns ``centroid_median, peak_median`` (m), ``n_frames``, ``n_trials``
    (``attention_summary_from_frames``). Checkpoints without attention outputs (all NaN) are omitted.
    """
    out = attention_summary_from_frames(attention_frame_errors(df, config))
    return out[group_keys(df) + ["centroid_median", "peak_median", "n_frames", "n_trials"]]
