"""Report tables and figures from hand-built trial logs with known counts."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tacit_pipeline.common.figures import project_points
from tacit_pipeline.evaluation.metrics import EvalConfig, attention_error_summary
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.coverage import table_coverage
from tacit_pipeline.evaluation.report.figures import distance_curves
from tacit_pipeline.evaluation.report.paper_tables import (
    seed_rates_cell,
    sim_design_lines,
    table_approach,
    table_attention,
    table_controls,
    table_heldout,
    table_reach_success,
    table_sim_success,
    table_slopes,
)
from tacit_pipeline.evaluation.report.render import render_report, smoke_test_notices
from tacit_pipeline.evaluation.report.sources import mark_shadowed
from tacit_pipeline.evaluation.report.views import _summary
from tacit_pipeline.evaluation.slopes import tracking_slopes

CFG = ReportConfig(eval=EvalConfig(n_resamples=300))
PLACE_X = np.array([0.40, 0.45, 0.50, 0.55, 0.60])
TIMES = np.arange(15.0)  # one frame per second is enough for the windows of §IV-D


def trial_rows(task, policy, seed, trial, placement, reached, success=False, moved=False,
               fixed=False, split="primary", attention=True):
    obj0 = np.array([PLACE_X[placement], 0.1 * placement - 0.2, 0.05])
    rows = []
    for k, t in enumerate(TIMES):
        obj = obj0 + ([0.03, 0, 0] if moved and t >= 8 else 0.0)
        if fixed:
            palm = np.array([0.9, 0.5, 0.5])
        elif t < 5:
            palm = obj0 + [0.0, 0.0, 0.6]
        else:
            palm = obj0 + ([0.03, 0.02, 0.05] if reached else [0.4, 0.0, 0.3])
        row = dict(task=task, split=split, policy=policy, seed=seed, trial=trial, placement=placement,
                   session=0, step=k, time=t, tactile_active=t >= 10, success=success)
        for name, v in (("palm", palm), ("obj", obj), ("tip0", palm), ("tip1", palm), ("tip2", palm)):
            row.update({f"{name}_{a}": v[i] for i, a in enumerate("xyz")})
        c = obj0 + [0, 0, 0.02] if attention else np.full(3, np.nan)
        p = obj0 + [0.01, 0, 0] if attention else np.full(3, np.nan)
        row.update({f"attn_centroid_{a}": c[i] for i, a in enumerate("xyz")})
        row.update({f"attn_peak_{a}": p[i] for i, a in enumerate("xyz")})
        rows.append(row)
    return rows


def block(task, policy, seed, n, n_reach, n_success, n_moved=0, split="primary", placements=range(5), **kw):
    rows = []
    pls = list(placements)
    for j in range(n):
        rows += trial_rows(task, policy, seed, j, pls[j % len(pls)], reached=j < n_reach,
                           success=j < n_success, moved=j < n_moved, split=split,
                           attention=policy not in ("a1_dp3", "a2_vt_fusion"), **kw)
    return rows


@pytest.fixture(scope="module")
def log():
    rows = []
    rows += block("ball", "tacit", 1, 30, 30, 20)
    rows += block("ball", "a2_vt_fusion", 1, 30, 4, 3)
    rows += block("ball", "a2_vt_fusion", 2, 30, 10, 3)
    rows += block("ball", "tacit", 2, 30, 27, 15)
    rows += block("peg", "tacit", 1, 10, 10, 4, n_moved=8)
    rows += block("peg", "a1_dp3", 1, 10, 0, 0, fixed=True)
    # held-out: placements 1 and 3; TACIT higher on 1 (2 vs 0 reached), tie on 3 (1 vs 1)
    rows += trial_rows("ball", "tacit", 1, 0, 1, True, split="heldout")
    rows += trial_rows("ball", "tacit", 1, 1, 1, True, split="heldout")
    rows += trial_rows("ball", "tacit", 1, 2, 3, True, split="heldout")
    rows += trial_rows("ball", "tacit", 1, 3, 3, False, split="heldout")
    for j, (p, r) in enumerate([(1, False), (1, False), (3, True), (3, False)]):
        rows += trial_rows("ball", "a2_vt_fusion", 1, j, p, r, split="heldout", attention=False)
    return pd.DataFrame(rows)


COVERAGE = {"ball": dict(events=12, events_per_demo=1.2, retained=1187, total=3925, percent=30.24,
                         demos_covered=10, peak_below_eta=1),
            "peg": dict(events=27, events_per_demo=2.7, retained=1623, total=4591, percent=35.35,
                        demos_covered=10, peak_below_eta=60)}


def test_table_ii_counts_and_missing(log):
    t = table_reach_success(_summary(log, CFG), CFG)
    assert t.loc["TACIT", "Ball reach"] == "30/30" and t.loc["TACIT", "Ball success"] == "20/30"
    assert t.loc["A2 3D VT fusion", "Ball reach"] == "4/30" and t.loc["A2 3D VT fusion", "Ball success"] == "3/30"
    assert t.loc["A1 DP3", "Ball reach"] == "—"  # A1 never ran ball
    assert t.loc["TACIT", "Peg reach"] == "10/10" and t.loc["A1 DP3", "Peg reach"] == "0/10"
    assert t.loc["A2 3D VT fusion", "Peg success"] == "—"


def test_table_iii_slopes(log):
    s = _summary(log, CFG)
    t = table_slopes(tracking_slopes(s, CFG.eval), CFG)
    assert t.loc["ball x", "TACIT"] == "1.00 [1.00, 1.00]"  # the palm follows the object exactly
    assert t.loc["peg y", "A1 DP3"] == "0.00 [0.00, 0.00]"  # always the same workspace point
    assert t.loc["ball x", "A1 DP3"] == "—"


def test_table_vi_seed_order_and_missing(log):
    t = table_controls(_summary(log, CFG), CFG)
    assert t.loc["Ball reached (/30)", "A2 3D VT fusion"] == "4, 10, —"
    assert t.loc["Ball placed (/30)", "TACIT"] == "20, 15, —"
    assert t.loc["Ball placed (/30)", "A2.5"] == "—, —, —"
    assert t.loc["Peg moved (/10)", "TACIT"] == "8, —, —"
    assert t.loc["Peg inserted (/10)", "TACIT"] == "4, —, —"


def test_heldout_table(log):
    t = table_heldout(_summary(log, CFG), CFG)
    assert t.loc["Ball reached", "TACIT"] == "3/4" and t.loc["Ball reached", "A2 3D VT fusion"] == "1/4"
    assert t.loc["Ball reached", "TACIT vs. A2 3D VT fusion"] == "1 / 0"  # one case higher, one tie
    assert t.loc["Ball reached", "TACIT vs. A1 DP3"] == "—"
    assert t.loc["Peg reached", "TACIT"] == "—"


def test_attention_and_approach_tables(log):
    a = table_attention(attention_error_summary(log, CFG.eval), CFG)
    assert a.loc["ball TACIT seed 1", "Peak error (mm)"] == "10.0"
    assert a.loc["ball TACIT seed 1", "Centroid error (mm)"] == "20.0"
    assert a.loc["ball TACIT seed 1", "Frames"] == str(30 * 10)  # t = 0..9 s, activation at 10 s
    assert a.loc["ball TACIT seed 3", "Peak error (mm)"] == "—"
    ap = table_approach(_summary(log, CFG), CFG)
    assert ap.loc["ball TACIT", "Success"] == "20" and ap.loc["ball TACIT", "Post-arrival"] == "10"
    assert ap.loc["ball A2 3D VT fusion", "Pre-arrival"] == "26"


def test_coverage_table_and_validation():
    t = table_coverage(COVERAGE)
    assert t.loc["ball", "Retained frames"] == "1187/3925 (30.2 %)" and t.loc["peg", "Peak < η"] == "60"
    df = pd.DataFrame(COVERAGE).T.reset_index().rename(columns={"index": "task"})
    assert table_coverage(df).equals(t)
    # the label chain's own table: per task, one row per variant, its column names
    chain = pd.DataFrame({"events_total": [27, 27], "events_per_demo": [2.7, 2.7], "frames_retained": [1623, 1600],
                          "frames_total": [4591, 4591], "retained_percent": [35.35, 34.85], "demos_covered": [10, 10],
                          "demos_total": [10, 10], "low_peak_frames": [60, 0]}, index=["tacit", "tacit_contact"])
    t2 = table_coverage({"peg": chain})
    assert list(t2.index) == ["peg / tacit", "peg / tacit_contact"]
    assert t2.loc["peg / tacit_contact", "Retained frames"] == "1600/4591 (34.9 %)"
    assert t2.loc["peg / tacit", "Demos covered"] == "10/10" and t2.loc["peg / tacit", "Peak < η"] == "60"
    with pytest.raises(ValueError, match="percent"):
        table_coverage({"ball": {k: v for k, v in COVERAGE["ball"].items() if k != "percent"}})


def test_project_points_known_pixel():
    k = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    ext = np.eye(4)
    ext[:3, 3] = [1.0, 0.0, 0.0]  # camera 1 m along base x, looking along base z
    uv, front = project_points([[1.1, 0.2, 2.0], [1.0, 0.0, -1.0]], k, ext)
    np.testing.assert_allclose(uv[0], [55.0, 50.0])
    assert front.tolist() == [True, False]


def test_distance_curves_mean_and_se(log):
    c = distance_curves(log, "ball", CFG)["a2_vt_fusion"]
    d_reach, d_far = np.linalg.norm([0.03, 0.02, 0.05]), np.linalg.norm([0.4, 0.0, 0.3])
    row = c.loc[6]
    assert row["mean"] == pytest.approx((4 * d_reach + 26 * d_far) / 30)
    assert row["se"] == pytest.approx(np.std([d_reach] * 4 + [d_far] * 26, ddof=1) / np.sqrt(30))
    assert c.loc[0, "se"] == pytest.approx(0.0) and c.loc[0, "mean"] == pytest.approx(0.6)


def test_render_report_writes_everything(log, tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.3, -0.3, 0.0], [0.7, 0.3, 0.1], (50, 3))
    ext = np.eye(4)
    ext[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 1 m
    ext[:3, 3] = [0.5, 0.0, 1.0]
    k = np.array([[80.0, 0, 40], [0, 80.0, 30], [0, 0, 1]])
    example = dict(rgb=np.zeros((60, 80, 3), np.uint8), intrinsics=k, extrinsic=ext, camera_points=pts,
                   weights=rng.dirichlet(np.ones(50)), object_position=[0.5, 0.0, 0.05], time=4.0)
    out = render_report(log, COVERAGE, tmp_path / "rep", CFG, attention_example=example)
    names = {p.split("/")[-1] for p in out["files"]}
    for n in ("report.md", "table2_reach_success.csv", "table3_slopes.csv", "table6_controls.csv",
              "table_heldout.csv", "table_approach.csv", "table_attention.csv", "table_coverage.csv",
              "fig_distance_ball.png", "fig_offsets_ball.png", "fig_distance_peg.png", "fig_offsets_peg.png",
              "fig_coverage.png", "fig_attention.png", "trial_summary.csv"):
        assert n in names
    on_disk = {p.name for p in (tmp_path / "rep").iterdir()}
    assert on_disk == names  # no temporary files left behind
    for p in out["files"]:
        if p.endswith(".png"):
            assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    md = out["markdown"]
    assert "| TACIT | 30/30 | 20/30 | 10/10 | 4/10 |" in md
    assert "4, 10, —" in md and (tmp_path / "rep" / "report.md").read_text() == md
    t2 = pd.read_csv(tmp_path / "rep" / "table2_reach_success.csv", index_col=0)
    assert t2.loc["A2 3D VT fusion", "Ball reach"] == "4/30"


def test_render_report_without_runs(tmp_path):
    out = render_report(None, None, tmp_path, CFG)
    assert "| TACIT | — | — | — | — |" in out["markdown"]
    assert (tmp_path / "report.md").exists() and not any(p.endswith(".png") for p in out["files"])


def test_smoke_test_label_only_where_no_checkpoint_has_learned(log, tmp_path):
    notes = smoke_test_notices(_summary(log, CFG), CFG)
    # ball: TACIT seed 1 succeeds in 20/30 (>= 50 %); peg: TACIT 4/10 and A1 0/10, both below
    assert len(notes) == 1 and notes[0].startswith("**Smoke test (peg)**")
    assert "TACIT seed 1 4/10" in notes[0] and "A1 DP3 seed 1 0/10" in notes[0]
    text = render_report(log[log.task == "peg"], None, tmp_path, CFG)["markdown"]
    assert "> **Smoke test (peg)**" in text
    assert smoke_test_notices(_summary(log[log.task == "ball"], CFG), CFG) == []


def test_table_iv_cell_reproduces_the_papers_cells():
    """Population SD over the evaluation-seed rates: the paper's A2 cube cell (24/225) and A1
    fruit cell (11/225) come out of per-seed counts of 75."""
    assert seed_rates_cell([1, 1, 22], [75, 75, 75]) == "10.7 ± 13.2 % (24/225)"
    assert seed_rates_cell([3, 3, 5], [75, 75, 75]) == "4.9 ± 1.3 % (11/225)"
    assert seed_rates_cell([4, 4, 4], [75, 75, 75]) == "5.3 ± 0.0 % (12/225)"


def _sim_log():
    """Cube: TACIT and A1 over evaluation seeds 0, 1, 42 (5 placements x 2 sweeps each), stage flags per
    step; held-out trials of TACIT and A2 on two cases with stage flags."""
    rows = []
    for policy, wins in (("tacit", {0: 3, 1: 1, 42: 2}), ("a1_dp3", {0: 0, 1: 1, 42: 0})):
        for s_i, seed in enumerate((0, 1, 42)):
            for j in range(10):
                for r in trial_rows("cube", policy, 1, 100 * s_i + j, j % 5, True, success=j < wins[seed]):
                    r.update(eval_seed=seed, session=s_i, stage_cube1_stack=r["time"] >= 9 and j < 4)
                    rows.append(r)
    for policy, stacked in (("tacit", {1: 2, 3: 1}), ("a2_vt_fusion", {1: 0, 3: 1})):
        for case in (1, 3):
            for j in range(3):
                for r in trial_rows("cube", policy, 1, 10 * case + j, case, True, split="heldout"):
                    r.update(eval_seed=0, stage_cube1_stack=j < stacked[case], stage_cube1_lift_or_stack=True)
                    rows.append(r)
    return pd.DataFrame(rows)


def test_table_iv_per_seed_rates_and_missing_tasks():
    s = _summary(_sim_log(), CFG)
    assert {"eval_seed", "stage_cube1_stack"} <= set(s.columns)
    t = table_sim_success(s, CFG)
    assert list(t.index) == ["Fruit placement", "Peg insertion", "Cube stack", "Bimanual handover"]
    assert t.loc["Cube stack", "TACIT"] == seed_rates_cell([3, 1, 2], [10, 10, 10]) == "20.0 ± 8.2 % (6/30)"
    assert t.loc["Cube stack", "A1 DP3"] == "3.3 ± 4.7 % (1/30)"
    assert t.loc["Cube stack", "A2 3D VT fusion"] == "—" and t.loc["Fruit placement", "TACIT"] == "—"
    [line] = [x for x in sim_design_lines(s, CFG) if x.startswith("cube primary, TACIT")]
    assert "30 rollouts = 3 evaluation seeds (eval_seed 0, 1, 42) x 5 placements x 2 sweeps" in line


def test_table_v_stage_counts_percentage_points_and_cases(tmp_path):
    s = _summary(_sim_log(), CFG)
    t = table_heldout(s, CFG, tasks=("cube", "fruit"), measures=CFG.sim_stage_measures)
    assert t.loc["Cube stack 1", "TACIT"] == "3/6" and t.loc["Cube stack 1", "A2 3D VT fusion"] == "1/6"
    assert t.loc["Cube stack 1", "TACIT − A2 3D VT fusion (pp)"] == "+33.3"
    assert t.loc["Cube stack 1", "TACIT vs. A2 3D VT fusion"] == "1 / 0"  # higher on case 1, tie on case 3
    assert t.loc["Cube lift 1 or stack", "TACIT − A2 3D VT fusion (pp)"] == "+0.0"
    assert t.loc["Cube lift 2 or stack", "TACIT"] == "—"  # a stage the log does not carry
    assert t.loc["Cube stack 1", "A1 DP3"] == "—" and t.loc["Fruit orange lifted", "TACIT"] == "—"
    md = render_report(_sim_log(), None, tmp_path, CFG)["markdown"]
    assert "## Table IV" in md and "## Table V" in md and "Design of these runs:" in md


def test_mark_shadowed_marks_exactly_the_cells_of_one_task_policy_seed_split(log):
    s = _summary(log, CFG)
    cells = [("ball", "primary", "a2_vt_fusion", 2), ("peg", "primary", "tacit", 1), ("ball", "heldout", "tacit", 1)]
    t6 = mark_shadowed("table6_controls", table_controls(s, CFG), cells, CFG)
    assert t6.loc["Ball reached (/30)", "A2 3D VT fusion"] == "4, 10†, —"  # seed 2 only
    assert t6.loc["Peg moved (/10)", "TACIT"] == "8†, —, —" and t6.loc["Ball placed (/30)", "TACIT"] == "20, 15, —"
    t2 = mark_shadowed("table2_reach_success", table_reach_success(s, CFG), cells, CFG)
    assert t2.loc["TACIT", "Peg reach"] == "10/10†" and t2.loc["TACIT", "Ball reach"] == "30/30"
    assert t2.loc["A2 3D VT fusion", "Ball reach"] == "4/30"  # seed 2 is not Table II's seed
    th = mark_shadowed("table_heldout", table_heldout(s, CFG), cells, CFG)
    assert th.loc["Ball reached", "TACIT"] == "3/4†" and th.loc["Ball reached", "A2 3D VT fusion"] == "1/4"
    assert th.loc["Ball reached", "TACIT vs. A2 3D VT fusion"] == "1 / 0†" and th.loc["Peg reached", "TACIT"] == "—"
