"""The selections of the per-trial summary that every table of the report makes: the tasks shown, one split,
one (task, policy, seed) cell's count, the measures of a task, and the summary itself (``metrics.summarise_trials``
of a trial log, or an empty frame with the columns the tables read)."""
from __future__ import annotations

import pandas as pd

from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.report.config import ReportConfig


def _tasks(df: pd.DataFrame, cfg: ReportConfig) -> list[str]:
    present = [] if df is None or df.empty or "task" not in df else sorted(map(str, df["task"].unique()))
    return list(cfg.tasks) + [t for t in present if t not in cfg.tasks]


def _control_tasks(df: pd.DataFrame, cfg: ReportConfig) -> list[str]:
    """Table VI's rows (paper §V-C): ``cfg.control_tasks`` where named, else the report's tasks (``_tasks``)."""
    return list(cfg.control_tasks) if cfg.control_tasks is not None else _tasks(df, cfg)


def _without(df: pd.DataFrame | None, tasks) -> pd.DataFrame | None:
    """``df`` less the rows of ``tasks`` (``ReportConfig.control_only_tasks``: trials given for Table VI alone)."""
    if df is None or df.empty or not tasks or "task" not in df.columns:
        return df
    return df[~df["task"].isin(list(tasks))]


def _split(s: pd.DataFrame, name: str, cfg: ReportConfig) -> pd.DataFrame:
    if s.empty:
        return s
    if "split" not in s.columns:
        return s if name == cfg.primary_split else s.iloc[0:0]
    return s[s["split"] == name]


def _summary(trials_df: pd.DataFrame | None, cfg: ReportConfig) -> pd.DataFrame:
    if trials_df is None or trials_df.empty:
        return pd.DataFrame(columns=["task", "policy", "seed", "trial", "placement", "reach", "success",
                                     "moved", "phase", "min_tip_distance", "off_x", "off_y"])
    return ev.summarise_trials(trials_df, cfg.eval)


def _cell(s: pd.DataFrame, task: str, policy: str, seed: int, measure: str) -> tuple[int, int] | None:
    g = s[(s["task"] == task) & (s["policy"] == policy) & (s["seed"] == seed)]
    if g.empty:
        return None
    return int(g[measure].astype(bool).sum()), int(len(g))


def _measures(task: str, cfg: ReportConfig) -> tuple[str, ...]:
    return dict(cfg.control_measures).get(task, cfg.default_measures)


def _blind(s: pd.DataFrame, task: str, cfg: ReportConfig) -> pd.DataFrame:
    """The object-blind reference's trials of ``task`` in ``s`` (its store key ``cfg.blind``; empty when not run)."""
    if s is None or s.empty:
        return s.iloc[0:0] if s is not None else pd.DataFrame()
    return s[(s["task"] == task) & (s["policy"] == cfg.blind.policy) & (s["seed"] == cfg.blind.seed)]
