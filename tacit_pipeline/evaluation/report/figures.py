"""The paper's approach figures from the trial logs (Fig. 4): mean palm-to-object distance over time per policy
with one-standard-error shading, the 150 mm line and the 12 s line (``plot_distance_over_time``, from the
per-step logs), and the horizontal palm offsets at closest approach with 150 / 300 mm rings
(``plot_closest_offsets``, from the per-trial summary). Each returns a matplotlib figure."""
from __future__ import annotations

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np
import pandas as pd

from tacit_pipeline.evaluation.report.config import ReportConfig, _label
from tacit_pipeline.evaluation.report.views import _split


def distance_curves(trials_df: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()) -> dict[str, pd.DataFrame]:
    """Per policy, mean and standard error over trials of the palm-to-object 3-D distance at
    each step (time from trial start; trials that stopped early drop out of later steps)."""
    df = trials_df
    if "split" in df.columns:
        df = df[df["split"] == cfg.primary_split]
    df = df[(df["task"] == task) & (df["seed"] == cfg.primary_seed)]
    out = {}
    for p in cfg.main_policies:
        g = df[df["policy"] == p]
        if g.empty:
            continue
        d = np.linalg.norm(g[["palm_x", "palm_y", "palm_z"]].to_numpy() - g[["obj_x", "obj_y", "obj_z"]].to_numpy(),
                           axis=1)
        t = g["time"] - g.groupby("trial")["time"].transform("min")
        agg = pd.DataFrame({"step": g["step"].to_numpy(), "t": t.to_numpy(), "d": d}).groupby("step")
        mean, n = agg["d"].mean(), agg["d"].count()
        se = (agg["d"].std(ddof=1) / np.sqrt(n)).fillna(0.0)
        out[p] = pd.DataFrame({"time": agg["t"].mean(), "mean": mean, "se": se, "n": n})
    return out


def plot_distance_over_time(trials_df: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()):
    """Paper Fig. 4a: mean palm-origin-to-object distance over time per policy, one standard
    error shaded, the reach radius (dashed) and the end of the reach window (dotted)."""
    fig, ax = plt.subplots(figsize=(5.0, 3.2))
    for p, c in distance_curves(trials_df, task, cfg).items():
        line, = ax.plot(c["time"], 1000 * c["mean"], label=_label(p))
        ax.fill_between(c["time"], 1000 * (c["mean"] - c["se"]), 1000 * (c["mean"] + c["se"]),
                        color=line.get_color(), alpha=0.25, linewidth=0)
    ax.axhline(1000 * cfg.eval.reach_radius, color="k", linestyle="--", linewidth=1)
    ax.axvline(cfg.eval.reach_window, color="k", linestyle=":", linewidth=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("palm-to-object distance (mm)")
    ax.set_title(f"{task}: approach")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_closest_offsets(summary: pd.DataFrame, task: str, cfg: ReportConfig = ReportConfig()):
    """Paper Fig. 4b: horizontal palm offsets (palm minus object, mm) at closest 3-D approach,
    one panel per policy, with 150 / 300 mm rings; filled markers are trials within reach."""
    s = _split(summary, cfg.primary_split, cfg)
    fig, axes = plt.subplots(1, len(cfg.main_policies), figsize=(3.0 * len(cfg.main_policies), 3.4),
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    lim = 1000 * max(cfg.rings_m) * 1.3
    for ax, p in zip(axes[0], cfg.main_policies):
        g = s[(s["task"] == task) & (s["policy"] == p) & (s["seed"] == cfg.primary_seed)] if not s.empty else s
        for r in cfg.rings_m:
            ax.add_patch(plt.Circle((0, 0), 1000 * r, fill=False, color="0.5", linestyle="--", linewidth=1))
        if not g.empty:
            hit = g["reach"].astype(bool).to_numpy()
            x, y = 1000 * g["off_x"].to_numpy(), 1000 * g["off_y"].to_numpy()
            ax.scatter(x[hit], y[hit], s=14, label="reached")
            ax.scatter(x[~hit], y[~hit], s=14, facecolors="none", edgecolors="C3", label="not reached")
            lim = max(lim, 1.1 * float(np.max(np.hypot(x, y))))
        ax.set_title(f"{_label(p)} ({len(g)})", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("Δx (mm)")
    for ax in axes[0]:
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
    axes[0][0].set_ylabel("Δy (mm)")
    fig.suptitle(f"{task}: palm offset at closest approach", fontsize=10)
    return fig
