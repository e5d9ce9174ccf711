"""The paper's tables and figures, rendered from our own closed-loop runs (§IV-C, §V).

``render_report(trials_df, coverage, out_dir)`` writes Markdown + CSV + PNG into
``out_dir`` (each file written to a temporary name and renamed into place) and returns
``{"markdown": str, "files": [paths]}``. Inputs:

* ``trials_df``: the per-step trial log of ``rollout.run_trials`` (INTERFACES.md schema),
  all tasks / policies / training seeds concatenated; an optional ``split`` column marks
  ``"primary"`` and ``"heldout"`` runs (no column: everything is primary).
* ``coverage``: label-coverage statistics per task from the label chain, a DataFrame (task
  as index or column) or a ``{task: {column: value}}`` dict with columns ``events,
  events_per_demo, retained, total, percent, demos_covered, peak_below_eta``, or a dict
  ``task -> coverage.label_coverage(...)`` (its column names are accepted); or None.
* ``attention_example`` (optional): one replanning frame of one rollout for the attention
  figure: ``rgb, intrinsics, extrinsic, camera_points, weights, object_position`` and
  optionally ``centroid, peak, time``.

Tables: II (reach and success), per task a stage table (each stage's count with its Wilson
95 % interval and TACIT's two-sided Fisher exact p against each baseline; primary, and held-out
where run), III (tracking slopes with intervals), VI (three-seed controls, counts ordered by
seed; and by seed with intervals and Fisher p), held-out interaction, IV and V (the simulation
benchmark: success per evaluation seed, held-out stage metrics), approach diagnostics (minimum
fingertip distance, failure phases), per task a failure table (failed trials by the last stage
reached and by the paper's categories; primary, and held-out where run), attention
localisation, label coverage. A missing policy, seed or task renders as "—". The stage rules,
categories and statistics are described in ``docs/evaluation.md``. Figures: mean palm-to-object distance over time with
one-standard-error shading, the 150 mm line and the 12 s line; horizontal palm offsets at
closest approach with 150 / 300 mm rings; attention before touch on one rollout; label
coverage.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np
import pandas as pd

from tacit_pipeline.common.atomic import atomic_write_bytes
from tacit_pipeline.common.figures import figure_png, plot_attention_overlay, project_points  # noqa: F401  (re-exported)
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.failures import FAILURE_CATEGORIES
from tacit_pipeline.evaluation.metrics import EvalConfig
from tacit_pipeline.evaluation.slopes import tracking_slopes
from tacit_pipeline.evaluation.statistics import fisher_exact_p, wilson_interval

MISSING = "—"
POLICY_LABELS = {
    "a1_dp3": "A1 DP3",
    "a2_vt_fusion": "A2 3D VT fusion",
    "a2_5_attention_unsupervised": "A2.5",
    "tacit_contact": "TACIT-contact",
    "tacit": "TACIT",
    "tacit_oracle": "TACIT oracle (true object position)",
}
MEASURE_LABELS = {("ball", "success"): "placed", ("peg", "success"): "inserted",
                  "reach": "reached", "moved": "moved", "success": "success",
                  # stage metrics of the simulation benchmark (Table V): per-trial ``stage_*`` flags of the log
                  ("fruit", "stage_orange_lifted"): "orange lifted", ("fruit", "stage_lime_lifted"): "lime lifted",
                  ("cube", "stage_cube1_lift_or_stack"): "lift 1 or stack", ("cube", "stage_cube1_stack"): "stack 1",
                  ("cube", "stage_cube2_lift_or_stack"): "lift 2 or stack",
                  # ball and peg stages (sim.tasks.BALL_STAGES, PEG_STAGES), handover's and peg_grid's
                  "stage_touched": "touched", "stage_grasped": "grasped", "stage_lifted": "lifted",
                  "stage_over_basket": "over the basket", "stage_released_inside": "released inside",
                  "stage_placed": "placed", "stage_moved": "moved", "stage_above_hole": "above the hole",
                  "stage_inserted": "inserted", "stage_peg_moved": "peg moved", "stage_jug_lifted": "jug lifted",
                  "stage_transferred": "transferred", "stage_in_basket": "in basket"}
# the paper's failure categories (failures.failure_category) as the failure table heads them; "{done}" is the task's
# completion verb (TASK_DONE)
CATEGORY_LABELS = {"wrong_location": "Wrong location (pre-arrival)", "not_secured": "Reached, not secured",
                   "not_completed": "Secured, not {done}", "out_of_time_holding": "Out of time, still holding",
                   "unstaged": "Post-arrival, stages not logged"}
TASK_DONE = {"ball": "placed", "peg": "inserted", "peg_grid": "inserted", "fruit": "placed", "cube": "stacked",
             "handover": "placed"}
TASK_NAMES = {"peg_grid": "Peg grid"}  # a task's name at the head of a table row; others: the capitalised key
SIM_TASK_LABELS = {"fruit": "Fruit placement", "peg_grid": "Peg insertion", "cube": "Cube stack",
                   "handover": "Bimanual handover"}
COVERAGE_COLUMNS = ("events", "events_per_demo", "retained", "total", "percent", "demos_covered",
                    "peak_below_eta")


@dataclass(frozen=True)
class ReportConfig:
    """What the report shows (paper §IV-C/§V; our defaults where the paper is silent)."""

    tasks: tuple[str, ...] = ("ball", "peg")  # shown even when absent (as "—"); others appended
    primary_seed: int = 1  # the primary tables retain training seed 1 (paper §IV-C)
    seeds: tuple[int, ...] = (1, 2, 3)  # Table VI order
    main_policies: tuple[str, ...] = ("a1_dp3", "a2_vt_fusion", "tacit")
    control_policies: tuple[str, ...] = ("a2_vt_fusion", "a2_5_attention_unsupervised", "tacit_contact", "tacit")
    reference_policy: str = "tacit"  # held-out per-case comparison
    control_measures: tuple[tuple[str, tuple[str, ...]], ...] = (("peg", ("moved", "success")),
                                                                 ("ball", ("reach", "success")))
    default_measures: tuple[str, ...] = ("reach", "success")
    heldout_measures: tuple[str, ...] = ("reach", "moved", "success")
    # the simulation benchmark (§IV "Simulation", Tables IV and V): its tasks in the paper's row order, the
    # evaluation seeds whose success rates Table IV averages, and the held-out stage metrics of Table V
    sim_tasks: tuple[str, ...] = ("fruit", "peg_grid", "cube", "handover")
    eval_seeds: tuple[int, ...] = (0, 1, 42)
    sim_stage_measures: tuple[tuple[str, tuple[str, ...]], ...] = (
        ("fruit", ("stage_orange_lifted", "stage_lime_lifted")),
        ("cube", ("stage_cube1_lift_or_stack", "stage_cube1_stack", "stage_cube2_lift_or_stack")),
        ("peg_grid", ("moved",)),
    )
    primary_split: str = "primary"
    heldout_split: str = "heldout"
    rings_m: tuple[float, ...] = (0.150, 0.300)  # offset-figure reference rings (paper Fig. 4b)
    dpi: int = 120
    # below this success rate for every policy of a task, the report calls its tables a smoke test (ours:
    # between the paper's baselines, 10-43 %, and TACIT, 67-73 %): policies that have not learned the task
    learned_success_rate: float = 0.5
    eval: EvalConfig = field(default_factory=EvalConfig)  # metric definitions


# --------------------------------------------------------------------------- data views


def _label(policy: str) -> str:
    return POLICY_LABELS.get(policy, policy)


def _tasks(df: pd.DataFrame, cfg: ReportConfig) -> list[str]:
    present = [] if df is None or df.empty or "task" not in df else sorted(map(str, df["task"].unique()))
    return list(cfg.tasks) + [t for t in present if t not in cfg.tasks]


def _split(s: pd.DataFrame, name: str, cfg: ReportConfig) -> pd.DataFrame:
    if s.empty:
        return s
    if "split" not in s.columns:
        return s if name == cfg.primary_split else s.iloc[0:0]
    return s[s["split"] == name]


def _summary(trials_df: pd.DataFrame | None, cfg: ReportConfig) -> pd.DataFrame:
    if trials_df is None or trials_df.empty:
        return pd.DataFrame(columns=["task", "policy", "seed", "trial", "placement", "reach", "success",
                                     "moved", "phase", "min_tip_distance", "off_x", "off_y"])
    return ev.summarise_trials(trials_df, cfg.eval)


def _cell(s: pd.DataFrame, task: str, policy: str, seed: int, measure: str) -> tuple[int, int] | None:
    g = s[(s["task"] == task) & (s["policy"] == policy) & (s["seed"] == seed)]
    if g.empty:
        return None
    return int(g[measure].astype(bool).sum()), int(len(g))


def _measures(task: str, cfg: ReportConfig) -> tuple[str, ...]:
    return dict(cfg.control_measures).get(task, cfg.default_measures)


def _task_name(task: str) -> str:
    return TASK_NAMES.get(task, task.capitalize())


def _measure_label(task: str, measure: str) -> str:
    return f"{_task_name(task)} {MEASURE_LABELS.get((task, measure), MEASURE_LABELS.get(measure, measure))}"


# --------------------------------------------------------------------------- tables


def table_reach_success(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table II (paper §V-A): reach and success counts "k/n" per policy (rows) and task,
    primary split, training seed ``primary_seed``."""
    s = _split(summary, cfg.primary_split, cfg)
    out = {}
    for task in _tasks(s, cfg):
        for m in ("reach", "success"):
            col = []
            for p in cfg.main_policies:
                c = _cell(s, task, p, cfg.primary_seed, m)
                col.append(MISSING if c is None else f"{c[0]}/{c[1]}")
            out[f"{_task_name(task)} {m}"] = col
    return pd.DataFrame(out, index=pd.Index([_label(p) for p in cfg.main_policies], name="Policy"))


def _fmt_slope(r) -> str:
    if r is None or not np.isfinite(r["beta"]):
        return MISSING
    return f"{r['beta']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"


def table_slopes(slopes: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table III (paper §V-A): tracking slope β with its 95 % placement-bootstrap interval,
    "β [low, high]", rows task/axis, columns policies (primary split, seed ``primary_seed``)."""
    s = _split(slopes, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _tasks(s, cfg):
        for axis in cfg.eval.slope_axes:
            row = []
            for p in cfg.main_policies:
                g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)
                      & (s["axis"] == axis)] if not s.empty else s
                row.append(_fmt_slope(None if g.empty else g.iloc[0]))
            rows.append(row)
            index.append(f"{task} {axis}")
    return pd.DataFrame(rows, index=pd.Index(index, name="Task / axis"),
                        columns=[_label(p) for p in cfg.main_policies])


def table_controls(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table VI (paper §V-C): counts per training seed ordered ``seeds`` ("a, b, c"), rows
    task measures "(/n)", columns the control policies; a missing seed is "—"."""
    s = _split(summary, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _tasks(s, cfg):
        for m in _measures(task, cfg):
            cells = {p: [_cell(s, task, p, seed, m) for seed in cfg.seeds] for p in cfg.control_policies}
            ns = [c[1] for cs in cells.values() for c in cs if c is not None]
            n = str(max(ns)) if ns else MISSING
            rows.append([", ".join(MISSING if c is None else str(c[0]) for c in cells[p])
                         for p in cfg.control_policies])
            index.append(f"{_measure_label(task, m)} (/{n})")
    return pd.DataFrame(rows, index=pd.Index(index, name="Measure"),
                        columns=[_label(p) for p in cfg.control_policies])


def table_heldout(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig(),
                  tasks: tuple[str, ...] | None = None,
                  measures: tuple[tuple[str, tuple[str, ...]], ...] = ()) -> pd.DataFrame:
    """Held-out interaction (paper §V-B, Table V): per task measure, pooled rollout counts per
    policy on the held-out split (seed ``primary_seed``), the reference policy's rate minus each
    baseline's in percentage points, and the number of held-out placement cases where the
    reference policy is higher / lower than each baseline (ties omitted). ``tasks`` (default:
    ``cfg.tasks`` and any present) and per-task ``measures`` (default ``cfg.heldout_measures``)
    choose the rows; a measure the log lacks renders as "—"."""
    s = _split(summary, cfg.heldout_split, cfg)
    s = s[s["seed"] == cfg.primary_seed] if not s.empty else s
    base = [p for p in cfg.main_policies if p != cfg.reference_policy]
    ref_label = _label(cfg.reference_policy)
    cols = ([_label(p) for p in cfg.main_policies] + [f"{ref_label} − {_label(b)} (pp)" for b in base]
            + [f"{ref_label} vs. {_label(b)}" for b in base])
    rows, index = [], []
    for task in (list(tasks) if tasks is not None else _tasks(s, cfg)):
        t = s[s["task"] == task] if not s.empty else s
        for m in dict(measures).get(task, cfg.heldout_measures):
            have = m in t.columns
            groups = {p: (t[t["policy"] == p] if have and not t.empty else t.iloc[0:0]) for p in cfg.main_policies}
            row = [MISSING if g.empty else f"{int(g[m].astype(bool).sum())}/{len(g)}" for g in groups.values()]
            ref = groups[cfg.reference_policy]
            for b in base:
                other = groups[b]
                row.append(MISSING if ref.empty or other.empty else
                           f"{100 * (ref[m].astype(bool).mean() - other[m].astype(bool).mean()):+.1f}")
            for b in base:
                other = groups[b]
                if ref.empty or other.empty:
                    row.append(MISSING)
                    continue
                a = ref.groupby("placement")[m].sum().astype(int)
                c = other.groupby("placement")[m].sum().astype(int)
                a, c = a.align(c, join="inner")
                row.append(f"{int((a > c).sum())} / {int((a < c).sum())}")
            rows.append(row)
            index.append(_measure_label(task, m))
    return pd.DataFrame(rows, index=pd.Index(index, name="Task stage"), columns=cols)


def count_cell(k: int, n: int, cfg: ReportConfig = ReportConfig()) -> str:
    """A count with its Wilson interval (``statistics.wilson_interval``, level ``eval.count_confidence``):
    "k/n (low–high %)"."""
    lo, hi = wilson_interval(k, n, cfg.eval)
    return f"{int(k)}/{int(n)} ({100 * lo:.0f}–{100 * hi:.0f} %)"


def p_cell(p: float) -> str:
    """A p value as the tables print it: three decimals, "< 0.001" below that."""
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _counts(g: pd.DataFrame, measure: str) -> tuple[int, int] | None:
    """(k, n) of a per-trial flag over the trials whose logs carry it (None when none does)."""
    v = g[measure].dropna() if measure in g.columns else g.iloc[0:0]
    return (int(v.astype(bool).sum()), int(len(v))) if len(v) else None


def _count_row(counts: dict[str, tuple[int, int] | None], reference: str, others: list[str],
               cfg: ReportConfig) -> list[str]:
    """Cells of one measure: each policy's count with its Wilson interval, then the two-sided Fisher exact p of
    ``reference`` against each of ``others`` ("—" where either is missing)."""
    row = [MISSING if c is None else count_cell(*c, cfg) for c in counts.values()]
    ref = counts.get(reference)
    for b in others:
        c = counts.get(b)
        row.append(MISSING if ref is None or c is None else p_cell(fisher_exact_p(ref[0], ref[1], c[0], c[1])))
    return row


def _stage_measures(task: str) -> list[str]:
    """A task's stage-table rows: reach, its stages (``sim.tasks.TASK_STAGES``), and success where no stage is
    the success rule itself (ball's placed, peg's inserted)."""
    from tacit_pipeline.sim.tasks import SUCCESS_STAGES, TASK_STAGES

    stages = [f"{ev.STAGE_PREFIX}{n}" for n in TASK_STAGES.get(task, ())]
    return ["reach"] + stages + ([] if task in SUCCESS_STAGES else ["success"])


def table_stages(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig(),
                 split: str | None = None) -> pd.DataFrame:
    """Stage table of one task (ours; beside Tables II and IV): per stage (rows: reached, the task's stages,
    success) each main policy's count on ``split`` (default primary) at seed ``primary_seed`` with its Wilson
    95 % interval, and the two-sided Fisher exact p of the reference policy (TACIT) against each baseline. A
    policy without trials, or a log without the stage, renders "—" (the success stage, placed / inserted, is
    the success rule itself: a log without it counts the trial's ``success``)."""
    s = _split(summary, split or cfg.primary_split, cfg)
    s = s[(s["task"] == task) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
    base = [p for p in cfg.main_policies if p != cfg.reference_policy]
    cols = [_label(p) for p in cfg.main_policies] + [f"p, {_label(cfg.reference_policy)} vs. {_label(b)}"
                                                     for b in base]
    from tacit_pipeline.sim.tasks import SUCCESS_STAGES

    # the stage that is the success rule falls back on the trial's success where a log predates the stages
    done = f"{ev.STAGE_PREFIX}{SUCCESS_STAGES[task]}" if task in SUCCESS_STAGES else None
    rows, index = [], []
    for m in _stage_measures(task):
        groups = {p: s[s["policy"] == p] if not s.empty else s for p in cfg.main_policies}
        counts = {p: _counts(g, m) or (_counts(g, "success") if m == done else None) for p, g in groups.items()}
        rows.append(_count_row(counts, cfg.reference_policy, base, cfg))
        index.append(MEASURE_LABELS.get((task, m), MEASURE_LABELS.get(m, m)))
    return pd.DataFrame(rows, index=pd.Index(index, name="Stage"), columns=cols)


def table_failures(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig(),
                   split: str | None = None) -> pd.DataFrame:
    """Failure table of one task (ours, the paper's categories from the stages): per main policy on ``split``
    (default primary) at seed ``primary_seed``, the trials, the successes, the failed trials by the last stage
    of the task's chain they reached (``sim.tasks.STAGE_CHAINS``, less the success stage; "none": not even the
    first) and by category
    (``failures.failure_category``: wrong location = pre-arrival; reached, not secured; secured, not placed /
    inserted; out of time while still holding). Trials whose logs lack the stages count under "stages not
    logged" (a column shown only when some trial needs it)."""
    from tacit_pipeline.sim.tasks import STAGE_CHAINS, SUCCESS_STAGES

    s = _split(summary, split or cfg.primary_split, cfg)
    s = s[(s["task"] == task) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
    # a failed trial never reaches the stage that is the success rule itself (ball's placed, peg's inserted)
    chain = ["none"] + [c for c in STAGE_CHAINS.get(task, ()) if c != SUCCESS_STAGES.get(task)]
    last_cols = [f"Last: {MEASURE_LABELS.get(f'{ev.STAGE_PREFIX}{c}', c)}" for c in chain] + ["Last: not logged"]
    cat_cols = [CATEGORY_LABELS[c].format(done=TASK_DONE.get(task, "completed")) for c in FAILURE_CATEGORIES]
    cols = ["Trials", "Success"] + last_cols + cat_cols
    rows = []
    for p in cfg.main_policies:
        g = s[s["policy"] == p] if not s.empty else s
        if g.empty:
            rows.append([MISSING] * len(cols))
            continue
        failed = g[~g["success"].astype(bool)]
        last = failed["last_stage"] if "last_stage" in failed else pd.Series([None] * len(failed), dtype=object)
        cats = failed["failure"] if "failure" in failed else pd.Series(["unstaged"] * len(failed), dtype=object)
        rows.append([str(len(g)), str(len(g) - len(failed))] + [str(int((last == c).sum())) for c in chain]
                    + [str(int(last.isna().sum()))] + [str(int((cats == c).sum())) for c in FAILURE_CATEGORIES])
    out = pd.DataFrame(rows, index=pd.Index([_label(p) for p in cfg.main_policies], name="Policy"), columns=cols)
    optional = ["Last: not logged", cat_cols[FAILURE_CATEGORIES.index("unstaged")]]
    return out.drop(columns=[c for c in optional if out[c].isin([MISSING, "0"]).all()])


def table_controls_by_seed(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table VI by training seed (paper §V-C, with intervals): per task measure and seed (rows), each control
    policy's count with its Wilson 95 % interval, and the two-sided Fisher exact p of the reference policy
    (TACIT) against each other control at that seed; "—" where a policy or seed was not run."""
    s = _split(summary, cfg.primary_split, cfg)
    others = [p for p in cfg.control_policies if p != cfg.reference_policy]
    cols = [_label(p) for p in cfg.control_policies] + [f"p, {_label(cfg.reference_policy)} vs. {_label(b)}"
                                                        for b in others]
    rows, index = [], []
    for task in _tasks(s, cfg):
        for m in _measures(task, cfg):
            for seed in cfg.seeds:
                counts = {p: _cell(s, task, p, seed, m) if not s.empty else None for p in cfg.control_policies}
                rows.append(_count_row(counts, cfg.reference_policy, others, cfg))
                index.append(f"{_measure_label(task, m)}, seed {seed}")
    return pd.DataFrame(rows, index=pd.Index(index, name="Measure"), columns=cols)


def seed_rates_cell(successes: list[int], trials: list[int]) -> str:
    """One cell of Table IV (paper §IV "Simulation"): the mean and standard deviation of the
    per-evaluation-seed success rates (population SD over the seeds, as the paper's cells
    reproduce: e.g. 1, 1 and 22 of 75 give 10.7 ± 13.2 %), then the pooled count."""
    rates = 100.0 * np.asarray(successes, float) / np.asarray(trials, float)
    return f"{rates.mean():.1f} ± {rates.std(ddof=0):.1f} % ({int(sum(successes))}/{int(sum(trials))})"


def _eval_seed_column(s: pd.DataFrame) -> str:
    return "eval_seed" if "eval_seed" in s.columns else "session"


def table_sim_success(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table IV (paper §V, simulation): per simulation-benchmark task (rows) and policy, success
    across the evaluation seeds (``seed_rates_cell``), primary split, training seed
    ``primary_seed``; "—" where a task or policy has no trials."""
    s = _split(summary, cfg.primary_split, cfg)
    s = s[s["seed"] == cfg.primary_seed] if not s.empty else s
    rows = []
    for task in cfg.sim_tasks:
        row = []
        for p in cfg.main_policies:
            g = s[(s["task"] == task) & (s["policy"] == p)] if not s.empty else s
            if g.empty:
                row.append(MISSING)
                continue
            per_seed = g.groupby(_eval_seed_column(g))["success"].agg(["sum", "count"])
            row.append(seed_rates_cell(per_seed["sum"].astype(int).tolist(), per_seed["count"].tolist()))
        rows.append(row)
    return pd.DataFrame(rows, index=pd.Index([SIM_TASK_LABELS.get(t, t) for t in cfg.sim_tasks], name="Task"),
                        columns=[_label(p) for p in cfg.main_policies])


def sim_design_lines(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> list[str]:
    """The rollout design each simulation-benchmark task was run with, read from its trials: evaluation
    seeds, placements and sweeps (trials per placement and seed) per policy, primary and held-out."""
    out = []
    if summary is None or summary.empty:
        return out
    for task in cfg.sim_tasks:
        for split in (cfg.primary_split, cfg.heldout_split):
            g = _split(summary, split, cfg)
            g = g[(g["task"] == task) & (g["seed"] == cfg.primary_seed)] if not g.empty else g
            for p, h in (g.groupby("policy", sort=True) if not g.empty else []):
                col = _eval_seed_column(h)
                sweeps = h.groupby([col, "placement"]).size()
                seeds = sorted(map(int, h[col].unique()))
                n_sweeps = f"{sweeps.min()}" if sweeps.min() == sweeps.max() else f"{sweeps.min()}-{sweeps.max()}"
                out.append(f"{task} {split}, {_label(p)}: {len(h)} rollouts = {len(seeds)} evaluation seeds "
                           f"({col} {', '.join(map(str, seeds))}) x {h['placement'].nunique()} placements x "
                           f"{n_sweeps} sweeps")
    return out


def table_approach(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Approach diagnostics (paper §V-A): per task and policy (primary split and seed), the
    median [IQR] minimum fingertip distance in mm and the success / pre-arrival /
    post-arrival counts."""
    s = _split(summary, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _tasks(s, cfg):
        for p in cfg.main_policies:
            g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
            index.append(f"{task} {_label(p)}")
            if g.empty:
                rows.append([MISSING] * 4)
                continue
            q1, med, q3 = np.percentile(g["min_tip_distance"] * 1000.0, [25, 50, 75])
            rows.append([f"{med:.1f} [{q1:.1f}, {q3:.1f}]"]
                        + [str(int((g["phase"] == ph).sum())) for ph in ("success", "pre-arrival", "post-arrival")])
    return pd.DataFrame(rows, index=pd.Index(index, name="Task / policy"),
                        columns=["Min fingertip distance (mm)", "Success", "Pre-arrival", "Post-arrival"])


def table_attention(att: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Attention localisation (paper §V-A): framewise median peak / centroid error (mm) per
    task, attention policy and training seed, over frames of the first 9 s before the first
    tactile activation."""
    s = _split(att, cfg.primary_split, cfg)
    att_policies = [p for p in cfg.control_policies if p not in ("a2_vt_fusion", "a1_dp3")]
    rows, index = [], []
    for task in _tasks(s, cfg):
        for p in att_policies:
            for seed in cfg.seeds:
                g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == seed)] if not s.empty else s
                index.append(f"{task} {_label(p)} seed {seed}")
                if g.empty:
                    rows.append([MISSING] * 3)
                else:
                    r = g.iloc[0]
                    rows.append([f"{1000 * r['peak_median']:.1f}", f"{1000 * r['centroid_median']:.1f}",
                                 str(int(r["n_frames"]))])
    return pd.DataFrame(rows, index=pd.Index(index, name="Task / policy / seed"),
                        columns=["Peak error (mm)", "Centroid error (mm)", "Frames"])


COVERAGE_ALIASES = {"events_total": "events", "frames_retained": "retained", "frames_total": "total",
                    "retained_percent": "percent", "low_peak_frames": "peak_below_eta"}


def coverage_frame(coverage) -> pd.DataFrame:
    """Normalise label-coverage input to a DataFrame with one row per label set and
    ``COVERAGE_COLUMNS`` (plus ``demos_total`` when given). Accepted: a DataFrame indexed by
    task (or with ``task`` and optional ``variant`` columns); a dict ``task -> {column:
    value}``; or a dict ``task -> DataFrame`` indexed by variant, as
    ``coverage.label_coverage`` returns (rows labelled "task / variant"). Column names of
    ``coverage.label_coverage`` (``events_total, frames_retained, ...``) are accepted too."""
    if coverage is None:
        return pd.DataFrame(columns=list(COVERAGE_COLUMNS), index=pd.Index([], name="labels"))
    if isinstance(coverage, dict):
        parts = []
        for task, v in coverage.items():
            if isinstance(v, pd.DataFrame):
                d = v.copy()
                d.index = [f"{task} / {i}" for i in d.index]
            else:
                d = pd.DataFrame([dict(v)], index=[str(task)])
            parts.append(d)
        df = pd.concat(parts) if parts else pd.DataFrame(columns=list(COVERAGE_COLUMNS))
    else:
        df = pd.DataFrame(coverage).copy()
        if "task" in df.columns:
            lab = df["task"].astype(str)
            if "variant" in df.columns:
                lab = lab + " / " + df["variant"].astype(str)
            df.index = lab
    df = df.rename(columns=COVERAGE_ALIASES)
    missing = [c for c in COVERAGE_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"coverage: column '{missing[0]}': missing (expected {', '.join(COVERAGE_COLUMNS)})")
    df.index.name = "labels"
    return df[list(COVERAGE_COLUMNS) + (["demos_total"] if "demos_total" in df.columns else [])]


def table_coverage(coverage) -> pd.DataFrame:
    """Label coverage (paper §IV-C): events, events per demonstration, retained / total
    frames and percentage, demonstrations covered, retained frames with aligned peak < η."""
    df = coverage_frame(coverage)
    rows = []
    for _, r in df.iterrows():
        rows.append([str(int(r["events"])), f"{float(r['events_per_demo']):.1f}",
                     f"{int(r['retained'])}/{int(r['total'])} ({float(r['percent']):.1f} %)",
                     str(int(r["demos_covered"])) + (f"/{int(r['demos_total'])}" if "demos_total" in r else ""),
                     str(int(r["peak_below_eta"]))])
    return pd.DataFrame(rows, index=df.index, columns=["Events", "Events / demo", "Retained frames",
                                                       "Demos covered", "Peak < η"])


CURVE_COLUMNS = ("policy", "steps", "trials", "reach", "success", "min_tip_distance_mm")


def table_learning_curves(curves: pd.DataFrame | None) -> pd.DataFrame:
    """Issue 8: reach, success, median minimum fingertip distance, tracking slopes (95 % interval)
    and the training / validation figures recorded at each snapshot, one row per policy and budget."""
    if curves is None or curves.empty:
        return pd.DataFrame(columns=list(CURVE_COLUMNS))
    c = curves.sort_values(["policy", "steps"])
    out = pd.DataFrame({"Policy": [_label(p) for p in c["policy"]], "Steps": c["steps"].astype(int),
                        "Reach": [f"{r}/{n}" for r, n in zip(c["reach"], c["trials"])],
                        "Success": [f"{s}/{n}" for s, n in zip(c["success"], c["trials"])],
                        "Min tip distance (mm)": c["min_tip_distance_mm"].round(0)})
    for axis in ("x", "y"):
        if f"slope_{axis}" in c:
            out[f"β {axis}"] = [f"{b:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(b) else MISSING for b, lo, hi in
                                zip(c[f"slope_{axis}"], c[f"slope_{axis}_lo"], c[f"slope_{axis}_hi"])]
    for key, label in (("diffusion", "Train diffusion loss"), ("val_diffusion", "Val diffusion loss"),
                       ("train_first_action_err", "Train first-action error (rad)"),
                       ("val_first_action_err", "Val first-action error (rad)")):
        if key in c:
            out[label] = c[key].round(4)
    return out.reset_index(drop=True)


def plot_learning_curves(curves: pd.DataFrame, title: str = "learning curves"):
    """Issue 8 figure: reach and success (fraction of trials), median minimum fingertip distance and the
    x / y tracking slopes (with intervals) against training steps, one line per policy."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), layout="constrained")
    for name, g in curves.sort_values("steps").groupby("policy", sort=True):
        s = g["steps"].to_numpy()
        line, = axes[0].plot(s, g["reach"] / g["trials"], marker="o", label=f"{name} reach")
        axes[0].plot(s, g["success"] / g["trials"], marker="x", ls="--", color=line.get_color(),
                     label=f"{name} success")
        axes[1].plot(s, g["min_tip_distance_mm"], marker="o", color=line.get_color(), label=name)
        for axis, ls in (("x", "-"), ("y", ":")):
            if f"slope_{axis}" in g:
                axes[2].errorbar(s, g[f"slope_{axis}"], yerr=[g[f"slope_{axis}"] - g[f"slope_{axis}_lo"],
                                                              g[f"slope_{axis}_hi"] - g[f"slope_{axis}"]],
                                 marker="o", ls=ls, color=line.get_color(), capsize=3, label=f"{name} β{axis}")
    axes[0].set_ylabel("fraction of trials")
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylabel("median min fingertip distance (mm)")
    axes[2].set_ylabel("tracking slope β")
    axes[2].axhline(1.0, color="grey", lw=0.8)
    axes[2].axhline(0.0, color="grey", lw=0.8)
    for ax in axes:
        ax.set_xlabel("training steps")
        ax.legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    return fig




def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub pipe table of ``df`` (index as the first column)."""
    head = [df.index.name or ""] + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * len(df.columns)) + "|"]
    for idx, row in df.iterrows():
        lines.append("| " + " | ".join([str(idx)] + [str(v) for v in row]) + " |")
    if df.empty:
        lines.append("| " + " | ".join([MISSING] * len(head)) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def distance_curves(trials_df: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()) -> dict[str, pd.DataFrame]:
    """Per policy, mean and standard error over trials of the palm-to-object 3-D distance at
    each step (time from trial start; trials that stopped early drop out of later steps)."""
    df = trials_df
    if "split" in df.columns:
        df = df[df["split"] == cfg.primary_split]
    df = df[(df["task"] == task) & (df["seed"] == cfg.primary_seed)]
    out = {}
    for p in cfg.main_policies:
        g = df[df["policy"] == p]
        if g.empty:
            continue
        d = np.linalg.norm(g[["palm_x", "palm_y", "palm_z"]].to_numpy() - g[["obj_x", "obj_y", "obj_z"]].to_numpy(),
                           axis=1)
        t = g["time"] - g.groupby("trial")["time"].transform("min")
        agg = pd.DataFrame({"step": g["step"].to_numpy(), "t": t.to_numpy(), "d": d}).groupby("step")
        mean, n = agg["d"].mean(), agg["d"].count()
        se = (agg["d"].std(ddof=1) / np.sqrt(n)).fillna(0.0)
        out[p] = pd.DataFrame({"time": agg["t"].mean(), "mean": mean, "se": se, "n": n})
    return out


def plot_distance_over_time(trials_df: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()):
    """Paper Fig. 4a: mean palm-origin-to-object distance over time per policy, one standard
    error shaded, the reach radius (dashed) and the end of the reach window (dotted)."""
    fig, ax = plt.subplots(figsize=(5.0, 3.2))
    for p, c in distance_curves(trials_df, task, cfg).items():
        line, = ax.plot(c["time"], 1000 * c["mean"], label=_label(p))
        ax.fill_between(c["time"], 1000 * (c["mean"] - c["se"]), 1000 * (c["mean"] + c["se"]),
                        color=line.get_color(), alpha=0.25, linewidth=0)
    ax.axhline(1000 * cfg.eval.reach_radius, color="k", linestyle="--", linewidth=1)
    ax.axvline(cfg.eval.reach_window, color="k", linestyle=":", linewidth=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("palm-to-object distance (mm)")
    ax.set_title(f"{task}: approach")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_closest_offsets(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()):
    """Paper Fig. 4b: horizontal palm offsets (palm minus object, mm) at closest 3-D approach,
    one panel per policy, with 150 / 300 mm rings; filled markers are trials within reach."""
    s = _split(summary, cfg.primary_split, cfg)
    fig, axes = plt.subplots(1, len(cfg.main_policies), figsize=(3.0 * len(cfg.main_policies), 3.4),
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    lim = 1000 * max(cfg.rings_m) * 1.3
    for ax, p in zip(axes[0], cfg.main_policies):
        g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
        for r in cfg.rings_m:
            ax.add_patch(plt.Circle((0, 0), 1000 * r, fill=False, color="0.5", linestyle="--", linewidth=1))
        if not g.empty:
            hit = g["reach"].astype(bool).to_numpy()
            x, y = 1000 * g["off_x"].to_numpy(), 1000 * g["off_y"].to_numpy()
            ax.scatter(x[hit], y[hit], s=14, label="reached")
            ax.scatter(x[~hit], y[~hit], s=14, facecolors="none", edgecolors="C3", label="not reached")
            lim = max(lim, 1.1 * float(np.max(np.hypot(x, y))))
        ax.set_title(f"{_label(p)} ({len(g)})", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("Δx (mm)")
    for ax in axes[0]:
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
    axes[0][0].set_ylabel("Δy (mm)")
    fig.suptitle(f"{task}: palm offset at closest approach", fontsize=10)
    return fig


def plot_coverage(coverage):
    """Label coverage (paper §IV-C): retained-frame percentage per task, annotated with
    events per demonstration and retained/total frames."""
    df = coverage_frame(coverage)
    fig, ax = plt.subplots(figsize=(4.0, 3.0))
    x = np.arange(len(df))
    ax.bar(x, df["percent"].astype(float).to_numpy())
    for i, (_, r) in enumerate(df.iterrows()):
        ax.text(i, float(r["percent"]),
                f"{int(r['retained'])}/{int(r['total'])}\n{float(r['events_per_demo']):.1f} ev/demo",
                ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [str(t) for t in df.index])
    ax.set_ylabel("supervised frames (%)")
    ax.set_ylim(0, max(100.0, float(df["percent"].max()) * 1.2) if len(df) else 100.0)
    ax.set_title("label coverage")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- sources

SHADOW_MARK = "†"  # a cell for which summaries of other settings exist that it does not pool


def _design_text(design) -> str:
    if not isinstance(design, dict):
        return "not recorded"
    n_pl, tpp, seeds = len(design.get("placements", [])), design.get("trials_per_placement"), \
        design.get("session_seeds", [])
    n = n_pl * int(tpp or 0) * len(seeds)
    text = (f"{n_pl} placements x {tpp} x {len(seeds)} seeds ({', '.join(map(str, seeds))}) = {n}; "
            f"{design.get('horizon_s', 0):g} s at {design.get('control_rate_hz', 0):g} Hz")
    return text + (f", {design['n_action_steps']} actions/call" if design.get("n_action_steps") else "")


def _cell_text(r) -> str:
    return f"{r['task']} {r['split']} {_label(r['policy'])} seed {int(r['seed'])}"


def table_sources(sources: pd.DataFrame | None) -> pd.DataFrame:
    """Where each cell's trials came from (evaluation.trial_store): one row per stored summary (and
    per local log without one) with its file, commit, date, CPU, torch, profile, training budget,
    trial design and settings digest; "used" says which one a cell shows (the no-pooling rule)."""
    cols = ["Trials", "File", "Commit", "Date", "CPU", "torch", "Profile", "Budget (steps)", "Design", "Used"]
    if sources is None or sources.empty:
        return pd.DataFrame(columns=cols, index=pd.Index([], name="Cell"))
    rows, index = [], []
    for _, r in sources.iterrows():
        commit = MISSING if r["commit"] is None or pd.isna(r["commit"]) else str(r["commit"])[:10] \
            + (" (dirty)" if r["dirty"] is True else "")
        date = MISSING if not isinstance(r["date"], str) else r["date"][:16].replace("T", " ")
        cpu = MISSING if not isinstance(r["cpu"], str) else f"{r['cpu']} ({r['isa']})"
        budget = MISSING if r["budget_steps"] is None or pd.isna(r["budget_steps"]) else \
            f"{r['budget_steps']} of {r['schedule_steps']}"
        used = "yes" if r["used"] else f"no (the cell shows {r['shadowed_by']})"
        rows.append([str(int(r["trials"])), r["source"], commit, date, cpu,
                     r["torch"] if isinstance(r["torch"], str) else MISSING,
                     r["profile"] if isinstance(r["profile"], str) else MISSING, budget, _design_text(r["design"]),
                     used])
        index.append(_cell_text(r) + (f" {SHADOW_MARK}" if r["candidates"] > 1 else ""))
    return pd.DataFrame(rows, index=pd.Index(index, name="Cell"), columns=cols)


def sources_notes(sources: pd.DataFrame | None) -> list[str]:
    """One line per cell that several summaries would feed (which one it shows, which it leaves out),
    and per shown summary that lacks a column others have (missing there, not counted)."""
    if sources is None or sources.empty:
        return []
    out = []
    for _, r in sources[sources["used"] & (sources["candidates"] > 1)].iterrows():
        others = sources[(sources["shadowed_by"] == r["source"])]
        out.append(f"{SHADOW_MARK} {_cell_text(r)}: {r['candidates']} summaries of different settings exist and are "
                   f"not pooled; the tables show {r['source']} ({int(r['trials'])} trials), not "
                   + "; ".join(f"{o['source']} ({int(o['trials'])} trials)" for _, o in others.iterrows()) + ".")
    for _, r in sources[sources["used"] & (sources["lacks"] != "")].iterrows():
        out.append(f"{r['source']} lacks the column(s) {r['lacks']}: missing for {_cell_text(r)}.")
    return out


def mark_shadowed(name: str, tab: pd.DataFrame, cells, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """``tab`` (one of render_report's tables, by file name) with ``SHADOW_MARK`` after every count
    of a cell (task, split, policy, seed) that other summaries would also feed."""
    t = tab.copy()

    def mark(row, col, part: int | None = None) -> None:
        if row not in t.index or col not in t.columns:
            return
        v = str(t.at[row, col])
        if part is None:
            t.at[row, col] = v if v == MISSING else v + SHADOW_MARK
        else:
            bits = v.split(", ")
            if part < len(bits) and bits[part] != MISSING:
                bits[part] += SHADOW_MARK
                t.at[row, col] = ", ".join(bits)

    for task, split, policy, seed in cells:
        lab, primary = _label(policy), seed == cfg.primary_seed
        measured = [_measure_label(task, m) for m in
                    cfg.heldout_measures + dict(cfg.sim_stage_measures).get(task, ())]
        if split == cfg.primary_split and name == "table6_controls" and seed in cfg.seeds:
            for row in [i for i in t.index if any(str(i).startswith(f"{_measure_label(task, m)} (/")
                                                  for m in _measures(task, cfg))]:
                mark(row, lab, cfg.seeds.index(seed))
        elif split == cfg.primary_split and name == "table_attention":
            for col in t.columns:
                mark(f"{task} {lab} seed {seed}", col)
        elif split == cfg.primary_split and primary:
            cells_of = {"table2_reach_success": [(lab, f"{_task_name(task)} {m}") for m in ("reach", "success")],
                        "table4_sim_success": [(SIM_TASK_LABELS.get(task, task), lab)],
                        "table3_slopes": [(f"{task} {a}", lab) for a in cfg.eval.slope_axes],
                        "table_approach": [(f"{task} {lab}", c) for c in t.columns]}
            for row, col in cells_of.get(name, []):
                mark(row, col)
        elif split == cfg.heldout_split and primary and name in ("table_heldout", "table5_sim_heldout"):
            for row in [i for i in t.index if i in measured]:
                for col in t.columns:
                    if col == lab or str(col).startswith((f"{lab} − ", f"{lab} vs. ")) or \
                            str(col).endswith((f"− {lab} (pp)", f"vs. {lab}")):
                        mark(row, col)
    return t


# --------------------------------------------------------------------------- writing


def _save_fig(fig, path: Path, dpi: int) -> Path:
    return atomic_write_bytes(path, figure_png(fig, dpi=dpi))


def smoke_test_notices(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> list[str]:
    """One "smoke test" line per task whose every evaluated checkpoint (policy x training seed)
    succeeds in fewer than ``cfg.learned_success_rate`` of its primary trials: its tables come from
    policies that have not learned the task and must be read as a check that the pipeline runs."""
    if summary is None or summary.empty:
        return []
    s = summary[summary["split"] == cfg.primary_split] if "split" in summary else summary
    out = []
    for task, g in s.groupby("task", sort=True):
        counts = g.groupby(["policy", "seed"])["success"].agg(["sum", "count"])
        if len(counts) and float((counts["sum"] / counts["count"]).max()) < cfg.learned_success_rate:
            best = ", ".join(f"{_label(p)} seed {s} {int(r['sum'])}/{int(r['count'])}"
                             for (p, s), r in counts.iterrows())
            out.append(f"**Smoke test ({task})**: no policy succeeds in {100 * cfg.learned_success_rate:.0f} % of its "
                       f"trials ({best} successes): these policies have not learned the task, so the {task} tables "
                       "show that the pipeline runs, not what TACIT achieves.")
    return out


def render_report(trials_df: pd.DataFrame | None, coverage=None, out_dir: str | os.PathLike = "reports",
                  config: ReportConfig | None = None, attention_example: dict | None = None,
                  curves: pd.DataFrame | None = None, notice: str | None = None,
                  summaries: pd.DataFrame | None = None, sources: pd.DataFrame | None = None) -> dict:
    """Render every table and figure into ``out_dir`` (Markdown ``report.md``, one CSV per
    table, PNG figures) and return ``{"markdown": str, "files": [str]}``. ``curves`` adds the
    learning-curve table and figure; ``notice`` is printed under the title (e.g. a smoke-test label).
    ``summaries`` (per-trial rows, ``trial_store.select_sources``) replaces summarising
    ``trials_df``, which then feeds only what needs per-step logs (the distance figure, the
    attention table); ``sources`` (its second result) adds the Sources table and marks the cells
    that other summaries would also feed."""
    cfg = config or ReportConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    summary = _summary(trials_df if summaries is None else None, cfg) if summaries is None or summaries.empty \
        else summaries
    has_log = trials_df is not None and not trials_df.empty
    has_trials = not summary.empty
    slopes = tracking_slopes(summary, cfg.eval) if not summary.empty else pd.DataFrame(
        columns=["task", "policy", "seed", "axis", "beta", "ci_low", "ci_high"])
    att = ev.attention_error_summary(trials_df, cfg.eval) if has_log and all(
        c in trials_df for c in ev.ATTENTION_COLUMNS) else pd.DataFrame(
        columns=["task", "policy", "seed", "centroid_median", "peak_median", "n_frames", "n_trials"])

    tasks = _tasks(summary, cfg)
    heldout = _split(summary, cfg.heldout_split, cfg)
    heldout_tasks = [t for t in tasks if not heldout.empty and (heldout["task"] == t).any()]
    stats = (f"counts with Wilson {100 * cfg.eval.count_confidence:.0f} % intervals; two-sided Fisher exact p of "
             f"{_label(cfg.reference_policy)} against each baseline")
    stage_tables = [(f"table_stages_{t}", f"Stages: {t}, primary, seed {cfg.primary_seed} ({stats})",
                     table_stages(summary, t, cfg)) for t in tasks]
    stage_tables += [(f"table_stages_{t}_heldout", f"Stages: {t}, held-out, seed {cfg.primary_seed} ({stats})",
                      table_stages(summary, t, cfg, cfg.heldout_split)) for t in heldout_tasks]
    failure_tables = [(f"table_failures_{t}", f"Failures: {t}, primary, seed {cfg.primary_seed}, by the last stage "
                       "reached and by category", table_failures(summary, t, cfg)) for t in tasks]
    failure_tables += [(f"table_failures_{t}_heldout", f"Failures: {t}, held-out, seed {cfg.primary_seed}, by the "
                        "last stage reached and by category", table_failures(summary, t, cfg, cfg.heldout_split))
                       for t in heldout_tasks]
    tables = [
        ("table2_reach_success", "Table II: reach and success", table_reach_success(summary, cfg)),
        *stage_tables,
        ("table3_slopes", "Table III: tracking slopes β with 95 % bootstrap intervals over placements",
         table_slopes(slopes, cfg)),
        ("table6_controls", "Table VI: three-seed controls, counts ordered by training seed "
         + "/".join(map(str, cfg.seeds)), table_controls(summary, cfg)),
        ("table6_controls_by_seed", f"Table VI by training seed ({stats.replace('baseline', 'control')})",
         table_controls_by_seed(summary, cfg)),
        ("table_heldout", "Held-out interaction (in-hull placements)", table_heldout(summary, cfg)),
        ("table4_sim_success", "Table IV: simulation task success across evaluation seeds "
         + "/".join(map(str, cfg.eval_seeds)) + " (mean ± SD of the per-seed rates; pooled counts)",
         table_sim_success(summary, cfg)),
        ("table5_sim_heldout", "Table V: held-out stage metrics of the simulation tasks",
         table_heldout(summary, cfg, tasks=tuple(t for t in cfg.sim_tasks if t in dict(cfg.sim_stage_measures)),
                       measures=cfg.sim_stage_measures)),
        ("table_approach", "Approach: minimum fingertip distance (first 12 s) and failure phase",
         table_approach(summary, cfg)),
        *failure_tables,
        ("table_attention", "Attention localisation before first tactile activation (first 9 s)",
         table_attention(att, cfg)),
        ("table_coverage", "Label coverage", table_coverage(coverage)),
    ]
    if curves is not None and not curves.empty:
        tables.append(("table_learning_curves", "Learning curves: one training run per policy, snapshots evaluated "
                       "closed loop", table_learning_curves(curves)))
    md = ["# TACIT: closed-loop results from our runs", ""]
    notices = ([notice] if notice else []) + smoke_test_notices(summary, cfg)
    for n in notices:
        md += [f"> {n}", ""]
    if has_trials:
        n_trials = len(summary)
        md += [f"{n_trials} trials; primary seed {cfg.primary_seed}; '{MISSING}' marks a policy, seed or task not run.",
               ""]
    else:
        md += [f"No trial logs were given; every cell is '{MISSING}'.", ""]
    if summaries is not None:
        n_src = 0 if sources is None or sources.empty else int(sources["used"].sum())
        logged = sorted({f"{t} {sp} {_label(p)} seed {int(sd)}" for t, sp, p, sd in
                         trials_df[["task", "split", "policy", "seed"]].drop_duplicates().itertuples(index=False)}) \
            if has_log and "split" in trials_df else []
        md += [f"Every table reads the per-trial summaries listed under Sources ({n_src}: one per cell, never "
               f"pooled; {SHADOW_MARK} marks a cell for which summaries of other settings exist). The distance-over-"
               "time figures and the attention table need per-step logs, which exist on this machine for: "
               + ("; ".join(logged) if logged else "none") + ".", ""]
    shadowed = [] if sources is None or sources.empty else \
        [tuple(r) for r in sources.loc[sources["used"] & (sources["candidates"] > 1),
                                       ["task", "split", "policy", "seed"]].itertuples(index=False)]
    for name, title, tab in tables:
        if shadowed:
            tab = mark_shadowed(name, tab, shadowed, cfg)
        csv = tab.to_csv().encode()
        files.append(atomic_write_bytes(out / f"{name}.csv", csv))
        md += [f"## {title}", "", markdown_table(tab), ""]
        if name == "table4_sim_success":
            design = sim_design_lines(summary, cfg)
            md += (["Design of these runs:", ""] + [f"- {line}" for line in design] + [""] if design else
                   ["No simulation-benchmark task was run (design: seeds 0, 1, 42, each traversing the placement "
                    "set; the paper's is three sweeps per seed).", ""])

    if sources is not None:
        tab = table_sources(sources)
        files.append(atomic_write_bytes(out / "table_sources.csv", tab.to_csv().encode()))
        md += ["## Sources", "", markdown_table(tab), ""] + [f"- {n}" for n in sources_notes(sources)] + [""]

    figs = []
    if has_trials:
        for task in _tasks(summary, cfg):
            if has_log and (trials_df["task"] == task).any():
                figs.append((f"fig_distance_{task}.png", f"{task}: mean palm-to-object distance",
                             plot_distance_over_time(trials_df, task, cfg)))
            if (summary["task"] == task).any():
                figs.append((f"fig_offsets_{task}.png", f"{task}: palm offsets at closest approach",
                             plot_closest_offsets(summary, task, cfg)))
        files.append(atomic_write_bytes(out / "trial_summary.csv", summary.to_csv(index=False).encode()))
    if coverage is not None and len(coverage_frame(coverage)):
        figs.append(("fig_coverage.png", "label coverage", plot_coverage(coverage)))
    if curves is not None and not curves.empty:
        figs.append(("fig_learning_curves.png", "learning curves", plot_learning_curves(curves)))
    if attention_example is not None:
        e = attention_example
        title = f"t = {float(e['time']):.1f} s" if "time" in e else None
        figs.append(("fig_attention.png", "attention before touch",
                     plot_attention_overlay(e["rgb"], e["intrinsics"], e["extrinsic"], e["camera_points"],
                                            e["weights"], e["object_position"], e.get("centroid"), e.get("peak"),
                                            title)))
    if figs:
        md += ["## Figures", ""]
    for fname, caption, fig in figs:
        files.append(_save_fig(fig, out / fname, cfg.dpi))
        md += [f"![{caption}]({fname})", ""]
    text = "\n".join(md)
    files.append(atomic_write_bytes(out / "report.md", text.encode()))
    return {"markdown": text, "files": [str(f) for f in files]}
