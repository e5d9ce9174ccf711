"""Learning curves in the report: one training run per policy with snapshots at several budgets, each evaluated
closed loop (``policies.learning_curve``); ``table_learning_curves`` and ``plot_learning_curves`` show reach,
success, minimum fingertip distance, tracking slopes and the training figures against training steps."""
from __future__ import annotations

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np
import pandas as pd

from tacit_pipeline.evaluation.blind_replay import BLIND
from tacit_pipeline.evaluation.metrics import STAGE_PREFIX
from tacit_pipeline.evaluation.report.config import MISSING, _label

CURVE_COLUMNS = ("policy", "steps", "trials", "reach", "success", "min_tip_distance_mm")


def table_learning_curves(curves: pd.DataFrame | None) -> pd.DataFrame:
    """Learning-curve table: reach, success, the count reaching each stage (where the rows carry them),
    median minimum fingertip distance, tracking slopes (95 % interval)
    and the training / validation figures recorded at each snapshot, one row per policy and budget."""
    if curves is None or curves.empty:
        return pd.DataFrame(columns=list(CURVE_COLUMNS))
    c = curves.sort_values(["policy", "steps"])
    out = pd.DataFrame({"Policy": [_label(p) for p in c["policy"]], "Steps": c["steps"].astype(int),
                        "Reach": [f"{r}/{n}" for r, n in zip(c["reach"], c["trials"])],
                        "Success": [f"{s}/{n}" for s, n in zip(c["success"], c["trials"])]})
    for col in (col for col in c.columns if col.startswith(STAGE_PREFIX)):  # stage counts, the task's order
        out[col[len(STAGE_PREFIX):].replace("_", " ").capitalize()] = [
            MISSING if pd.isna(k) else f"{int(k)}/{n}" for k, n in zip(c[col], c["trials"])]
    out["Min tip distance (mm)"] = c["min_tip_distance_mm"].round(0).to_numpy()
    for axis in ("x", "y"):
        if f"slope_{axis}" in c:
            out[f"β {axis}"] = [f"{b:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(b) else MISSING for b, lo, hi in
                                zip(c[f"slope_{axis}"], c[f"slope_{axis}_lo"], c[f"slope_{axis}_hi"])]
    for key, label in (("diffusion", "Train diffusion loss"), ("val_diffusion", "Val diffusion loss"),
                       ("train_first_action_err", "Train first-action error (rad)"),
                       ("val_first_action_err", "Val first-action error (rad)")):
        if key in c:
            out[label] = c[key].round(4)
    return out.reset_index(drop=True)


def plot_learning_curves(curves: pd.DataFrame, title: str = "learning curves"):
    """Learning-curve figure: reach and success (fraction of trials), median minimum fingertip distance and the
    x / y tracking slopes (with intervals) against training steps, one line per policy."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), layout="constrained")
    for name, g in curves.sort_values("steps").groupby("policy", sort=True):
        if name == BLIND.policy:  # the reference is trained on nothing: a level across the curve, not a point
            r = g.iloc[0]
            axes[0].axhline(r["reach"] / r["trials"], color="grey", ls="-", lw=1, label=f"{name} reach")
            axes[0].axhline(r["success"] / r["trials"], color="grey", ls="--", lw=1, label=f"{name} success")
            axes[1].axhline(r["min_tip_distance_mm"], color="grey", lw=1, label=name)
            continue
        s = g["steps"].to_numpy()
        line, = axes[0].plot(s, g["reach"] / g["trials"], marker="o", label=f"{name} reach")
        axes[0].plot(s, g["success"] / g["trials"], marker="x", ls="--", color=line.get_color(),
                     label=f"{name} success")
        axes[1].plot(s, g["min_tip_distance_mm"], marker="o", color=line.get_color(), label=name)
        for axis, ls in (("x", "-"), ("y", ":")):
            if f"slope_{axis}" in g:
                axes[2].errorbar(s, g[f"slope_{axis}"], yerr=[g[f"slope_{axis}"] - g[f"slope_{axis}_lo"],
                                                              g[f"slope_{axis}_hi"] - g[f"slope_{axis}"]],
                                 marker="o", ls=ls, color=line.get_color(), capsize=3, label=f"{name} β{axis}")
    axes[0].set_ylabel("fraction of trials")
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].set_ylabel("median min fingertip distance (mm)")
    axes[2].set_ylabel("tracking slope β")
    axes[2].axhline(1.0, color="grey", lw=0.8)
    axes[2].axhline(0.0, color="grey", lw=0.8)
    for ax in axes:
        ax.set_xlabel("training steps")
        ax.legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    return fig
