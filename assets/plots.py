"""Figures as PNG inside Markdown metadata (the Dagster side of ``tacit_pipeline.common.figures``)."""
from __future__ import annotations

import base64

import dagster as dg

from tacit_pipeline.common.figures import figure_png

METADATA_DPI = 90  # resolution of the figures previewed in the Dagster UI


def png_markdown(png: bytes, title: str = "") -> dg.MetadataValue:
    b64 = base64.b64encode(png).decode()
    return dg.MetadataValue.md(f"{title}\n\n![{title}](data:image/png;base64,{b64})")


def figure_markdown(fig, title: str = "") -> dg.MetadataValue:
    """A matplotlib figure as a PNG inside Markdown metadata (the figure is closed)."""
    return png_markdown(figure_png(fig, dpi=METADATA_DPI, tight=True), title)
