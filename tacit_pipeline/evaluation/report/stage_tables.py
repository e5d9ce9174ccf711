"""The report's tables beside the paper's, one count per cell with its statistics: per task a stage table
(each stage's count with its Wilson 95 % interval and the reference policy's two-sided Fisher exact p against
each baseline), per task a failure table (failed trials by the last stage reached and by the paper's
categories, ``failures.failure_category``), and Table VI by training seed with intervals and p (paper §V-C).
The counting rules are in ``docs/evaluation.md``; the statistics are ``evaluation.statistics``."""
from __future__ import annotations

import pandas as pd

from tacit_pipeline.common.tasks import task_scene
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.failures import FAILURE_CATEGORIES
from tacit_pipeline.evaluation.report.config import MEASURE_LABELS, MISSING, ReportConfig, _label, _measure_label
from tacit_pipeline.evaluation.report.views import _blind, _cell, _control_tasks, _measures, _split
from tacit_pipeline.evaluation.statistics import fisher_exact_p, wilson_interval
from tacit_pipeline.sim.stages import STAGE_CHAINS, SUCCESS_STAGES, TASK_STAGES

# the paper's failure categories (failures.failure_category) as the failure table heads them; "{done}" is the task's
# completion verb (TASK_DONE)
CATEGORY_LABELS = {"wrong_location": "Wrong location (pre-arrival)", "not_secured": "Reached, not secured",
                   "not_completed": "Secured, not {done}", "out_of_time_holding": "Out of time, still holding",
                   "unstaged": "Post-arrival, stages not logged"}
TASK_DONE = {"ball": "placed", "peg": "inserted", "peg_grid": "inserted", "fruit": "placed", "cube": "stacked",
             "handover": "placed"}  # by scene family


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
    """A task's stage-table rows: reach, its stages (``sim.stages.TASK_STAGES``), and success where no stage is
    the success rule itself (ball's placed, peg's inserted)."""
    stages = [f"{ev.STAGE_PREFIX}{n}" for n in TASK_STAGES.get(task, ())]
    return ["reach"] + stages + ([] if task in SUCCESS_STAGES else ["success"])


def table_stages(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig(),
                 split: str | None = None) -> pd.DataFrame:
    """Stage table of one task (ours; beside Tables II and IV): per stage (rows: reached, the task's stages,
    success) each main policy's count on ``split`` (default primary) at seed ``primary_seed`` with its Wilson
    95 % interval, and the two-sided Fisher exact p of the reference policy (TACIT) against each baseline. A
    policy without trials, or a log without the stage, renders "—" (the success stage, placed / inserted, is
    the success rule itself: a log without it counts the trial's ``success``). The object-blind reference's count
    (``cfg.blind``, with its interval) follows the policies' counts."""
    s = _split(summary, split or cfg.primary_split, cfg)
    blind = _blind(s, task, cfg)
    s = s[(s["task"] == task) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
    base = [p for p in cfg.main_policies if p != cfg.reference_policy]
    cols = [_label(p) for p in cfg.main_policies] + [cfg.blind.label] + [
        f"p, {_label(cfg.reference_policy)} vs. {_label(b)}" for b in base]
    # the stage that is the success rule falls back on the trial's success where a log predates the stages
    done = f"{ev.STAGE_PREFIX}{SUCCESS_STAGES[task]}" if task in SUCCESS_STAGES else None
    rows, index = [], []
    for m in _stage_measures(task):
        groups = {p: s[s["policy"] == p] if not s.empty else s for p in cfg.main_policies}
        counts = {p: _counts(g, m) or (_counts(g, "success") if m == done else None) for p, g in groups.items()}
        row = _count_row(counts, cfg.reference_policy, base, cfg)
        b = None if blind.empty else _counts(blind, m) or (_counts(blind, "success") if m == done else None)
        rows.append(row[:len(counts)] + [MISSING if b is None else count_cell(*b, cfg)] + row[len(counts):])
        index.append(MEASURE_LABELS.get((task_scene(task), m), MEASURE_LABELS.get(m, m)))
    return pd.DataFrame(rows, index=pd.Index(index, name="Stage"), columns=cols)


def table_failures(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig(),
                   split: str | None = None) -> pd.DataFrame:
    """Failure table of one task (ours, the paper's categories from the stages): per main policy on ``split``
    (default primary) at seed ``primary_seed``, the trials, the successes, the failed trials by the last stage
    of the task's chain they reached (``sim.stages.STAGE_CHAINS``, less the success stage; "none": not even the
    first) and by category
    (``failures.failure_category``: wrong location = pre-arrival; reached, not secured; secured, not placed /
    inserted; out of time while still holding). Trials whose logs lack the stages count under "stages not
    logged" (a column shown only when some trial needs it). The object-blind reference (``cfg.blind``) is the
    last row."""
    s = _split(summary, split or cfg.primary_split, cfg)
    blind = _blind(s, task, cfg)
    s = s[(s["task"] == task) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
    # a failed trial never reaches the stage that is the success rule itself (ball's placed, peg's inserted)
    chain = ["none"] + [c for c in STAGE_CHAINS.get(task, ()) if c != SUCCESS_STAGES.get(task)]
    last_cols = [f"Last: {MEASURE_LABELS.get(f'{ev.STAGE_PREFIX}{c}', c)}" for c in chain] + ["Last: not logged"]
    done = TASK_DONE.get(task_scene(task), "completed")
    cat_cols = [CATEGORY_LABELS[c].format(done=done) for c in FAILURE_CATEGORIES]
    cols = ["Trials", "Success"] + last_cols + cat_cols
    rows = []
    for p in cfg.main_policies + (cfg.blind.policy,):
        g = blind if p == cfg.blind.policy else s[s["policy"] == p] if not s.empty else s
        if g.empty:
            rows.append([MISSING] * len(cols))
            continue
        failed = g[~g["success"].astype(bool)]
        last = failed["last_stage"] if "last_stage" in failed else pd.Series([None] * len(failed), dtype=object)
        cats = failed["failure"] if "failure" in failed else pd.Series(["unstaged"] * len(failed), dtype=object)
        rows.append([str(len(g)), str(len(g) - len(failed))] + [str(int((last == c).sum())) for c in chain]
                    + [str(int(last.isna().sum()))] + [str(int((cats == c).sum())) for c in FAILURE_CATEGORIES])
    out = pd.DataFrame(rows, index=pd.Index([_label(p) for p in cfg.main_policies] + [cfg.blind.label],
                                            name="Policy"), columns=cols)
    optional = ["Last: not logged", cat_cols[FAILURE_CATEGORIES.index("unstaged")]]
    return out.drop(columns=[c for c in optional if out[c].isin([MISSING, "0"]).all()])


def table_controls_by_seed(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table VI by training seed (paper §V-C, with intervals): per task measure and seed (rows), each control
    policy's count with its Wilson 95 % interval, and the two-sided Fisher exact p of the reference policy
    (TACIT) against each other control at that seed; "—" where a policy or seed was not run. The tasks are Table
    VI's (``cfg.control_tasks``, else the report's)."""
    s = _split(summary, cfg.primary_split, cfg)
    others = [p for p in cfg.control_policies if p != cfg.reference_policy]
    cols = [_label(p) for p in cfg.control_policies] + [f"p, {_label(cfg.reference_policy)} vs. {_label(b)}"
                                                        for b in others]
    rows, index = [], []
    for task in _control_tasks(s, cfg):
        for m in _measures(task, cfg):
            for seed in cfg.seeds:
                counts = {p: _cell(s, task, p, seed, m) if not s.empty else None for p in cfg.control_policies}
                rows.append(_count_row(counts, cfg.reference_policy, others, cfg))
                index.append(f"{_measure_label(task, m)}, seed {seed}")
    return pd.DataFrame(rows, index=pd.Index(index, name="Measure"), columns=cols)
