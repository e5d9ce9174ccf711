"""Figures of the label chain a researcher looks at (usable from notebooks; no Dagster).

``plot_area_events``: ã_t with θ_on / θ_off, detected events and supervised frames shaded
(paper §III-A). ``plot_target_overlay``: one frame's Gaussian target as a heat overlay on
its RGB image, as the paper's Fig. 1.
"""
from __future__ import annotations

import matplotlib.pyplot as plt  # headless: matplotlib picks Agg; notebooks keep their backend
import numpy as np

from tacit_pipeline.common.figures import plot_attention_overlay
from tacit_pipeline.labels.contact import EventConfig


def plot_area_events(labels, events_config: EventConfig, hand: int = 0):
    """ã_t (and raw a_t) of one episode and hand, the hysteresis thresholds, detected events
    (orange) and TACIT-supervised frames (green) and TACIT-contact frames (purple ticks).
    ``events_config`` is the one the labels were built with (θ_on; a label store records it)."""
    T = labels.n_frames
    t = np.arange(T) / labels.fps
    on = events_config.theta_on
    off = events_config.theta_off if events_config.theta_off is not None else on / 2
    fig, ax = plt.subplots(figsize=(9, 3), layout="constrained")
    ax.plot(t, labels.counts[hand], color="0.7", lw=0.8, label="a_t (active cells)")
    ax.plot(t, labels.area[hand], color="k", lw=1.2, label="ã_t (median filtered)")
    ax.axhline(on, color="tab:red", ls="--", lw=1, label=f"θ_on = {on:g}")
    ax.axhline(off, color="tab:blue", ls=":", lw=1, label=f"θ_off = {off:g}")
    for e in labels.events[hand]:
        ax.axvspan(e.start / labels.fps, e.stop / labels.fps, color="tab:orange", alpha=0.25)
    mask = labels.tacit_mask[hand]
    ymax = max(float(labels.counts[hand].max(initial=0)), on) * 1.05
    ax.fill_between(t, 0, ymax, where=mask, color="tab:green", alpha=0.2, step="mid", label="TACIT supervised")
    cm = labels.contact_mask[hand]
    ax.plot(t[cm], np.full(int(cm.sum()), ymax), "|", color="tab:purple", ms=6, label="TACIT-contact frames")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cells")
    ax.set_title(f"{labels.episode_id}, hand {hand}: {len(labels.events[hand])} events, "
                 f"{int(mask.sum())}/{T} supervised frames", fontsize=9)
    ax.legend(fontsize=7, ncol=3, loc="upper left")
    return fig


def best_target_frame(labels, hand: int = 0) -> int | None:
    """A supervised frame whose aligned peak is the median of the supervised frames (a
    typical, not a cherry-picked, example), or None when no frame is supervised."""
    idx = np.flatnonzero(labels.tacit_mask[hand])
    if idx.size == 0:
        return None
    peaks = labels.aligned_peak[hand][idx]
    return int(idx[np.argsort(peaks)[len(idx) // 2]])


def plot_target_overlay(rgb, intrinsics, extrinsic, labels, frame: int, hand: int = 0):
    """Paper Fig. 1: the Gaussian target h_i(t) of ``frame`` over the policy camera points,
    projected onto the frame's RGB image; the supervising onset centroid is marked."""
    event = int(labels.index[hand][frame])
    centre = labels.onset_centroids[hand][event]
    fig = plot_attention_overlay(rgb, intrinsics, extrinsic, labels.camera_points[frame],
                                 labels.tacit_target[hand][frame], centre, centroid=centre, peak=None,
                                 title=f"{labels.episode_id} t={frame} lead {int(labels.lead[hand][frame])} frames")
    return fig
