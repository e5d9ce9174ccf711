"""Label coverage in the report (paper §IV-C): ``coverage_frame`` normalises the coverage statistics the label
chain gives (a DataFrame, a ``{task: {column: value}}`` dict, or ``labels.coverage.label_coverage`` frames per
task) to one row per label set; ``table_coverage`` and ``plot_coverage`` are its table and figure."""
from __future__ import annotations

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np
import pandas as pd

COVERAGE_COLUMNS = ("events", "events_per_demo", "retained", "total", "percent", "demos_covered",
                    "peak_below_eta")

COVERAGE_ALIASES = {"events_total": "events", "frames_retained": "retained", "frames_total": "total",
                    "retained_percent": "percent", "low_peak_frames": "peak_below_eta"}


def coverage_frame(coverage) -> pd.DataFrame:
    """Normalise label-coverage input to a DataFrame with one row per label set and
    ``COVERAGE_COLUMNS`` (plus ``demos_total`` when given). Accepted: a DataFrame indexed by
    task (or with ``task`` and optional ``variant`` columns); a dict ``task -> {column:
    value}``; or a dict ``task -> DataFrame`` indexed by variant, as
    ``coverage.label_coverage`` returns (rows labelled "task / variant"). Column names of
    ``coverage.label_coverage`` (``events_total, frames_retained, ...``) are accepted too."""
    if coverage is None:
        return pd.DataFrame(columns=list(COVERAGE_COLUMNS), index=pd.Index([], name="labels"))
    if isinstance(coverage, dict):
        parts = []
        for task, v in coverage.items():
            if isinstance(v, pd.DataFrame):
                d = v.copy()
                d.index = [f"{task} / {i}" for i in d.index]
            else:
                d = pd.DataFrame([dict(v)], index=[str(task)])
            parts.append(d)
        df = pd.concat(parts) if parts else pd.DataFrame(columns=list(COVERAGE_COLUMNS))
    else:
        df = pd.DataFrame(coverage).copy()
        if "task" in df.columns:
            lab = df["task"].astype(str)
            if "variant" in df.columns:
                lab = lab + " / " + df["variant"].astype(str)
            df.index = lab
    df = df.rename(columns=COVERAGE_ALIASES)
    missing = [c for c in COVERAGE_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"coverage: column '{missing[0]}': missing (expected {', '.join(COVERAGE_COLUMNS)})")
    df.index.name = "labels"
    return df[list(COVERAGE_COLUMNS) + (["demos_total"] if "demos_total" in df.columns else [])]


def table_coverage(coverage) -> pd.DataFrame:
    """Label coverage (paper §IV-C): events, events per demonstration, retained / total
    frames and percentage, demonstrations covered, retained frames with aligned peak < η."""
    df = coverage_frame(coverage)
    rows = []
    for _, r in df.iterrows():
        rows.append([str(int(r["events"])), f"{float(r['events_per_demo']):.1f}",
                     f"{int(r['retained'])}/{int(r['total'])} ({float(r['percent']):.1f} %)",
                     str(int(r["demos_covered"])) + (f"/{int(r['demos_total'])}" if "demos_total" in r else ""),
                     str(int(r["peak_below_eta"]))])
    return pd.DataFrame(rows, index=df.index, columns=["Events", "Events / demo", "Retained frames",
                                                       "Demos covered", "Peak < η"])


def plot_coverage(coverage):
    """Label coverage (paper §IV-C): retained-frame percentage per task, annotated with
    events per demonstration and retained/total frames."""
    df = coverage_frame(coverage)
    fig, ax = plt.subplots(figsize=(4.0, 3.0))
    x = np.arange(len(df))
    ax.bar(x, df["percent"].astype(float).to_numpy())
    for i, (_, r) in enumerate(df.iterrows()):
        ax.text(i, float(r["percent"]),
                f"{int(r['retained'])}/{int(r['total'])}\n{float(r['events_per_demo']):.1f} ev/demo",
                ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [str(t) for t in df.index])
    ax.set_ylabel("supervised frames (%)")
    ax.set_ylim(0, max(100.0, float(df["percent"].max()) * 1.2) if len(df) else 100.0)
    ax.set_title("label coverage")
    fig.tight_layout()
    return fig
