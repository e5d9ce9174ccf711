"""The action-frame table (ours, beside Table II): per policy, its counts under the paper's action frame (DP3's
absolute joint targets, paper §IV-B) and under state-relative actions, side by side, one table per task, from the
stored primary cells of both recipes at training seed ``ReportConfig.primary_seed`` (paper §IV-C), with the
object-blind reference's row beside them (docs/evaluation.md), Wilson intervals and a two-sided Fisher exact p
between the frames per policy and measure (``evaluation.statistics``).

It reads the whole store, whatever the report's own frame filter (``trial_store.select_sources`` shows one frame
per report). Which summary a (policy, frame) cell shows (``frame_choices``), by the no-pooling rule: among the
stored summaries of the task, primary split, seed and policy whose settings name that frame, the one trained for
the preferred budget of that frame (``FrameInputs.budgets``: the study's), then of the preferred training step
(``FrameInputs.step_option``), then ``trial_store.cell_rank`` (most trials, newest, first by name). One summary per
cell, never pooled; every cell says the budget it was trained for, and a note says where a frame's column mixes
budgets. The reference's entry (``trial_store.is_reference``) is neither frame's: its row is marked as the
reference and shows its one count under each frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from tacit_pipeline.common.tasks import task_scene
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.report.config import MEASURE_LABELS, MISSING, POLICY_LABELS, ReportConfig, _label
from tacit_pipeline.evaluation.report.stage_tables import _counts, count_cell, p_cell
from tacit_pipeline.evaluation.statistics import fisher_exact_p

REFERENCE_TRAINED = "reference: neither frame, not trained"  # the reference row's "trained" cells


@dataclass(frozen=True)
class FrameInputs:
    """What the action-frame tables read: every stored summary (``trial_store.read_store``, whatever the report's
    filters) and the preferences of the choice among a (policy, frame)'s summaries."""

    entries: list = field(default_factory=list)  # trial_store.StoredSummary
    budgets: dict = field(default_factory=dict)  # frame -> preferred training budget (steps), e.g. the study's
    step_option: str | None = None  # preferred training step (trial_store.step_option_of); None: no preference


def frame_policies(cfg: ReportConfig = ReportConfig()) -> list[str]:
    """The table's policies: the main and the control policies, in the order of the report's labels."""
    wanted = set(cfg.main_policies) | set(cfg.control_policies)
    return [p for p in POLICY_LABELS if p in wanted] + sorted(wanted - set(POLICY_LABELS))


def frame_measures(task: str, cfg: ReportConfig = ReportConfig()) -> tuple[str, ...]:
    """A task's measures (``cfg.frame_measures``; reached, lifted / moved, placed / inserted)."""
    return dict(cfg.frame_measures).get(task, cfg.default_measures)


def frame_choices(inputs: FrameInputs, task: str, cfg: ReportConfig = ReportConfig()) -> dict:
    """``{(policy, frame): StoredSummary}`` for every cell of the table that has a stored summary, and
    ``{(cfg.blind.policy, None): ...}`` for the reference; the choice rule is the module's. Local logs (no record
    of their frame) are never chosen."""
    cands: dict[tuple, list] = {}
    for e in inputs.entries:
        t, split, policy, seed = e.cell
        if e.local or t != task or split != cfg.primary_split:
            continue
        if ts.is_reference(e):
            if (policy, seed) == (cfg.blind.policy, cfg.blind.seed):
                cands.setdefault((policy, None), []).append(e)
        elif seed == cfg.primary_seed and ts.action_frame_of(e) in cfg.frames:
            cands.setdefault((policy, ts.action_frame_of(e)), []).append(e)

    def rank(e, frame):
        return (frame is not None and inputs.budgets.get(frame) is not None
                and ts.budget_of(e) != inputs.budgets.get(frame),
                frame is not None and inputs.step_option is not None and ts.step_option_of(e) != inputs.step_option,
                *ts.cell_rank(e))

    return {k: sorted(v, key=lambda e, f=k[1]: rank(e, f))[0] for k, v in cands.items()}


def _trained(e) -> str:
    if e is None:
        return MISSING
    b, opt = ts.budget_of(e), ts.step_option_of(e)
    text = MISSING if b is None else f"{b} steps"
    return text + ("" if opt in (None, ts.BASELINE_STEP) else f", {opt}")


def _measure_name(task: str, m: str) -> str:
    return MEASURE_LABELS.get((task_scene(task), m), MEASURE_LABELS.get(m, m))


def table_action_frames(inputs: FrameInputs, task: str, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """The action-frame table of ``task`` (ours; the paper's frame, §IV-B, against state-relative actions): rows
    the policies (``frame_policies``) and the object-blind reference; columns the budget each frame's cell was
    trained for, then per measure (``frame_measures``) each frame's count with its Wilson interval and the
    two-sided Fisher exact p of the first frame (the paper's) against each other. "—" where a (policy, frame) has
    no stored summary, or its summary lacks the measure."""
    chosen = frame_choices(inputs, task, cfg)
    first, others = cfg.frames[0], cfg.frames[1:]
    measures = frame_measures(task, cfg)
    cols = [f"Trained ({f})" for f in cfg.frames]
    for m in measures:
        name = _measure_name(task, m)
        cols += [f"{name}, {f}" for f in cfg.frames] + [f"{name}, p {first} vs. {o}" for o in others]
    rows = []
    for p in frame_policies(cfg):
        es = {f: chosen.get((p, f)) for f in cfg.frames}
        row = [_trained(es[f]) for f in cfg.frames]
        for m in measures:
            counts = {f: None if es[f] is None else _counts(es[f].trials, m) for f in cfg.frames}
            row += [MISSING if counts[f] is None else count_cell(*counts[f], cfg) for f in cfg.frames]
            row += [MISSING if counts[first] is None or counts[o] is None else
                    p_cell(fisher_exact_p(*counts[first], *counts[o])) for o in others]
        rows.append(row)
    ref = chosen.get((cfg.blind.policy, None))
    row = [REFERENCE_TRAINED if ref is not None else MISSING] * len(cfg.frames)
    for m in measures:
        c = None if ref is None else _counts(ref.trials, m)
        row += [MISSING if c is None else count_cell(*c, cfg)] * len(cfg.frames) + [MISSING] * len(others)
    rows.append(row)
    index = [_label(p) for p in frame_policies(cfg)] + [f"{cfg.blind.label} (reference)"]
    return pd.DataFrame(rows, index=pd.Index(index, name="Policy"), columns=cols)


def frame_notes(inputs: FrameInputs, task: str, cfg: ReportConfig = ReportConfig()) -> list[str]:
    """The notes under the table: the summary each cell shows (and how many others of that cell the rule left
    out), and each frame whose column mixes training budgets."""
    chosen = frame_choices(inputs, task, cfg)
    n_cands: dict[tuple, int] = {}
    for e in inputs.entries:
        t, split, policy, seed = e.cell
        if not e.local and t == task and split == cfg.primary_split and not ts.is_reference(e) \
                and seed == cfg.primary_seed:
            n_cands[(policy, ts.action_frame_of(e))] = n_cands.get((policy, ts.action_frame_of(e)), 0) + 1
    out = []
    for (p, f), e in sorted(chosen.items(), key=lambda kv: (kv[0][1] is None, str(kv[0][1]), kv[0][0])):
        left = n_cands.get((p, f), 1) - 1 if f is not None else 0
        out.append(f"{_label(p)}, {f or 'reference'}: {e.source} ({int(e.record['trials'])} trials"
                   + (f"; {left} other stored summar{'y' if left == 1 else 'ies'} of this cell not shown" if left
                      else "") + ")")
    for f in cfg.frames:
        budgets = {p: ts.budget_of(e) for (p, ff), e in chosen.items() if ff == f}
        if len(set(budgets.values())) > 1:
            out.append(f"The {f} column mixes training budgets: " + ", ".join(
                f"{_label(p)} {MISSING if b is None else b}" for p, b in budgets.items()) + " steps.")
    return out
