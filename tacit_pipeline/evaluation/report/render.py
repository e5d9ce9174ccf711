"""``render_report``: every table and figure of the report into one directory, and the notices under its title.

``render_report(trials_df, coverage, out_dir)`` writes Markdown + CSV + PNG into ``out_dir`` (each file written
to a temporary name and renamed into place) and returns ``{"markdown": str, "files": [paths]}``; the inputs are
described in the package docstring (``evaluation.report``). It chooses which tables run, in which order, under
which titles, marks the cells other summaries would also feed (``sources.mark_shadowed``), writes each table as
CSV and as a Markdown pipe table (``markdown_table``), then the figures. ``smoke_test_notices`` is the
smoke-test rule: a task where no policy has learned (success below ``ReportConfig.learned_success_rate``) is
labelled a check that the pipeline runs.
"""
from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from tacit_pipeline.common.atomic import atomic_write_bytes
from tacit_pipeline.common.figures import figure_png, plot_attention_overlay
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.report.blind import blind_notes
from tacit_pipeline.evaluation.report.config import MISSING, ReportConfig, _label
from tacit_pipeline.evaluation.report.coverage import coverage_frame, plot_coverage, table_coverage
from tacit_pipeline.evaluation.report.figures import plot_closest_offsets, plot_distance_over_time
from tacit_pipeline.evaluation.report.frames import FrameInputs, frame_notes, table_action_frames
from tacit_pipeline.evaluation.report.learning_curves import plot_learning_curves, table_learning_curves
from tacit_pipeline.evaluation.report.paper_tables import (
    attention_policies,
    sim_design_lines,
    table_approach,
    table_attention,
    table_controls,
    table_heldout,
    table_reach_success,
    table_sim_success,
    table_slopes,
)
from tacit_pipeline.evaluation.report.sources import SHADOW_MARK, mark_shadowed, sources_notes, table_sources
from tacit_pipeline.evaluation.report.stage_tables import table_controls_by_seed, table_failures, table_stages
from tacit_pipeline.evaluation.report.views import _split, _summary, _tasks, _without
from tacit_pipeline.evaluation.slopes import approach_rows, tracking_slopes
from tacit_pipeline.evaluation.trial_store import ATTENTION_FILE, StoredAttention


def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub pipe table of ``df`` (index as the first column)."""
    head = [df.index.name or ""] + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * len(df.columns)) + "|"]
    for idx, row in df.iterrows():
        lines.append("| " + " | ".join([str(idx)] + [str(v) for v in row]) + " |")
    if df.empty:
        lines.append("| " + " | ".join([MISSING] * len(head)) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- writing


def _save_fig(fig, path: Path, dpi: int) -> Path:
    return atomic_write_bytes(path, figure_png(fig, dpi=dpi))


def _stored_attention(att: pd.DataFrame, log: pd.DataFrame | None, attention: StoredAttention | None,
                      cfg: ReportConfig) -> tuple[pd.DataFrame, list[tuple]]:
    """The attention table's input (paper §V-A): ``att`` (from the per-step logs here) and, for every cell without a
    log here, the framewise medians of the frames its chosen summary stored; and the attention-policy cells of the
    primary split whose summary stored none and whose log is not here (named under the table)."""
    if attention is None:
        return att, []
    keys = list(ts.CELL_FIELDS)
    logged = set() if log is None or log.empty else {
        (str(t), str(sp), str(p), int(sd)) for t, sp, p, sd in
        log.assign(split=log["split"] if "split" in log else cfg.primary_split)[keys].drop_duplicates()
        .itertuples(index=False)}
    frames = _without(attention.frames, cfg.control_only_tasks)
    cell = [(str(t), str(sp), str(p), int(sd)) for t, sp, p, sd in frames[keys].itertuples(index=False)]
    frames = frames[[c not in logged for c in cell]]
    if len(frames):
        if "split" not in att.columns:
            att = att.assign(split=cfg.primary_split)
        att = pd.concat([att, ev.attention_summary_from_frames(frames)], ignore_index=True)
    shown = set(attention_policies(cfg))
    gone = [c for c in attention.unstored if (c[0], c[1], c[2], int(c[3])) not in logged and c[2] in shown
            and c[1] == cfg.primary_split and c[0] not in cfg.control_only_tasks]
    return att, gone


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
                  summaries: pd.DataFrame | None = None, sources: pd.DataFrame | None = None,
                  attention: StoredAttention | None = None, action_frames: FrameInputs | None = None) -> dict:
    """Render every table and figure into ``out_dir`` (Markdown ``report.md``, one CSV per
    table, PNG figures) and return ``{"markdown": str, "files": [str]}``. ``curves`` adds the
    learning-curve table and figure; ``notice`` is printed under the title (e.g. a smoke-test label).
    ``summaries`` (per-trial rows, ``trial_store.select_sources``) replaces summarising
    ``trials_df``, which then feeds only what needs per-step logs (the distance figure, the
    attention table); ``sources`` (its second result) adds the Sources table and marks the cells
    that other summaries would also feed. ``attention`` (``trial_store.selected_attention``: the kept attention
    frames the chosen summaries stored) feeds the attention table for every cell without a per-step log here,
    computed as from the log (``metrics.attention_summary_from_frames``); a cell whose summary stored none is named
    under the table. ``action_frames`` (every stored summary, whatever the report's filters) adds one action-frame
    table per task it holds (``report.frames``: the paper's absolute joint targets against state-relative
    actions)."""
    cfg = config or ReportConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    full = _summary(trials_df if summaries is None else None, cfg) if summaries is None or summaries.empty \
        else summaries
    # trials given for Table VI alone (``cfg.control_only_tasks``): every other table, figure and note leaves them out
    summary, trials_df = _without(full, cfg.control_only_tasks), _without(trials_df, cfg.control_only_tasks)
    has_log = trials_df is not None and not trials_df.empty
    has_trials = not summary.empty
    # Table III and the offsets figure: the paper's closest approach only (``slopes.approach_rows``)
    approach, approach_gone = approach_rows(summary, trials_df if has_log else None, cfg.eval)
    slopes = tracking_slopes(approach, cfg.eval) if not approach.empty else pd.DataFrame(
        columns=["task", "policy", "seed", "axis", "beta", "ci_low", "ci_high"])
    att = ev.attention_error_summary(trials_df, cfg.eval) if has_log and all(
        c in trials_df for c in ev.ATTENTION_COLUMNS) else pd.DataFrame(
        columns=["task", "policy", "seed", "centroid_median", "peak_median", "n_frames", "n_trials"])
    att, att_gone = _stored_attention(att, trials_df if has_log else None, attention, cfg)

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
         + "/".join(map(str, cfg.seeds)), table_controls(full, cfg)),
        ("table6_controls_by_seed", f"Table VI by training seed ({stats.replace('baseline', 'control')})",
         table_controls_by_seed(full, cfg)),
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
         table_attention(att, cfg, tasks=list(dict.fromkeys(tasks + _tasks(att, cfg))))),
        ("table_coverage", "Label coverage", table_coverage(coverage)),
    ]
    if curves is not None and not curves.empty:
        tables.append(("table_learning_curves", "Learning curves: one training run per policy, snapshots evaluated "
                       "closed loop", table_learning_curves(curves)))
    md = ["# TACIT: closed-loop results from our runs", ""]
    notices = ([notice] if notice else []) + smoke_test_notices(full, cfg)
    for n in notices:
        md += [f"> {n}", ""]
    if not full.empty:
        n_trials = len(full)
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
               "time figures need per-step logs; the attention table reads them where they exist, else the attention "
               f"frames a summary stored ({ATTENTION_FILE}). Per-step logs exist on this machine for: "
               + ("; ".join(logged) if logged else "none") + ".", ""]
    notes = blind_notes(summary, slopes, cfg)
    if notes:  # per metric, whether a policy blind to the object already passes it (report.blind)
        md += [f"## Object-blind reference ({cfg.blind.label})", "",
               "The centre demonstration's actions replayed whatever the scene (docs/evaluation.md); per metric, "
               "whether it already passes:", ""] + [f"- {n}" for n in notes] + [""]
    shadowed = [] if sources is None or sources.empty else \
        [tuple(r) for r in sources.loc[sources["used"] & (sources["candidates"] > 1),
                                       ["task", "split", "policy", "seed"]].itertuples(index=False)]
    for name, title, tab in tables:
        if shadowed:
            tab = mark_shadowed(name, tab, shadowed, cfg)
        csv = tab.to_csv().encode()
        files.append(atomic_write_bytes(out / f"{name}.csv", csv))
        md += [f"## {title}", "", markdown_table(tab), ""]
        if name == "table3_slopes" and approach_gone:
            md += [f"Not in Table III ({MISSING}): " + "; ".join(
                f"{t} {sp} {_label(p)} seed {int(sd)}" for t, sp, p, sd in approach_gone)
                + ". Their stored summaries hold the closest approach of an earlier rule (against the moving object, "
                "not the located start o_j) and their per-step logs are not on this machine; a rollout run again "
                "fills them.", ""]
        if name == "table_attention" and att_gone:
            md += [f"Not in this table ({MISSING}): " + "; ".join(
                f"{t} {sp} {_label(p)} seed {int(sd)}" for t, sp, p, sd in att_gone)
                + ". Their stored summaries were written before a summary stored its attention frames "
                f"({ATTENTION_FILE}), so their frames were not stored, and their per-step logs are not on this "
                "machine; a rollout run again fills them.", ""]
        if name == "table4_sim_success":
            design = sim_design_lines(summary, cfg)
            md += (["Design of these runs:", ""] + [f"- {line}" for line in design] + [""] if design else
                   [f"No simulation-benchmark task was run (design: seeds {', '.join(map(str, cfg.eval_seeds))}, each "
                    "traversing the placement set; the paper's is three sweeps per seed).", ""])

    frame_tasks = [] if action_frames is None else list(dict.fromkeys(
        str(e.cell[0]) for e in action_frames.entries if not e.local))
    for task in frame_tasks:  # their cells are chosen by their own rule (report.frames), never marked
        tab = table_action_frames(action_frames, task, cfg)
        files.append(atomic_write_bytes(out / f"table_action_frames_{task}.csv", tab.to_csv().encode()))
        md += [f"## Action frame: the paper's absolute joint targets against state-relative actions ({task}, "
               f"{cfg.primary_split}, seed {cfg.primary_seed}; {stats.split(';')[0]}; two-sided Fisher exact p "
               "between the frames)", "", markdown_table(tab), "",
               "Each cell is one stored summary of its frame, never pooled: of several, the one trained for the "
               "study's budget of that frame, then with the study's training step, then the one with the most trials, "
               "then the newest (docs/results-store.md). Shown:", ""]
        md += [f"- {n}" for n in frame_notes(action_frames, task, cfg)] + [""]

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
            if not approach.empty and (approach["task"] == task).any():
                figs.append((f"fig_offsets_{task}.png", f"{task}: palm offsets at closest approach",
                             plot_closest_offsets(approach, task, cfg)))
    if not full.empty:  # every trial the report reads, Table VI's alone included
        files.append(atomic_write_bytes(out / "trial_summary.csv", full.to_csv(index=False).encode()))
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
