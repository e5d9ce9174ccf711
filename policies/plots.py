"""Figures of a training run: the loss curve of its loss history (the training asset's metadata)."""
from __future__ import annotations


def plot_loss_curve(history: list[dict], title: str = "training loss") -> bytes:
    """PNG bytes of the loss history (total, diffusion, attention; with a validation split also the
    validation diffusion loss and the open-loop first-action errors in radians), log-scale y."""
    # imported here: matplotlib is slow to import and needed only where a curve is drawn, not by every
    # process that imports policies to train, load or evaluate a checkpoint
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from tacit_pipeline.common.figures import figure_png  # imports matplotlib.pyplot (as above)

    if not history:
        raise ValueError("loss curve: history: expected at least one record")
    fig = Figure(figsize=(6, 3.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    steps = [r["step"] for r in history]
    for key in ("loss", "diffusion", "attention"):
        if all(key in r for r in history):
            ax.plot(steps, [max(r[key], 1e-12) for r in history], label=key)
    for key, style in (("val_diffusion", "o-"), ("val_first_action_err", "s--"), ("train_first_action_err", "^:")):
        pts = [(r["step"], r[key]) for r in history if key in r]
        if pts:
            ax.plot([s for s, _ in pts], [max(v, 1e-12) for _, v in pts], style, ms=3,
                    label=key.replace("_err", " error (rad)"))
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return figure_png(fig)
