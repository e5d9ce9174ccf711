"""The committed record of a learning curve: the policies' curve tables (``policies.learning_curve``, one CSV per
policy, finished or partial) and the object-blind reference's row, joined into one table, rendered as Markdown with
the budget rule's walk (``budget_rule.choose_budget``) and a figure, so that docs link to numbers rendered from the
run, never typed.

    python -m tacit_pipeline.evaluation.report.curve_record reports/ball/learning_curves/absolute_16k \\
        data/ball/curves/cpu/*/learning_curve.csv
"""
from __future__ import annotations

import argparse
import io
from pathlib import Path

import pandas as pd

from tacit_pipeline.common.atomic import atomic_write_bytes
from tacit_pipeline.evaluation.report.budget_rule import BudgetRule, choose_budget, stage_scores
from tacit_pipeline.evaluation.report.learning_curves import plot_learning_curves, table_learning_curves

RULE = BudgetRule()  # the rule docs/results.md wrote before the absolute-action curve ran


def join_curves(tables: list[pd.DataFrame]) -> pd.DataFrame:
    """One curve table from per-policy ones, ordered by policy and steps; a (policy, steps) given twice is an
    error (two runs of one snapshot are never pooled)."""
    c = pd.concat(tables, ignore_index=True).sort_values(["policy", "steps"]).reset_index(drop=True)
    dup = c[c.duplicated(["policy", "steps"], keep=False)]
    if len(dup):
        p, k = dup.iloc[0][["policy", "steps"]]
        n = int(((c["policy"] == p) & (c["steps"] == k)).sum())
        raise ValueError(f"curve record: policy {p} steps {int(k)}: expected one row, got {n}")
    return c


def render_curve_record(curves: pd.DataFrame, title: str, budgets: tuple[int, ...],
                        rule: BudgetRule = RULE) -> str:
    """Markdown: the curve table, the stage scores of every budget all voters reached, and the rule's verdict;
    a curve still missing budgets of ``budgets`` says which, and gives no verdict past them."""
    md = [f"# {title}", "", table_learning_curves(curves).to_markdown(index=False), ""]
    voters = curves[curves["policy"].isin(rule.voters)]
    done = sorted(set(stage_scores(curves, rule)["steps"])) if set(rule.voters) <= set(voters["policy"]) else []
    pending = [b for b in budgets if b not in done]
    if done:
        md += ["## Stage score of each budget (the budget rule, docs/results.md)", ""]
        if rule.start in done:
            chosen, walk = choose_budget(curves, rule)
            md += [walk.to_markdown(index=False), ""]
            md += [f"Over the budgets evaluated so far the rule gives **{chosen} steps**."
                   + (f" Still to evaluate: {', '.join(map(str, pending))}; the verdict is final only when every "
                      "budget is in." if pending else " Every budget is in: this is the verdict."), ""]
        else:
            md += [stage_scores(curves, rule).to_markdown(index=False), ""]
    else:
        md += [f"No budget has a row of every voter ({', '.join(rule.voters)}) yet.", ""]
    return "\n".join(md)


def write_curve_record(prefix: str | Path, tables: list[pd.DataFrame], title: str,
                       budgets: tuple[int, ...]) -> list[Path]:
    """``<prefix>.csv`` (the joined table), ``<prefix>.md`` (``render_curve_record``) and ``<prefix>.png``."""
    curves = join_curves(tables)
    prefix = Path(prefix)
    fig = plot_learning_curves(curves, title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return [atomic_write_bytes(prefix.with_suffix(".csv"), curves.to_csv(index=False).encode()),
            atomic_write_bytes(prefix.with_suffix(".md"), render_curve_record(curves, title, budgets).encode()),
            atomic_write_bytes(prefix.with_suffix(".png"), buf.getvalue())]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("prefix", help="output path without suffix (.csv, .md, .png are written)")
    ap.add_argument("tables", nargs="+", help="per-policy curve tables (learning_curve[_partial].csv)")
    ap.add_argument("--title", default="Learning curve")
    ap.add_argument("--budgets", default="", help="every budget of the run, e.g. 2000,4000,8000,16000")
    a = ap.parse_args(argv)
    budgets = tuple(int(b) for b in a.budgets.split(",") if b.strip())
    for f in write_curve_record(a.prefix, [pd.read_csv(t) for t in a.tables], a.title, budgets):
        print(f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
