"""The study's training budget, chosen from a learning curve by a rule written before the curve ran (ours: the
paper trains 3,000 epochs, which this CPU cannot; docs/results.md, "The budget question under the paper's action
frame").

The stage score S(B) of a budget B counts, over the trials of every voting policy's snapshot at B, the stages
each trial reached: reached (``reach``) and every ``stage_*`` flag of the task (ball: touched, grasped, lifted,
over the basket, released inside, placed), so that the rule weighs the approach as much as completion.
``choose_budget`` walks up the budgets from ``BudgetRule.start``: a budget replaces the chosen one where its score
is at least ``margin`` higher and no voting policy reaches the object in more than ``max_reach_drop`` fewer trials
there. A reference row (the object-blind replay, steps 0) never votes.
"""
from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from tacit_pipeline.evaluation.metrics import STAGE_PREFIX


@dataclass(frozen=True)
class BudgetRule:
    """The rule's values (ours, fixed before the absolute-action curve ran)."""

    voters: tuple[str, ...] = ("a1_dp3", "a2_vt_fusion", "tacit")  # the policies whose snapshots vote
    start: int = 2000  # the budget to beat (`make run`'s)
    margin: int = 15  # stage-trials S(B) must gain over the chosen budget's (one stage in a quarter of 60 trials)
    max_reach_drop: int = 3  # trials any voter may lose in reach against the chosen budget


def stage_columns(curves: pd.DataFrame) -> list[str]:
    """The counted columns of a curve table: ``reach`` and the task's ``stage_*`` counts, in table order."""
    return ["reach"] + [c for c in curves.columns if c.startswith(STAGE_PREFIX)]


def stage_scores(curves: pd.DataFrame, rule: BudgetRule = BudgetRule()) -> pd.DataFrame:
    """One row per budget: S(B) (``score``, summed over the voters), its maximum (``max_score``: trials x counted
    columns), the voters present and each voter's reach at B (``reach_<policy>``). A budget some voter lacks is
    left out (the rule compares the same policies at every budget)."""
    cols = stage_columns(curves)
    missing = [v for v in rule.voters if v not in set(curves["policy"])]
    if missing:
        raise ValueError(f"budget rule: field 'policy': expected curve rows of {', '.join(rule.voters)}, "
                         f"missing {', '.join(missing)}")
    votes = curves[curves["policy"].isin(rule.voters)]
    rows = []
    for steps, g in votes.groupby("steps", sort=True):
        if set(g["policy"]) != set(rule.voters):
            continue
        if g[cols].isna().any().any():
            raise ValueError(f"budget rule: steps {int(steps)}: expected every counted column "
                             f"({', '.join(cols)}) in every voter's row, some are missing")
        row = {"steps": int(steps), "score": int(g[cols].to_numpy().sum()),
               "max_score": int(g["trials"].sum()) * len(cols)}
        row.update({f"reach_{p}": int(r) for p, r in zip(g["policy"], g["reach"])})
        rows.append(row)
    return pd.DataFrame(rows)


def choose_budget(curves: pd.DataFrame, rule: BudgetRule = BudgetRule()) -> tuple[int, pd.DataFrame]:
    """The budget the rule gives on ``curves`` (one learning-curve table, ``policies.learning_curve``) and the
    walk that chose it: ``stage_scores`` with ``gain`` (against the budget chosen so far), ``reach_drop`` (the
    largest loss of reach of a voter against it), ``replaces`` (whether the budget took the place of the one chosen
    before it) and ``chosen`` (the final budget's row)."""
    scores = stage_scores(curves, rule)
    if rule.start not in set(scores["steps"]):
        raise ValueError(f"budget rule: field 'steps': expected the start budget {rule.start} among the curve's "
                         f"budgets {sorted(scores['steps'])}")
    reach_cols = [f"reach_{p}" for p in rule.voters]
    scores = scores[scores["steps"] >= rule.start].reset_index(drop=True)
    chosen = scores.iloc[0]
    gains, drops, replaces = [0], [0], [False]
    for _, r in scores.iloc[1:].iterrows():
        gain = int(r["score"] - chosen["score"])
        drop = int(max(chosen[c] - r[c] for c in reach_cols))
        ok = gain >= rule.margin and drop <= rule.max_reach_drop
        gains.append(gain)
        drops.append(drop)
        replaces.append(ok)
        if ok:
            chosen = r
    scores = scores.assign(gain=gains, reach_drop=drops, replaces=replaces,
                           chosen=scores["steps"] == int(chosen["steps"]))
    return int(chosen["steps"]), scores
