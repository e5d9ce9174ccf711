"""Per metric, whether the object-blind reference already meets it (ours, beside §V's tables).

The object-blind replay (``evaluation.blind_replay``) replays the centre demonstration whatever the scene. A count
metric cannot show localisation on a task where even a policy passing in every trial could not be told from the
replay: the two-sided Fisher exact p of n/n against the replay's k/n is at least 1 - ``EvalConfig.count_confidence``
(``statistics.fisher_exact_p``; 30/30 and 29/30 are such counts at 95 %). A tracking slope cannot show it where the
replay's own bootstrap interval contains 1 (``slopes.SlopeResult.contains_one``: perfect tracking). The lines are
rendered from the stored summaries, one per metric, and a task whose report has no reference entry says so."""
from __future__ import annotations

import pandas as pd

from tacit_pipeline.common.tasks import task_scene
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.report.config import MEASURE_LABELS, ReportConfig, _label
from tacit_pipeline.evaluation.report.stage_tables import _counts, _stage_measures, count_cell, p_cell
from tacit_pipeline.evaluation.report.views import _blind, _split, _tasks
from tacit_pipeline.evaluation.statistics import fisher_exact_p
from tacit_pipeline.sim.stages import SUCCESS_STAGES


def _measure_name(task: str, m: str) -> str:
    return MEASURE_LABELS.get((task_scene(task), m), MEASURE_LABELS.get(m, m))


def blind_measures(task: str, split: str, cfg: ReportConfig) -> list[str]:
    """The count metrics the report shows for ``task`` on ``split``: reach, the stages and success (Table II, the
    stage tables, Table IV), and on the held-out split also the held-out table's and Table V's measures."""
    out = _stage_measures(task)
    if split == cfg.heldout_split:
        out += list(cfg.heldout_measures) + list(dict(cfg.sim_stage_measures).get(task, ()))
    return list(dict.fromkeys(out))


def cannot_show(k: int, n: int, cfg: ReportConfig) -> tuple[bool, float]:
    """(True where a policy passing in all n trials could not be told from the replay's k/n, the Fisher p)."""
    p = fisher_exact_p(n, n, k, n)
    return p >= 1.0 - cfg.eval.count_confidence, p


def _count_line(task: str, m: str, k: int, n: int, ref, cfg: ReportConfig) -> tuple[str, bool]:
    name = _measure_name(task, m)
    saturated, p = cannot_show(k, n, cfg)
    text = f"{name}: the {cfg.blind.label} passes in {count_cell(k, n, cfg)} trials"
    if saturated:
        text += (f"; even {n}/{n} would not differ from it (Fisher p {p_cell(p)} ≥ "
                 f"{1 - cfg.eval.count_confidence:.2f}): on this task {name} cannot show localisation")
    else:
        text += "; a policy must pass more often to show localisation"
        if ref is not None:
            text += (f" ({_label(cfg.reference_policy)} {ref[0]}/{ref[1]}, Fisher p against the replay "
                     f"{p_cell(fisher_exact_p(ref[0], ref[1], k, n))})")
    return text, saturated


def _slope_line(task: str, r, cfg: ReportConfig) -> tuple[str, bool] | None:
    if r is None or not pd.notna(r["beta"]) or not pd.notna(r["ci_low"]):
        return None
    saturated = bool(r["contains_one"])
    text = (f"tracking slope β {r['axis']}: the {cfg.blind.label} has {r['beta']:.2f} "
            f"[{r['ci_low']:.2f}, {r['ci_high']:.2f}]")
    text += (": its interval contains 1 (tracking), so on this task the slope cannot show localisation" if saturated
             else ": its interval excludes 1, so a slope near 1 still shows tracking it does not do")
    return text, saturated


def blind_notes(summary: pd.DataFrame, slopes: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> list[str]:
    """One paragraph per task and split with trials: each metric's line (``_count_line``, ``_slope_line``) and which
    metrics the reference already meets and which can still show localisation; or that the reference is missing."""
    out = []
    if summary is None or summary.empty:
        return out
    for split in (cfg.primary_split, cfg.heldout_split):
        s = _split(summary, split, cfg)
        for task in _tasks(s, cfg):
            if s.empty or not (s["task"] == task).any():
                continue
            blind = _blind(s, task, cfg)
            head = f"**{task}, {split}**"
            if blind.empty:
                asset = "blind_rollouts" if split == cfg.primary_split else "blind_heldout_rollouts"
                out.append(f"{head}: the {cfg.blind.label} entry is missing (materialise {task}/{asset}): this report "
                           "cannot say which of its metrics a policy blind to the object already passes.")
                continue
            ref = s[(s["task"] == task) & (s["policy"] == cfg.reference_policy) & (s["seed"] == cfg.primary_seed)]
            lines, met, still = [], [], []
            for m in blind_measures(task, split, cfg):
                # the stage that is the success rule counts the trial's success where a log predates the stages
                fallback = "success" if m == f"{ev.STAGE_PREFIX}{SUCCESS_STAGES.get(task)}" else m
                b = _counts(blind, m) or _counts(blind, fallback)
                if b is None:
                    continue
                r = None if ref.empty else _counts(ref, m) or _counts(ref, fallback)
                line, saturated = _count_line(task, m, *b, r, cfg)
                lines.append(line)
                (met if saturated else still).append(_measure_name(task, m))
            sl = _split(slopes, split, cfg) if slopes is not None and not slopes.empty else pd.DataFrame()
            if split == cfg.primary_split and not sl.empty:
                for _, r in _blind(sl, task, cfg).iterrows():
                    res = _slope_line(task, r, cfg)
                    if res is not None:
                        lines.append(res[0])
                        (met if res[1] else still).append(f"tracking slope β {r['axis']}")
            verdict = (f"the {cfg.blind.label} already meets {', '.join(met)}" if met
                       else f"the {cfg.blind.label} meets none of these metrics")
            verdict += f"; {', '.join(still)} can still show localisation." if still else \
                "; none of them can show localisation here."
            out.append(f"{head} ({len(blind)} trials of {blind['source'].iloc[0] if 'source' in blind else 'a log'}): "
                       f"{verdict} " + "; ".join(lines) + ".")
    return out
