"""Where the report's numbers came from (``evaluation.trial_store``, ``docs/results-store.md``): the Sources table
(one row per stored summary or local log: file, commit, date, CPU, torch, profile, budget, trial design, whether
a cell shows it), the notes on cells that several summaries would feed, and ``mark_shadowed``, which puts
``SHADOW_MARK`` after every count of such a cell in the other tables (the no-pooling rule)."""
from __future__ import annotations

import pandas as pd

from tacit_pipeline.common.tasks import benchmark_label
from tacit_pipeline.evaluation.report.config import (
    MISSING,
    ReportConfig,
    _label,
    _measure_label,
    _task_name,
)
from tacit_pipeline.evaluation.report.views import _measures
from tacit_pipeline.evaluation.trial_store import OTHER_ACTION_FRAME, OTHER_BUDGET, OTHER_STEP_OPTION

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
    per local log without one) with its file, commit, date, CPU, torch, profile, training step, training budget,
    trial design and settings digest; "used" says which one a cell shows (the no-pooling rule)."""
    cols = ["Trials", "File", "Commit", "Date", "CPU", "torch", "Profile", "Actions", "Training step",
            "Budget (steps)", "Design", "Used"]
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
        left_out = {OTHER_BUDGET: "no (another training budget)", OTHER_STEP_OPTION: f"no ({OTHER_STEP_OPTION})",
                    OTHER_ACTION_FRAME: f"no ({OTHER_ACTION_FRAME})"}
        used = "yes" if r["used"] else left_out.get(r["shadowed_by"], f"no (the cell shows {r['shadowed_by']})")
        rows.append([str(int(r["trials"])), r["source"], commit, date, cpu,
                     r["torch"] if isinstance(r["torch"], str) else MISSING,
                     r["profile"] if isinstance(r["profile"], str) else MISSING,
                     r["action_frame"] if isinstance(r.get("action_frame"), str) else MISSING,
                     r["step_option"] if isinstance(r.get("step_option"), str) else MISSING, budget,
                     _design_text(r["design"]), used])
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
    other = sources[sources["shadowed_by"] == OTHER_BUDGET]
    if len(other):
        shown = sorted({int(b) for b in sources.loc[sources["used"], "budget_steps"].dropna()})
        out.append(f"{len(other)} stored summar{'y' if len(other) == 1 else 'ies'} of another training budget "
                   f"({', '.join(sorted({str(b) for b in other['budget_steps']}))} steps) "
                   f"{'is' if len(other) == 1 else 'are'} not shown: the tables compare runs of one budget"
                   + (f" ({', '.join(map(str, shown))} steps)" if shown else "")
                   + "; a report rendered with that budget's settings shows them.")
    other = sources[sources["shadowed_by"] == OTHER_STEP_OPTION]
    if len(other):
        out.append(f"{len(other)} stored summar{'y' if len(other) == 1 else 'ies'} of another training step "
                   f"{'is' if len(other) == 1 else 'are'} not shown: the tables compare runs trained with one step "
                   "option (docs/performance.md); a report rendered with that option's settings shows them.")
    other = sources[sources["shadowed_by"] == OTHER_ACTION_FRAME]
    if len(other):
        frames = sorted({str(f) for f in other["action_frame"] if isinstance(f, str)}) or ["unrecorded"]
        out.append(f"{len(other)} stored summar{'y' if len(other) == 1 else 'ies'} of another action frame "
                   f"({', '.join(frames)}) {'is' if len(other) == 1 else 'are'} not shown: the tables compare "
                   "policies of one action parameterisation; a report rendered with that frame's settings "
                   "(TACIT_ACTION_FRAME) shows them, and docs/results.md sets the two recipes side by side.")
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
                        "table4_sim_success": [(benchmark_label(task), lab)],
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
