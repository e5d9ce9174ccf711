"""The paper's tables from our closed-loop runs, one function each, from the per-trial summary (or, for Tables
III and the attention table, its slopes and attention errors): Table II (reach and success), Table III
(tracking slopes with intervals), Table VI (three-seed controls, counts ordered by seed), the held-out
interaction and Table V (held-out stage metrics), Table IV (simulation success across evaluation seeds, with
the design each task ran), the approach diagnostics (minimum fingertip distance, failure phases) and attention
localisation (paper §V). Cells are "k/n" counts or formatted values; "—" where a policy, seed or task was not
run."""
from __future__ import annotations

import numpy as np
import pandas as pd

from tacit_pipeline.common.tasks import benchmark_label
from tacit_pipeline.evaluation.report.config import (
    MISSING,
    ReportConfig,
    _label,
    _measure_label,
    _task_name,
)
from tacit_pipeline.evaluation.report.views import _blind, _cell, _control_tasks, _measures, _split, _tasks


def table_reach_success(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table II (paper §V-A): reach and success counts "k/n" per policy (rows) and task,
    primary split, training seed ``primary_seed``, and the object-blind reference's row (``cfg.blind``)."""
    s = _split(summary, cfg.primary_split, cfg)
    out = {}
    for task in _tasks(s, cfg):
        for m in ("reach", "success"):
            col = []
            for p in cfg.main_policies:
                c = _cell(s, task, p, cfg.primary_seed, m)
                col.append(MISSING if c is None else f"{c[0]}/{c[1]}")
            c = _cell(s, task, cfg.blind.policy, cfg.blind.seed, m)
            col.append(MISSING if c is None else f"{c[0]}/{c[1]}")
            out[f"{_task_name(task)} {m}"] = col
    return pd.DataFrame(out, index=pd.Index([_label(p) for p in cfg.main_policies] + [cfg.blind.label],
                                            name="Policy"))


def _fmt_slope(r) -> str:
    if r is None or not np.isfinite(r["beta"]):
        return MISSING
    return f"{r['beta']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"


def table_slopes(slopes: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table III (paper §V-A): tracking slope β with its 95 % placement-bootstrap interval,
    "β [low, high]", rows task/axis, columns policies (primary split, seed ``primary_seed``) and the object-blind
    reference (``cfg.blind``)."""
    s = _split(slopes, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _tasks(s, cfg):
        for axis in cfg.eval.slope_axes:
            row = []
            for p in cfg.main_policies:
                g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)
                      & (s["axis"] == axis)] if not s.empty else s
                row.append(_fmt_slope(None if g.empty else g.iloc[0]))
            g = _blind(s, task, cfg)
            g = g[g["axis"] == axis] if not g.empty else g
            row.append(_fmt_slope(None if g.empty else g.iloc[0]))
            rows.append(row)
            index.append(f"{task} {axis}")
    return pd.DataFrame(rows, index=pd.Index(index, name="Task / axis"),
                        columns=[_label(p) for p in cfg.main_policies] + [cfg.blind.label])


def table_controls(summary: pd.DataFrame, cfg: ReportConfig = ReportConfig()) -> pd.DataFrame:
    """Table VI (paper §V-C): counts per training seed ordered ``seeds`` ("a, b, c"), rows
    task measures "(/n)" of Table VI's tasks (``cfg.control_tasks``, else the report's tasks), columns the control
    policies; a missing seed is "—"."""
    s = _split(summary, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _control_tasks(s, cfg):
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
    choose the rows; a measure the log lacks renders as "—". The object-blind reference's count (``cfg.blind``)
    follows the policies' counts."""
    s = _split(summary, cfg.heldout_split, cfg)
    blind = s
    s = s[s["seed"] == cfg.primary_seed] if not s.empty else s
    base = [p for p in cfg.main_policies if p != cfg.reference_policy]
    ref_label = _label(cfg.reference_policy)
    cols = ([_label(p) for p in cfg.main_policies] + [cfg.blind.label]
            + [f"{ref_label} − {_label(b)} (pp)" for b in base]
            + [f"{ref_label} vs. {_label(b)}" for b in base])
    rows, index = [], []
    for task in (list(tasks) if tasks is not None else _tasks(s, cfg)):
        t = s[s["task"] == task] if not s.empty else s
        for m in dict(measures).get(task, cfg.heldout_measures):
            have = m in t.columns
            groups = {p: (t[t["policy"] == p] if have and not t.empty else t.iloc[0:0]) for p in cfg.main_policies}
            row = [MISSING if g.empty else f"{int(g[m].astype(bool).sum())}/{len(g)}" for g in groups.values()]
            g = _blind(blind, task, cfg) if have else t.iloc[0:0]
            row.append(MISSING if g.empty else f"{int(g[m].astype(bool).sum())}/{len(g)}")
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
    ``primary_seed``, and the object-blind reference (``cfg.blind``); "—" where a task or policy has no trials."""
    primary = _split(summary, cfg.primary_split, cfg)
    s = primary[primary["seed"] == cfg.primary_seed] if not primary.empty else primary
    rows = []
    for task in cfg.sim_tasks:
        row = []
        for p in cfg.main_policies + (cfg.blind.policy,):
            g = s[(s["task"] == task) & (s["policy"] == p)] if not s.empty else s
            if p == cfg.blind.policy:
                g = _blind(primary, task, cfg)
            if g.empty:
                row.append(MISSING)
                continue
            per_seed = g.groupby(_eval_seed_column(g))["success"].agg(["sum", "count"])
            row.append(seed_rates_cell(per_seed["sum"].astype(int).tolist(), per_seed["count"].tolist()))
        rows.append(row)
    return pd.DataFrame(rows, index=pd.Index([benchmark_label(t) for t in cfg.sim_tasks], name="Task"),
                        columns=[_label(p) for p in cfg.main_policies] + [cfg.blind.label])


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
    post-arrival counts; the object-blind reference (``cfg.blind``) is the last row of each task."""
    s = _split(summary, cfg.primary_split, cfg)
    rows, index = [], []
    for task in _tasks(s, cfg):
        for p in cfg.main_policies + (cfg.blind.policy,):
            g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
            if p == cfg.blind.policy:
                g = _blind(s, task, cfg)
            index.append(f"{task} {_label(p)}")
            if g.empty:
                rows.append([MISSING] * 4)
                continue
            q1, med, q3 = np.percentile(g["min_tip_distance"] * 1000.0, [25, 50, 75])
            rows.append([f"{med:.1f} [{q1:.1f}, {q3:.1f}]"]
                        + [str(int((g["phase"] == ph).sum())) for ph in ("success", "pre-arrival", "post-arrival")])
    return pd.DataFrame(rows, index=pd.Index(index, name="Task / policy"),
                        columns=["Min fingertip distance (mm)", "Success", "Pre-arrival", "Post-arrival"])


def attention_policies(cfg: ReportConfig = ReportConfig()) -> list[str]:
    """The attention table's policies: the control policies with an attention branch (A2.5, TACIT-contact, TACIT)."""
    return [p for p in cfg.control_policies if p not in ("a2_vt_fusion", "a1_dp3")]


def table_attention(att: pd.DataFrame, cfg: ReportConfig = ReportConfig(),
                    tasks: list[str] | None = None) -> pd.DataFrame:
    """Attention localisation (paper §V-A): framewise median peak / centroid error (mm) per
    task, attention policy and training seed, over frames of the first 9 s before the first
    tactile activation; from the per-step logs, or from the frames a stored summary kept (``attention.csv``), alike.
    ``tasks``: the rows' tasks (the report's, so that a task without frames shows "—"); default those of ``att``."""
    s = _split(att, cfg.primary_split, cfg)
    att_policies = attention_policies(cfg)
    rows, index = [], []
    for task in (tasks if tasks is not None else _tasks(s, cfg)):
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
