"""Figures as PNG inside Markdown metadata."""
from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import dagster as dg  # noqa: E402


def fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def png_markdown(png: bytes, title: str = "") -> dg.MetadataValue:
    b64 = base64.b64encode(png).decode()
    return dg.MetadataValue.md(f"{title}\n\n![{title}](data:image/png;base64,{b64})")


def rgb_depth_figure(rgb: np.ndarray, depth_m: np.ndarray, title: str) -> bytes:
    fig, ax = plt.subplots(1, 2, figsize=(9, 2.8))
    ax[0].imshow(rgb)
    ax[0].set_title(f"{title}: RGB")
    d = np.where(depth_m > 0, depth_m, np.nan)
    im = ax[1].imshow(d, cmap="viridis")
    ax[1].set_title("depth (m), 0 = no return")
    fig.colorbar(im, ax=ax[1], fraction=0.046)
    for a in ax:
        a.axis("off")
    return fig_png(fig)
