"""The store of per-trial summaries (evaluation.trial_store) and their provenance (common.provenance):
round trip with dtypes, one directory per design/settings, atomic replacement, reports rendered from
the store alone, the no-pooling rule, and one-line errors for malformed files."""
from __future__ import annotations

import dataclasses
import json
import subprocess

import numpy as np
import pandas as pd
import pytest

from tacit_pipeline.common import atomic
from tacit_pipeline.common.provenance import ProvenanceConfig, capture_provenance, code_state, cpu_info
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.metrics import (
    ATTENTION_FRAME_FIELDS,
    EvalConfig,
    attention_frame_errors,
    summarise_trials,
)
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.paper_tables import table_reach_success
from tacit_pipeline.evaluation.report.render import render_report
from tacit_pipeline.evaluation.report.sources import sources_notes, table_sources
from tests.test_report import block, trial_rows

CFG = ReportConfig(eval=EvalConfig(n_resamples=200))
DESIGN = {"placements": [0, 1, 2, 3, 4], "trials_per_placement": 2, "session_seeds": [0, 1, 42], "horizon_s": 30.0,
          "control_rate_hz": 20.0, "n_action_steps": 8}
SETTINGS = {"profile": "cpu", "budget_steps": 2000, "schedule_steps": 4000, "lr_schedule": "cosine",
            "train_config": "aaaa1111", "observation": "bbbb2222",
            "sim": {"camera": [424, 240], "start_arm_jitter": 0.0}}
PROV = {"code": {"commit": "0123456789abcdef", "dirty": False},
        "cpu": {"model": "Test CPU", "isa": ["avx2"], "isa_known": True, "logical_cores": 2},
        "torch": "2.0", "python": "3.11", "date": "2026-01-02T03:04:05+00:00"}


def _log() -> pd.DataFrame:
    rows = []
    rows += block("ball", "tacit", 1, 30, 30, 20)
    rows += block("ball", "a2_vt_fusion", 1, 30, 4, 3)
    rows += block("ball", "a2_vt_fusion", 2, 30, 10, 3)
    rows += block("peg", "tacit", 1, 10, 10, 4, n_moved=8)
    for j, (p, r) in enumerate([(1, True), (1, True), (3, True), (3, False)]):
        rows += trial_rows("ball", "tacit", 1, j, p, r, split="heldout")
    return pd.DataFrame(rows)


def _store_cells(reports, log, design=DESIGN, settings=SETTINGS, prov=PROV) -> dict:
    """One stored summary per (task, split, policy, seed) of ``log``; their run ids by cell."""
    ids = {}
    for (task, split, policy, seed), g in log.groupby(["task", "split", "policy", "seed"]):
        rid = f"run-{task}-{split}-{policy}-{seed}"
        ts.write_summary(reports, summarise_trials(g), task=task, policy=policy, seed=int(seed), split=split,
                         design=design, settings=settings, provenance=prov, run_id=rid)
        ids[(task, split, policy, int(seed))] = rid
    return ids


def _one_summary(n=10, n_success=4) -> pd.DataFrame:
    s = summarise_trials(pd.DataFrame(block("ball", "tacit", 1, n, n, n_success)))
    s["stage_touched"] = s["trial"] % 2 == 0  # a bool column beyond the fixed ones
    s.loc[1, "first_activation_time"] = np.nan
    return s


def test_round_trip_keeps_values_dtypes_and_provenance(tmp_path):
    s = _one_summary()
    entry = ts.write_summary(tmp_path, s, task="ball", policy="tacit", seed=1, split="primary", design=DESIGN,
                             settings=SETTINGS, provenance=PROV, run_id="r1")
    digest = ts.settings_digest(DESIGN, SETTINGS)
    assert entry == tmp_path / "ball" / "trials" / f"tacit__seed1__primary__{digest}"
    assert sorted(p.name for p in entry.iterdir()) == ["run.json", "trials.csv"]
    [back] = ts.read_store(tmp_path, ["ball", "peg"])
    pd.testing.assert_frame_equal(back.trials, s, check_dtype=True)
    assert back.trials["reach"].dtype == bool and back.trials["stage_touched"].dtype == bool
    assert np.isnan(back.trials.loc[1, "first_activation_time"]) and back.trials["trial"].dtype == np.int64
    assert back.record["provenance"] == PROV and back.record["design"] == DESIGN and back.record["run_id"] == "r1"
    assert back.source == f"ball/trials/tacit__seed1__primary__{digest}"
    assert back.cell == ("ball", "primary", "tacit", 1)
    # no per-step data: one row per trial
    assert len((entry / "trials.csv").read_text().splitlines()) == len(s) + 1


def test_a_summary_of_another_key_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"trial summary ball/a1_dp3/seed1/primary: field 'policy': expected "
                                         r"'a1_dp3' in every row, got 'tacit'"):
        ts.write_summary(tmp_path, _one_summary(), task="ball", policy="a1_dp3", seed=1, split="primary",
                         design=DESIGN, settings=SETTINGS, provenance=PROV)


def test_other_settings_land_in_their_own_file_and_are_never_pooled(tmp_path):
    full = _one_summary(n=30, n_success=20)
    quick = _one_summary(n=10, n_success=10)
    quick_design = dict(DESIGN, placements=[0])
    a = ts.write_summary(tmp_path, full, task="ball", policy="tacit", seed=1, split="primary", design=DESIGN,
                         settings=SETTINGS, provenance=PROV)
    b = ts.write_summary(tmp_path, quick, task="ball", policy="tacit", seed=1, split="primary", design=quick_design,
                         settings=SETTINGS, provenance=dict(PROV, date="2026-02-01T00:00:00+00:00"))
    c = ts.write_summary(tmp_path, quick, task="ball", policy="tacit", seed=1, split="primary", design=DESIGN,
                         settings=dict(SETTINGS, budget_steps=4000), provenance=PROV)
    assert len({a, b, c}) == 3 and all(p.parent == a.parent for p in (b, c))
    summaries, sources = ts.select_sources(ts.read_store(tmp_path, ["ball"]))
    # the rule: most trials first; the 30-trial run is shown alone, not 50 pooled trials
    assert len(summaries) == 30 and set(summaries["source"]) == {f"ball/trials/{a.name}"}
    assert list(sources["used"]) == [True, False, False] and set(sources["candidates"]) == {3}
    assert set(sources.loc[~sources["used"], "shadowed_by"]) == {f"ball/trials/{a.name}"}
    md = render_report(None, None, tmp_path / "rep", CFG, summaries=summaries, sources=sources)["markdown"]
    assert "| TACIT | 10/10† | 10/10† | — | — |" not in md and "30/30†" in md and "20/30†" in md
    assert "50" not in table_reach_success(summaries, CFG).to_string()
    assert "## Sources" in md and all(p.name in md for p in (a, b, c))
    [note] = [line for line in md.splitlines() if line.startswith("- † ball primary TACIT seed 1")]
    assert f"show ball/trials/{a.name} (30 trials)" in note and f"ball/trials/{b.name} (10 trials)" in note
    assert "2000 of 4000" in md and "4000 of 4000" in md
    assert "1 placements x 2 x 3 seeds (0, 1, 42) = 6; 30 s at 20 Hz, 8 actions/call" in md
    # equal trial counts: the newest wins
    _, src = ts.select_sources([e for e in ts.read_store(tmp_path, ["ball"]) if e.record["trials"] == 10])
    assert src.loc[src["used"], "source"].item() == f"ball/trials/{b.name}"
    # a report of one budget shows runs of that budget only, whatever their trial count; the rest are listed
    summaries, src = ts.select_sources(ts.read_store(tmp_path, ["ball"]), budget=4000)
    assert src.loc[src["used"], "source"].item() == f"ball/trials/{c.name}" and len(summaries) == 10
    assert set(src.loc[~src["used"], "shadowed_by"]) == {ts.OTHER_BUDGET}
    assert any("2 stored summaries of another training budget (2000 steps) are not shown" in n
               for n in sources_notes(src))
    summaries, src = ts.select_sources(ts.read_store(tmp_path, ["ball"]), budget=8000)  # none of that budget
    assert summaries.empty and not src["used"].any() and len(src) == 3
    # a run of another training step (its settings name the option; a baseline run's record does not)
    d = ts.write_summary(tmp_path, quick, task="ball", policy="tacit", seed=1, split="primary", design=DESIGN,
                         settings=dict(SETTINGS, budget_steps=4000, step_option="max_pool+bf16"),
                         provenance=dict(PROV, date="2027-01-01T00:00:00+00:00"))
    summaries, src = ts.select_sources(ts.read_store(tmp_path, ["ball"]), budget=4000, step_option="baseline")
    assert src.loc[src["used"], "source"].item() == f"ball/trials/{c.name}"  # not the newer run of the option
    assert src.loc[src["source"] == f"ball/trials/{d.name}", "shadowed_by"].item() == ts.OTHER_STEP_OPTION
    assert any("1 stored summary of another training step is not shown" in n for n in sources_notes(src))
    _, src = ts.select_sources(ts.read_store(tmp_path, ["ball"]), budget=4000, step_option="max_pool+bf16")
    assert src.loc[src["used"], "source"].item() == f"ball/trials/{d.name}"
    tab = table_sources(src)  # the Sources table names each run's training step
    assert tab.loc[tab["File"] == f"ball/trials/{d.name}", "Training step"].item() == "max_pool+bf16"
    assert set(tab.loc[tab["File"] == f"ball/trials/{c.name}", ["Training step", "Used"]].iloc[0]) == \
        {"baseline", "no (another training step)"}


def test_a_report_of_one_action_frame_never_pools_the_other(tmp_path):
    """The paper's absolute joint targets and state-relative actions are two recipes: a report rendered for one
    frame shows its runs only and lists the other's, by name, in Sources."""
    quick = _one_summary(n=10, n_success=10)
    a = ts.write_summary(tmp_path, _one_summary(n=30), task="ball", policy="tacit", seed=1, split="primary",
                         design=DESIGN, settings=dict(SETTINGS, action_frame="relative"), provenance=PROV)
    b = ts.write_summary(tmp_path, quick, task="ball", policy="tacit", seed=1, split="primary", design=DESIGN,
                         settings=dict(SETTINGS, action_frame="absolute"), provenance=PROV)
    assert a.name != b.name  # the frame is in the digest as well as named
    entries = ts.read_store(tmp_path, ["ball"])
    assert {ts.action_frame_of(e) for e in entries} == {"absolute", "relative"}
    summaries, src = ts.select_sources(entries, action_frame="absolute")
    assert src.loc[src["used"], "source"].item() == f"ball/trials/{b.name}" and len(summaries) == 10
    assert src.loc[src["source"] == f"ball/trials/{a.name}", "shadowed_by"].item() == ts.OTHER_ACTION_FRAME
    assert any("1 stored summary of another action frame (relative) is not shown" in n for n in sources_notes(src))
    tab = table_sources(src)
    assert tab.loc[tab["File"] == f"ball/trials/{a.name}", ["Actions", "Used"]].iloc[0].tolist() == \
        ["relative", "no (another action frame)"]
    # without the filter the no-pooling rule still shows one of them, never both
    summaries, _ = ts.select_sources(entries)
    assert len(summaries) == 30


def test_every_committed_summary_names_its_action_frame():
    """The committed store: every record names its frame by name, and its digest covers it."""
    from pathlib import Path

    entries = ts.read_store(Path(__file__).resolve().parents[1] / "reports", ["ball", "peg", "peg_grid"])
    trained = [e for e in entries if not ts.is_reference(e)]  # the blind reference is trained in neither frame
    assert trained and all(ts.action_frame_of(e) in ("absolute", "relative") for e in trained)


def test_a_rerun_replaces_its_file_atomically(tmp_path, monkeypatch):
    kw = dict(task="ball", policy="tacit", seed=1, split="primary", design=DESIGN, settings=SETTINGS)
    first = ts.write_summary(tmp_path, _one_summary(10, 4), provenance=PROV, run_id="first", **kw)
    old_csv, old_json = (first / "trials.csv").read_bytes(), (first / "run.json").read_bytes()

    def crash(_root):
        raise OSError("disk gone")

    monkeypatch.setattr(atomic, "fsync_tree", crash)  # the writer fails after writing the temporary
    with pytest.raises(OSError, match="disk gone"):
        ts.write_summary(tmp_path, _one_summary(10, 9), provenance=PROV, run_id="second", **kw)
    assert (first / "trials.csv").read_bytes() == old_csv and (first / "run.json").read_bytes() == old_json
    assert [p.name for p in first.parent.iterdir()] == [first.name]  # no temporary left beside it
    monkeypatch.undo()
    again = ts.write_summary(tmp_path, _one_summary(10, 9), provenance=dict(PROV, date="2026-03-01T00:00:00+00:00"),
                             run_id="second", **kw)
    assert again == first and [p.name for p in first.parent.iterdir()] == [first.name]
    [e] = ts.read_store(tmp_path, ["ball"])
    assert e.record["run_id"] == "second" and int(e.trials["success"].sum()) == 9


@pytest.mark.slow
def test_table3_reads_the_papers_closest_approach_only(tmp_path):
    """A summary stored with the earlier closest approach (no ``approach_rule``) is summarised again from its
    per-step log where that exists here, and otherwise left out of Table III with a line that says so."""
    log = _log()
    log = log[(log["task"] == "ball") & (log["split"] == "primary")]
    for (policy, seed), g in log.groupby(["policy", "seed"]):
        old = summarise_trials(g).drop(columns=["approach_rule"])
        old["q_x"] = 0.0  # what the earlier rule stored does not reach Table III
        ts.write_summary(tmp_path / "reports", old, task="ball", policy=policy, seed=int(seed), split="primary",
                         design=DESIGN, settings=SETTINGS, provenance=PROV)
    summaries, sources = ts.select_sources(ts.read_store(tmp_path / "reports", ["ball"]))
    render_report(log, None, tmp_path / "fresh", CFG)
    with_logs = render_report(log[log["policy"] == "tacit"], None, tmp_path / "a", CFG, summaries=summaries,
                              sources=sources)
    t3 = pd.read_csv(tmp_path / "a" / "table3_slopes.csv", index_col=0)
    t3_fresh = pd.read_csv(tmp_path / "fresh" / "table3_slopes.csv", index_col=0)
    assert t3.loc["ball x", "TACIT"] == t3_fresh.loc["ball x", "TACIT"] != "—"  # from TACIT's per-step log
    assert t3.loc["ball x", "A2 3D VT fusion"] == "—"  # its log is gone
    [line] = [x for x in with_logs["markdown"].splitlines() if x.startswith("Not in Table III")]
    assert "ball primary A2 3D VT fusion seed 1" in line and "seed 2" in line and "TACIT" not in line


@pytest.mark.slow
def test_report_from_summaries_alone_matches_the_report_from_logs(tmp_path):
    log = _log()
    _store_cells(tmp_path / "reports", log)
    summaries, sources = ts.select_sources(ts.read_store(tmp_path / "reports", ["ball", "peg"]))
    from_logs = render_report(log, None, tmp_path / "a", CFG)
    from_store = render_report(None, None, tmp_path / "b", CFG, summaries=summaries, sources=sources)
    for name in ("table2_reach_success", "table6_controls", "table_heldout", "table3_slopes", "table_approach"):
        a = pd.read_csv(tmp_path / "a" / f"{name}.csv", index_col=0)
        b = pd.read_csv(tmp_path / "b" / f"{name}.csv", index_col=0)
        pd.testing.assert_frame_equal(a, b)
    t2 = pd.read_csv(tmp_path / "b" / "table2_reach_success.csv", index_col=0)
    assert t2.loc["TACIT", "Ball success"] == "20/30" and t2.loc["A2 3D VT fusion", "Ball reach"] == "4/30"
    names = {p.rsplit("/", 1)[-1] for p in from_store["files"]}
    assert "fig_offsets_ball.png" in names and "fig_distance_ball.png" not in names  # no per-step logs here
    assert "exist on this machine for: none" in from_store["markdown"]
    assert "fig_distance_ball.png" in {p.rsplit("/", 1)[-1] for p in from_logs["files"]}
    tables = from_store["markdown"].split("## Table II")[1].split("## Sources")[0]
    assert "†" not in tables  # one summary per cell: nothing marked


def test_local_logs_fill_only_cells_without_a_stored_summary(tmp_path):
    log = _log()
    ball = log[(log.task == "ball") & (log.split == "primary") & (log.policy == "tacit")]
    ids = _store_cells(tmp_path, ball)
    stored_log = ball.assign(run_id=ids[("ball", "primary", "tacit", 1)])
    legacy_same_cell = ball.copy()  # an earlier run of the same cell, no run id: shadowed by the stored one
    legacy_a2 = log[(log.task == "ball") & (log.policy == "a2_vt_fusion") & (log.seed == 1)]  # nothing stored
    local = {"data/x/tacit_seed1.parquet": stored_log, "data/old/tacit_seed1.parquet": legacy_same_cell,
             "data/x/a2_vt_fusion_seed1.parquet": legacy_a2}
    entries = ts.read_store(tmp_path, ["ball"])
    entries += ts.unstored_logs(local, entries)
    assert sorted(e.source for e in entries if e.local) == ["local log data/old/tacit_seed1.parquet",
                                                            "local log data/x/a2_vt_fusion_seed1.parquet"]
    summaries, sources = ts.select_sources(entries)
    used = sources.loc[sources["used"]].set_index("policy")["source"]
    assert used["tacit"].startswith("ball/trials/") and used["a2_vt_fusion"].startswith("local log")
    assert len(summaries) == 60
    logs = ts.selected_logs(local, summaries)  # the stored run's log and the A2 log, not the shadowed one
    assert len(logs) == len(stored_log) + len(legacy_a2) and "run_id" not in logs
    md = render_report(logs, None, tmp_path / "rep", CFG, summaries=summaries, sources=sources)["markdown"]
    assert "| TACIT | 30/30† | 20/30† |" in md and "| A2 3D VT fusion | 4/30 | 3/30 |" in md
    assert "exist on this machine for: ball primary A2 3D VT fusion seed 1; ball primary TACIT seed 1" in md


def test_a_column_one_summary_lacks_is_missing_there_not_false(tmp_path):
    with_stage = _one_summary()
    without = summarise_trials(pd.DataFrame(block("ball", "a2_vt_fusion", 1, 10, 10, 4)))
    other_task = summarise_trials(pd.DataFrame(block("peg", "tacit", 1, 10, 10, 4)))
    assert "stage_touched" not in without and "stage_touched" not in other_task
    for summary, task, policy in ((with_stage, "ball", "tacit"), (without, "ball", "a2_vt_fusion"),
                                  (other_task, "peg", "tacit")):
        ts.write_summary(tmp_path, summary, task=task, policy=policy, seed=1, split="primary", design=DESIGN,
                         settings=SETTINGS, provenance=PROV)
    summaries, sources = ts.select_sources(ts.read_store(tmp_path, ["ball", "peg"]))
    assert summaries["stage_touched"].dtype == "boolean"
    assert summaries.loc[summaries.policy == "a2_vt_fusion", "stage_touched"].isna().all()
    assert int(summaries["stage_touched"].sum()) == int(with_stage["stage_touched"].sum())
    lacks = sources.set_index(["task", "policy"])["lacks"]
    assert "stage_touched" in lacks.loc[("ball", "a2_vt_fusion")].split(", ")
    assert lacks.loc[("peg", "tacit")] == ""  # ball's stages are not a column peg's summary lacks
    assert any("lacks the column(s)" in n and "stage_touched" in n for n in sources_notes(sources))


@pytest.mark.parametrize("edit, field, expected", [
    (lambda e: (e / "trials.csv").write_text((e / "trials.csv").read_text().replace(",True,", ",maybe,", 1)),
     "reach", r"expected True or False \(row 1\), got 'maybe'"),
    (lambda e: (e / "trials.csv").write_text((e / "trials.csv").read_text().replace("\nball,primary,tacit,1,0,",
                                                                                    "\nball,primary,tacit,1,x,", 1)),
     "trial", r"expected an integer \(row 1\), got 'x'"),
    (lambda e: _edit_json(e, lambda r: r.pop("design")), "design", "expected the field"),
    (lambda e: _edit_json(e, lambda r: r["settings"].update(budget_steps=9)), "digest",
     "expected '[0-9a-f]{8}' \\(the digest of its design and settings\\)"),
    (lambda e: _edit_json(e, lambda r: r.update(trials=11)), "trials", r"expected 11 rows \(run.json\), got 10"),
])
def test_a_malformed_summary_is_one_line_naming_file_field_and_expectation(tmp_path, edit, field, expected):
    entry = ts.write_summary(tmp_path, _one_summary(), task="ball", policy="tacit", seed=1, split="primary",
                             design=DESIGN, settings=SETTINGS, provenance=PROV)
    edit(entry)
    with pytest.raises(ValueError) as info:
        ts.read_store(tmp_path, ["ball"])
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"trial summary {entry}/"), msg
    assert f"field '{field}': " in msg, msg
    import re
    assert re.search(expected, msg), msg


def _edit_json(entry, change):
    rec = json.loads((entry / "run.json").read_text())
    change(rec)
    (entry / "run.json").write_text(json.dumps(rec))


def test_code_state_of_a_checkout_and_of_none(tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    repo.mkdir()
    run = dict(cwd=repo, check=True, capture_output=True)
    subprocess.run(["git", "init", "-q"], **run)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "reports").mkdir()
    (repo / "reports" / "r.csv").write_text("a\n")
    subprocess.run(["git", "add", "."], **run)
    subprocess.run(["git", "-c", "user.email=a@b", "-c", "user.name=a", "commit", "-qm", "c"], **run)
    head = subprocess.run(["git", "rev-parse", "HEAD"], text=True, **run).stdout.strip()
    assert code_state(repo, exclude=(repo / "reports",)) == {"commit": head, "dirty": False}
    (repo / "reports" / "r.csv").write_text("b\n")  # the run's own outputs do not make the code dirty
    assert code_state(repo, exclude=(repo / "reports",))["dirty"] is False
    assert code_state(repo)["dirty"] is True
    (repo / "code.py").write_text("x = 2\n")
    assert code_state(repo, exclude=(repo / "reports",)) == {"commit": head, "dirty": True}
    assert code_state(tmp_path / "nowhere") == {"commit": "unknown", "dirty": None}
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no git at all
    assert code_state(repo) == {"commit": "unknown", "dirty": None}
    prov = capture_provenance(repo)
    assert prov["code"]["commit"] == "unknown" and prov["date"].endswith("+00:00")


def test_cpu_info_reads_the_model_and_the_isa_flags(tmp_path):
    f = tmp_path / "cpuinfo"
    f.write_text("processor\t: 0\nmodel name\t: Some Xeon\nflags\t\t: fpu sse avx2 avx512f amx_tile\n\n"
                 "processor\t: 1\nmodel name\t: Some Xeon\nflags\t\t: fpu\n")
    info = cpu_info(ProvenanceConfig(cpuinfo_path=str(f)))
    assert info["model"] == "Some Xeon" and info["isa"] == ["avx2", "avx512f", "amx_tile"] and info["isa_known"]
    none = cpu_info(ProvenanceConfig(cpuinfo_path=str(tmp_path / "absent")))
    assert none["isa"] == [] and not none["isa_known"] and none["model"]


def test_the_study_report_renders_one_table_vi_over_ball_and_peg_grid(tmp_path):
    """The study's report (benchmark/report) reads ball's store for Table VI alone: a ball seed-1 control cell and a
    peg_grid one are rows of its one Table VI, while Table II and the stage tables stay the benchmark tasks'."""
    from assets.evaluation import benchmark_report_config

    rows = block("ball", "tacit_contact", 1, 30, 29, 12) + block("peg_grid", "tacit_contact", 1, 9, 9, 4, n_moved=7)
    rows += block("peg_grid", "tacit", 1, 9, 9, 5, n_moved=9)
    _store_cells(tmp_path, pd.DataFrame(rows))
    cfg = benchmark_report_config(("fruit", "cube", "peg_grid", "handover"), ("ball", "peg_grid"))
    assert cfg.control_tasks == ("peg_grid", "ball") and cfg.control_only_tasks == ("ball",)  # the paper's order
    cfg = dataclasses.replace(cfg, eval=CFG.eval)
    summaries, sources = ts.select_sources(ts.read_store(tmp_path, ["fruit", "cube", "peg_grid", "handover", "ball"]))
    res = render_report(None, None, tmp_path / "rep", cfg, summaries=summaries, sources=sources)
    t6 = pd.read_csv(tmp_path / "rep" / "table6_controls.csv", index_col=0)
    assert list(t6.index) == ["Peg grid moved (/9)", "Peg grid inserted (/9)", "Ball reached (/30)",
                              "Ball placed (/30)"]
    assert t6.loc["Ball reached (/30)", "TACIT-contact"] == "29, —, —"
    assert t6.loc["Ball placed (/30)", "TACIT-contact"] == "12, —, —"
    assert t6.loc["Peg grid moved (/9)", "TACIT-contact"] == "7, —, —" and t6.loc["Peg grid moved (/9)", "TACIT"] == \
        "9, —, —"
    by_seed = pd.read_csv(tmp_path / "rep" / "table6_controls_by_seed.csv", index_col=0)
    assert by_seed.loc["Ball reached, seed 1", "TACIT-contact"].startswith("29/30 (")
    assert by_seed.loc["Peg grid inserted, seed 1", "TACIT"].startswith("5/9 (")
    # ball's trials feed Table VI alone: Table II, the stage, failure and approach tables show no ball count
    t2 = pd.read_csv(tmp_path / "rep" / "table2_reach_success.csv", index_col=0)
    assert (t2[["Ball reach", "Ball success"]] == "—").all().all() and t2.loc["TACIT", "Peg grid reach"] == "9/9"
    for name in ("table_stages_ball", "table_failures_ball", "table_approach"):
        tab = pd.read_csv(tmp_path / "rep" / f"{name}.csv", index_col=0)
        ball = tab[tab.index.str.startswith("ball")] if name == "table_approach" else tab
        assert (ball.astype(str) == "—").all().all(), name
    blind = res["markdown"].split("## Object-blind reference")[1].split("\n## ")[0]
    assert "peg_grid" in blind and "ball" not in blind  # the reference notes too stay the benchmark tasks'
    assert sources.set_index(["task", "policy"]).loc[("ball", "tacit_contact"), "used"]
    assert len(pd.read_csv(tmp_path / "rep" / "trial_summary.csv")) == 48  # every trial read, Table VI's included


def _attention_log() -> pd.DataFrame:
    rows = block("ball", "tacit", 1, 10, 10, 4) + block("ball", "a2_5_attention_unsupervised", 2, 5, 5, 1)
    rows += block("ball", "a2_vt_fusion", 1, 5, 2, 0)  # no attention outputs: an empty attention.csv
    log = pd.DataFrame(rows)
    # a trial whose attention stops early and whose first touch comes at 4 s: fewer kept frames than the others
    t0 = (log.policy == "tacit") & (log.trial == 0)
    log.loc[t0 & (log.time >= 4), "tactile_active"] = True
    log.loc[t0 & (log.time == 2), ["attn_centroid_x", "attn_peak_x"]] = np.nan
    log.loc[t0 & (log.time == 1), "attn_centroid_z"] = 0.5  # an outlier frame the median must see exactly once
    return log


def _store_with_attention(reports, log) -> None:
    for (task, split, policy, seed), g in log.groupby(["task", "split", "policy", "seed"]):
        ts.write_summary(reports, summarise_trials(g), task=task, policy=policy, seed=int(seed), split=split,
                         design=DESIGN, settings=SETTINGS, provenance=PROV, attention=attention_frame_errors(g))


def test_attention_frames_round_trip_in_the_same_entry(tmp_path):
    log = _attention_log()
    g = log[log.policy == "tacit"]
    frames = attention_frame_errors(g)
    assert len(frames) == 10 * 10 - 6 - 1  # t = 0..9 s, trial 0 touched at 4 s and one frame without attention
    entry = ts.write_summary(tmp_path, summarise_trials(g), task="ball", policy="tacit", seed=1, split="primary",
                             design=DESIGN, settings=SETTINGS, provenance=PROV, attention=frames)
    assert sorted(p.name for p in entry.iterdir()) == ["attention.csv", "run.json", "trials.csv"]
    assert json.loads((entry / "run.json").read_text())["attention"] == {"file": "attention.csv", "frames": 93}
    [back] = ts.read_store(tmp_path, ["ball"])
    pd.testing.assert_frame_equal(back.attention, frames[list(ATTENTION_FRAME_FIELDS)])
    assert str(back.attention["trial"].dtype) == "int64"
    with pytest.raises(ValueError, match="attention field 'trial': expected a trial of the summary, got 99"):
        ts.write_summary(tmp_path, summarise_trials(g), task="ball", policy="tacit", seed=1, split="primary",
                         design=DESIGN, settings=SETTINGS, provenance=PROV, attention=frames.assign(trial=99))
    with pytest.raises(ValueError, match="attention field 'policy': expected 'tacit' in every row"):
        ts.write_summary(tmp_path, summarise_trials(g), task="ball", policy="tacit", seed=1, split="primary",
                         design=DESIGN, settings=SETTINGS, provenance=PROV, attention=frames.assign(policy="x"))


def test_the_attention_table_from_stored_frames_equals_the_one_from_logs(tmp_path):
    log = _attention_log()
    _store_with_attention(tmp_path / "reports", log)
    old = log[log.policy == "tacit"].assign(policy="tacit_contact")  # stored before attention.csv
    ts.write_summary(tmp_path / "reports", summarise_trials(old), task="ball", policy="tacit_contact", seed=1,
                     split="primary", design=DESIGN, settings=SETTINGS, provenance=PROV)
    entries = ts.read_store(tmp_path / "reports", ["ball"])
    summaries, sources = ts.select_sources(entries)
    stored = ts.selected_attention(entries, summaries)
    assert stored.unstored == (("ball", "primary", "tacit_contact", 1),)
    from_logs = render_report(log, None, tmp_path / "a", CFG)
    from_store = render_report(None, None, tmp_path / "b", CFG, summaries=summaries, sources=sources,
                               attention=stored)
    a = pd.read_csv(tmp_path / "a" / "table_attention.csv", index_col=0)
    b = pd.read_csv(tmp_path / "b" / "table_attention.csv", index_col=0)
    pd.testing.assert_frame_equal(a, b)  # TACIT-contact: no log there, no frames stored here
    assert b.loc["ball TACIT seed 1", "Frames"] == "93" and b.loc["ball A2.5 seed 2", "Frames"] == "50"
    assert b.loc["ball TACIT seed 1", "Centroid error (mm)"] == "20.0"  # the outlier frame is one of 93
    assert (b.loc["ball TACIT-contact seed 1"].astype(str) == "—").all()
    [note] = [x for x in from_store["markdown"].splitlines() if x.startswith("Not in this table")]
    assert "ball primary TACIT-contact seed 1" in note and "were not stored" in note and "TACIT seed" not in \
        note.replace("TACIT-contact", "")
    assert "Not in this table" not in from_logs["markdown"]
    # with the log of a cell here, the log feeds it (and the stored frames of the others fill the rest)
    mixed = render_report(log[log.policy == "tacit"], None, tmp_path / "c", CFG, summaries=summaries,
                          sources=sources, attention=stored)
    c = pd.read_csv(tmp_path / "c" / "table_attention.csv", index_col=0)
    pd.testing.assert_frame_equal(c, b)
    assert "Not in this table" in mixed["markdown"]


@pytest.mark.parametrize("edit, file, field, expected", [
    (lambda e: (e / "attention.csv").write_text((e / "attention.csv").read_text().replace("\n0,", "\n0x,", 1)),
     "attention.csv", "trial", r"expected an integer \(row 1\), got '0x'"),
    (lambda e: (e / "attention.csv").write_text(_cell_edit((e / "attention.csv").read_text(), 2, "-0.01")),
     "attention.csv", "centroid_err", r"expected a finite distance >= 0 \(row 1\), got '-0.01'"),
    (lambda e: (e / "attention.csv").write_text(_cell_edit((e / "attention.csv").read_text(), 3, "")),
     "attention.csv", "peak_err", r"expected a finite distance >= 0 \(row 1\), got ''"),
    (lambda e: (e / "attention.csv").write_text(_cell_edit((e / "attention.csv").read_text(), 0, "7")),
     "attention.csv", "trial", r"expected a trial of trials.csv \(row 1\), got '7'"),
    (lambda e: (e / "attention.csv").unlink(), "attention.csv", "file", "expected attention.csv"),
    (lambda e: _edit_json(e, lambda r: r.pop("attention")), "run.json", "attention",
     "expected a record of the attention.csv"),
    (lambda e: _edit_json(e, lambda r: r["attention"].update(frames=3)), "attention.csv", "frames",
     r"expected 3 rows \(run.json\), got 63"),
    (lambda e: (e / "attention.csv").write_text((e / "attention.csv").read_text().replace("peak_err", "peak", 1)),
     "attention.csv", "columns", "expected exactly trial, time, centroid_err, peak_err"),
])
def test_a_malformed_attention_file_is_one_line_naming_file_field_and_expectation(tmp_path, edit, file, field,
                                                                                   expected):
    log = _attention_log()
    g = log[(log.policy == "tacit") & (log.trial < 7)]  # trials 0..6: trial 7 is not one of this entry
    entry = ts.write_summary(tmp_path, summarise_trials(g), task="ball", policy="tacit", seed=1, split="primary",
                             design=DESIGN, settings=SETTINGS, provenance=PROV, attention=attention_frame_errors(g))
    edit(entry)
    with pytest.raises(ValueError) as info:
        ts.read_store(tmp_path, ["ball"])
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"trial summary {entry}/{file}: field '{field}': "), msg
    import re
    assert re.search(expected, msg), msg


def _cell_edit(text: str, column: int, value: str) -> str:
    """``text`` (a CSV) with the first data row's ``column`` set to ``value``."""
    lines = text.split("\n")
    cells = lines[1].split(",")
    cells[column] = value
    lines[1] = ",".join(cells)
    return "\n".join(lines)
