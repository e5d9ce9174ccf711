"""The action-frame table (report.frames): per policy, the paper's absolute joint targets against state-relative
actions from the stored primary cells at seed 1, one summary per (policy, frame), the budget of each said, the
object-blind reference beside them; counts with Wilson intervals and Fisher p between the frames."""
from __future__ import annotations

import pandas as pd

from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.metrics import summarise_trials
from tacit_pipeline.evaluation.report.frames import REFERENCE_TRAINED, FrameInputs, frame_notes, table_action_frames
from tacit_pipeline.evaluation.report.render import render_report
from tests.test_report import block
from tests.test_trial_store import CFG, DESIGN, PROV, SETTINGS


def _put(reports, task, policy, seed, n, reach, success, lifted=None, frame="absolute", budget=8000, date=None,
         reference=False):
    s = summarise_trials(pd.DataFrame(block(task, policy, seed, n, reach, success)))
    if lifted is not None:
        s["stage_lifted"] = s["trial"] < lifted
    st = dict(SETTINGS, action_frame=frame, budget_steps=budget)
    if reference:
        st = {"reference": "object-blind replay", "sim": SETTINGS["sim"]}
    prov = dict(PROV, date=date or PROV["date"])
    return ts.write_summary(reports, s, task=task, policy=policy, seed=seed, split="primary", design=DESIGN,
                            settings=st, provenance=prov)


def _store(tmp_path):
    _put(tmp_path, "ball", "tacit", 1, 30, 30, 20, lifted=24)
    _put(tmp_path, "ball", "tacit", 1, 30, 28, 5, lifted=12, frame="relative")
    # more trials and newer, but not the study's budget of its frame: left out
    _put(tmp_path, "ball", "tacit", 1, 40, 40, 40, lifted=40, frame="relative", budget=2000,
         date="2026-06-01T00:00:00+00:00")
    _put(tmp_path, "ball", "tacit", 2, 30, 0, 0, lifted=0)  # seed 2: not the table's
    _put(tmp_path, "ball", "a1_dp3", 1, 30, 4, 0, lifted=2, budget=2000)  # only a 2,000-step run of absolute
    _put(tmp_path, "ball", "a2_vt_fusion", 1, 30, 10, 3, lifted=10, frame="relative")  # relative only
    _put(tmp_path, "ball", "blind_replay", 0, 30, 30, 0, lifted=0, reference=True)
    _put(tmp_path, "peg", "tacit", 1, 10, 10, 4, frame="relative", budget=2000)
    return FrameInputs(entries=ts.read_store(tmp_path, ["ball", "peg"]), budgets={"absolute": 8000,
                                                                                "relative": 8000},
                       step_option="baseline")


def test_frames_side_by_side_one_summary_per_cell_budget_said(tmp_path):
    inputs = _store(tmp_path)
    t = table_action_frames(inputs, "ball", CFG)
    assert list(t.columns[:2]) == ["Trained (absolute)", "Trained (relative)"]
    assert [c for c in t.columns if c.startswith("placed")] == ["placed, absolute", "placed, relative",
                                                                "placed, p absolute vs. relative"]
    tacit = t.loc["TACIT"]
    assert tacit["Trained (absolute)"] == "8000 steps" and tacit["Trained (relative)"] == "8000 steps"
    assert tacit["reached, absolute"] == "30/30 (89–100 %)" and tacit["reached, relative"].startswith("28/30 (")
    assert tacit["lifted, absolute"].startswith("24/30 (") and tacit["lifted, relative"].startswith("12/30 (")
    assert tacit["placed, absolute"] == "20/30 (49–81 %)" and tacit["placed, relative"] == "5/30 (7–34 %)"
    assert tacit["placed, p absolute vs. relative"] == "< 0.001"  # Fisher 20/30 vs 5/30: p = 0.00018
    assert tacit["lifted, p absolute vs. relative"] == "0.003"  # 24/30 vs 12/30: p = 0.0032
    a1 = t.loc["A1 DP3"]
    assert a1["Trained (absolute)"] == "2000 steps" and a1["Trained (relative)"] == "—"
    assert a1["placed, absolute"].startswith("0/30 (") and a1["placed, relative"] == "—"
    assert a1["placed, p absolute vs. relative"] == "—"
    assert t.loc["A2 3D VT fusion", "reached, relative"].startswith("10/30 (")
    assert (t.loc["A2.5"] == "—").all()
    ref = t.loc["object-blind replay (reference)"]
    assert ref["Trained (absolute)"] == ref["Trained (relative)"] == REFERENCE_TRAINED
    assert ref["reached, absolute"] == ref["reached, relative"] == "30/30 (89–100 %)"
    assert ref["placed, p absolute vs. relative"] == "—"
    notes = frame_notes(inputs, "ball", CFG)
    assert any(n.startswith("TACIT, relative: ball/trials/tacit__seed1__primary__") and "30 trials; 1 other" in n
               for n in notes)
    assert any(n.startswith("The absolute column mixes training budgets: ") and "A1 DP3 2000" in n
               and "TACIT 8000" in n for n in notes)
    assert not any(n.startswith("The relative column mixes") for n in notes)
    # without a preferred budget the no-pooling rank decides: the most trials
    t = table_action_frames(FrameInputs(entries=inputs.entries), "ball", CFG)
    assert t.loc["TACIT", "placed, relative"].startswith("40/40 (") and t.loc["TACIT", "Trained (relative)"] == \
        "2000 steps"
    p = table_action_frames(inputs, "peg", CFG)
    assert [c for c in p.columns if c.endswith(", relative")] == ["reached, relative", "moved, relative",
                                                                   "inserted, relative"]
    assert p.loc["TACIT", "inserted, relative"].startswith("4/10 (") and p.loc["TACIT", "Trained (relative)"] == \
        "2000 steps"


def test_the_report_shows_the_frames_from_the_whole_store_whatever_its_frame(tmp_path):
    inputs = _store(tmp_path / "reports")
    summaries, sources = ts.select_sources(inputs.entries, budget=8000, action_frame="relative")
    res = render_report(None, None, tmp_path / "rep", CFG, summaries=summaries, sources=sources,
                        action_frames=inputs)
    md = res["markdown"]
    assert "## Action frame: the paper's absolute joint targets against state-relative actions (ball" in md
    t = pd.read_csv(tmp_path / "rep" / "table_action_frames_ball.csv", index_col=0)
    assert t.loc["TACIT", "placed, absolute"] == "20/30 (49–81 %)"  # the report itself shows relative runs only
    assert (tmp_path / "rep" / "table_action_frames_peg.csv").exists()
    t2 = pd.read_csv(tmp_path / "rep" / "table2_reach_success.csv", index_col=0)
    assert t2.loc["TACIT", "Ball success"] == "5/30"


def test_the_report_frames_are_the_policy_configs():
    from policies.config import ACTION_FRAMES

    assert tuple(CFG.frames) == tuple(ACTION_FRAMES)  # the paper's first
