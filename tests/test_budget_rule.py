"""The study's budget rule (docs/results.md, "The budget question under the paper's action frame") on hand-built
curve rows whose verdict is known."""
from __future__ import annotations

import pandas as pd
import pytest

from tacit_pipeline.evaluation.report.budget_rule import BudgetRule, choose_budget, stage_scores

STAGES = ("touched", "grasped", "lifted", "over_basket", "released_inside", "placed")


def _row(policy, steps, reach, *stages, trials=20):
    return {"policy": policy, "steps": steps, "trials": trials, "reach": reach, "success": stages[-1],
            "min_tip_distance_mm": 50.0,
            **{f"stage_{s}": k for s, k in zip(STAGES, stages)}}


def _curve(per_budget: dict[int, dict[str, tuple]]) -> pd.DataFrame:
    return pd.DataFrame([_row(p, b, *v) for b, pols in per_budget.items() for p, v in pols.items()])


ZERO = (0, 0, 0, 0, 0, 0)


def test_stage_score_counts_reach_and_every_stage_of_the_voters_only():
    c = _curve({2000: {"a1_dp3": (1, *ZERO), "a2_vt_fusion": (0, *ZERO), "tacit": (12, 5, 1, 1, 0, 0, 0)}})
    c = pd.concat([c, pd.DataFrame([_row("blind_replay", 0, 20, 7, 4, 4, 4, 4, 4)])])  # the reference: no vote
    s = stage_scores(c)
    assert s["steps"].tolist() == [2000] and s["score"].item() == 1 + 12 + 5 + 1 + 1
    assert s["max_score"].item() == 60 * 7 and s["reach_tacit"].item() == 12


def test_a_budget_replaces_the_chosen_one_only_with_the_margin_and_no_lost_reach():
    c = _curve({
        2000: {"a1_dp3": (0, *ZERO), "a2_vt_fusion": (0, *ZERO), "tacit": (12, *ZERO)},  # S = 12
        4000: {"a1_dp3": (1, *ZERO), "a2_vt_fusion": (0, *ZERO), "tacit": (17, 4, 0, 0, 0, 0, 0)},  # S = 22: +10
        8000: {"a1_dp3": (13, 8, 0, 0, 0, 0, 0), "a2_vt_fusion": (1, *ZERO), "tacit": (14, 20, 3, 3, 0, 0, 0)},
        16000: {"a1_dp3": (20, *ZERO), "a2_vt_fusion": (20, *ZERO), "tacit": (5, *ZERO)},  # +45 vs 62, TACIT -9
    })
    budget, walk = choose_budget(c)
    # 4k gains 10 < 15 over 2k; 8k gains 50 over 2k (S 62); 16k gains but TACIT loses 9 trials of reach
    assert budget == 8000
    assert walk["gain"].tolist() == [0, 10, 50, -17] and walk["replaces"].tolist() == [False, False, True, False]
    assert walk["reach_drop"].tolist()[-1] == 9 and walk.loc[walk["chosen"], "steps"].item() == 8000
    budget, _ = choose_budget(c, BudgetRule(max_reach_drop=10))
    assert budget == 8000  # 16k's score (45) is below 8k's (62): still no gain
    budget, _ = choose_budget(c, BudgetRule(margin=60))
    assert budget == 2000  # nothing gains 60


def test_a_curve_without_a_voter_or_the_start_budget_is_refused():
    c = _curve({2000: {"a1_dp3": (0, *ZERO), "tacit": (1, *ZERO)}})
    with pytest.raises(ValueError, match="missing a2_vt_fusion"):
        choose_budget(c)
    c = _curve({4000: {"a1_dp3": (0, *ZERO), "a2_vt_fusion": (0, *ZERO), "tacit": (1, *ZERO)}})
    with pytest.raises(ValueError, match="start budget 2000"):
        choose_budget(c)


def test_the_curve_record_renders_the_walk_and_says_what_is_still_missing(tmp_path):
    from tacit_pipeline.evaluation.report.curve_record import join_curves, render_curve_record, write_curve_record

    c = _curve({2000: {"a1_dp3": (0, *ZERO), "a2_vt_fusion": (0, *ZERO), "tacit": (12, *ZERO)},
                4000: {"a1_dp3": (10, *ZERO), "a2_vt_fusion": (10, *ZERO), "tacit": (17, 4, 0, 0, 0, 0, 0)}})
    blind = pd.DataFrame([_row("blind_replay", 0, 20, 7, 4, 4, 4, 4, 4)])
    md = render_curve_record(join_curves([c, blind]), "ball", (2000, 4000, 8000, 16000))
    assert "the rule gives **4000 steps**" in md and "Still to evaluate: 8000, 16000" in md
    md = render_curve_record(c, "ball", (2000, 4000))
    assert "Every budget is in: this is the verdict." in md
    with pytest.raises(ValueError, match="policy tacit steps 2000: expected one row, got 2"):
        join_curves([c, c[c["policy"] == "tacit"]])
    files = write_curve_record(tmp_path / "rec", [c, blind], "ball", (2000, 4000))
    assert [f.suffix for f in files] == [".csv", ".md", ".png"] and len(pd.read_csv(files[0])) == 7
