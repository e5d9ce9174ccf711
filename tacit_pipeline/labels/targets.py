"""Supervised frames and aligned Gaussian targets (paper §III-A, Eqs. 2-4; §IV-C TACIT-contact).

TACIT: frame t is supervised by the event with the earliest onset 1 <= s(e) - t <= L (Eq. 2),
retained when the lead is >= δ and the support κ_t on the label cloud Q_t reaches η (Eq. 3),
and its target is the Gaussian at the policy's sampled camera points (Eq. 4). A retained
frame stays supervised even where its aligned peak falls below η; those frames are counted.

TACIT-contact: the same Gaussian (of the event containing the frame) at frames inside
detected events, subsampled (seeded) only when the count exceeds TACIT's by more than the
tolerance, down to TACIT's count. It is not gated by κ_t (the paper names no such gate).
Bimanual data: every function here is called per hand.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tacit_pipeline.labels.contact import ContactEvent


@dataclass(frozen=True)
class LabelConfig:
    """Label parameters (docs/method.md)."""

    horizon: int = 120  # L, frames
    min_lead: int = 5  # δ, frames
    sigma: float = 0.025  # σ, m
    eta: float = 0.1  # η, support threshold
    contact_budget_tolerance: float = 0.10  # TACIT-contact count within 10 % of TACIT's
    seed: int = 0  # subsampling seed of TACIT-contact


def supervising_events(onsets: np.ndarray, n_frames: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """e(t) and Δ(t) (paper §III-A, Eq. 2): index (T,) into ``onsets`` of the event with the
    earliest onset s such that 1 <= s - t <= horizon, and lead s - t; index -1 and lead 0
    where no event is in the horizon."""
    onsets = np.asarray(onsets, dtype=np.int64).reshape(-1)
    index = np.full(n_frames, -1, dtype=np.int64)
    lead = np.zeros(n_frames, dtype=np.int64)
    if onsets.size == 0:
        return index, lead
    order = np.argsort(onsets, kind="stable")
    sorted_onsets = onsets[order]
    t = np.arange(n_frames)
    pos = np.searchsorted(sorted_onsets, t, side="right")  # first onset > t
    has = pos < sorted_onsets.size
    s = np.where(has, sorted_onsets[np.minimum(pos, sorted_onsets.size - 1)], 0)
    ok = has & (s - t >= 1) & (s - t <= horizon)
    index[ok] = order[pos[ok]]
    lead[ok] = (s - t)[ok]
    return index, lead


def gaussian_target(points: np.ndarray, centre: np.ndarray, sigma: float) -> np.ndarray:
    """h_i = exp(-||x_i - m||^2 / 2σ^2) at points (..., 3) (paper §III-A, Eq. 4)."""
    d2 = np.sum((np.asarray(points, dtype=np.float64) - np.asarray(centre, dtype=np.float64)) ** 2, axis=-1)
    return np.exp(-d2 / (2.0 * sigma * sigma))


def support_score(label_cloud: np.ndarray, centre: np.ndarray, sigma: float) -> float:
    """κ_t = max over q in Q_t of the Gaussian at m(e(t)) (paper §III-A, Eq. 3); 0 for an
    empty cloud or an undefined (NaN) centre."""
    label_cloud = np.asarray(label_cloud, dtype=np.float64)
    if label_cloud.shape[0] == 0 or not np.all(np.isfinite(centre)):
        return 0.0
    d2 = np.min(np.sum((label_cloud - np.asarray(centre, dtype=np.float64)) ** 2, axis=1))
    return float(np.exp(-d2 / (2.0 * sigma * sigma)))


def supervised_mask(lead: np.ndarray, kappa: np.ndarray, min_lead: int, eta: float) -> np.ndarray:
    """v_t = [Δ(t) >= δ][κ_t >= η] (paper §III-A, Eq. 3); lead 0 means no event in the
    horizon and is never supervised, whatever δ."""
    lead = np.asarray(lead)
    return (lead >= max(int(min_lead), 1)) & (np.asarray(kappa) >= eta)


@dataclass
class TacitTargets:
    """Per-frame TACIT labels of one hand."""

    kappa: np.ndarray  # (T,) support score (0 where no event in horizon)
    mask: np.ndarray  # (T,) bool v_t
    targets: np.ndarray  # (T, Nc) float32, 0 where unsupervised
    aligned_peak: np.ndarray  # (T,) max target over camera points (0 where unsupervised)
    low_peak_count: int  # supervised frames whose aligned peak < η


def tacit_targets(
    index: np.ndarray,
    lead: np.ndarray,
    onset_centroids: np.ndarray,
    label_clouds: list[np.ndarray],
    camera_points: np.ndarray,
    config: LabelConfig = LabelConfig(),
) -> TacitTargets:
    """TACIT supervision of one hand (paper §III-A, Eqs. 3-4): κ_t on Q_t, v_t, and targets on
    the policy camera points (T, Nc, 3). ``index``/``lead`` come from ``supervising_events``."""
    T = int(np.asarray(index).shape[0])
    camera_points = np.asarray(camera_points)
    if len(label_clouds) != T or camera_points.shape[0] != T:
        raise ValueError(
            f"tacit_targets: expected {T} label clouds and camera frames, got {len(label_clouds)} and "
            f"{camera_points.shape[0]}"
        )
    onset_centroids = np.asarray(onset_centroids, dtype=np.float64).reshape(-1, 3)
    kappa = np.zeros(T, dtype=np.float64)
    for t in np.flatnonzero(index >= 0):
        kappa[t] = support_score(label_clouds[t], onset_centroids[index[t]], config.sigma)
    mask = supervised_mask(lead, kappa, config.min_lead, config.eta)
    targets = np.zeros(camera_points.shape[:2], dtype=np.float32)
    rows = np.flatnonzero(mask)
    if rows.size:
        targets[rows] = gaussian_target(camera_points[rows], onset_centroids[index[rows]][:, None, :], config.sigma)
    peak = targets.max(axis=1) if targets.shape[1] else np.zeros(T, dtype=np.float32)
    low = int(np.count_nonzero(mask & (peak < config.eta)))
    return TacitTargets(kappa=kappa, mask=mask, targets=targets, aligned_peak=peak.astype(np.float64),
                        low_peak_count=low)


def budget_subsample(mask: np.ndarray, budget: int | None, tolerance: float, rng: np.random.Generator) -> np.ndarray:
    """Keep every True of ``mask`` unless their number exceeds ``budget * (1 + tolerance)``;
    then keep exactly ``budget`` of them, drawn uniformly without replacement with ``rng``
    (§IV-C: "subsampled only when needed to keep the count within 10 % of TACIT's").
    ``budget=None`` keeps everything. Works on a mask of any shape."""
    mask = np.asarray(mask, dtype=bool)
    n = int(np.count_nonzero(mask))
    if budget is None or n <= budget * (1.0 + tolerance):
        return mask.copy()
    flat = np.flatnonzero(mask)
    keep = np.sort(rng.choice(flat, size=int(budget), replace=False))
    out = np.zeros(mask.size, dtype=bool)
    out[keep] = True
    return out.reshape(mask.shape)


def contact_targets(
    events: list[ContactEvent],
    centroids: np.ndarray,
    camera_points: np.ndarray,
    tacit_count: int | None,
    config: LabelConfig = LabelConfig(),
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TACIT-contact supervision of one hand (§IV-C): at frames inside each event, the
    Gaussian of that event's onset centroid m(e) (``centroids`` (E, 3)) on the camera points
    (T, Nc, 3); subsampled to ``tacit_count`` only when needed (see ``budget_subsample``;
    None: no subsampling). Events with an undefined (NaN) centroid supervise no frame.
    Returns mask (T,), targets (T, Nc) float32, event index (T,) (-1 outside events)."""
    camera_points = np.asarray(camera_points)
    T = camera_points.shape[0]
    centroids = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
    event_index = np.full(T, -1, dtype=np.int64)
    for k, e in enumerate(events):
        if np.all(np.isfinite(centroids[k])):
            event_index[e.start : min(e.stop, T)] = k
    rng = np.random.default_rng(config.seed) if rng is None else rng
    mask = budget_subsample(event_index >= 0, tacit_count, config.contact_budget_tolerance, rng)
    targets = np.zeros(camera_points.shape[:2], dtype=np.float32)
    rows = np.flatnonzero(mask)
    if rows.size:
        targets[rows] = gaussian_target(camera_points[rows], centroids[event_index[rows]][:, None, :], config.sigma)
    event_index[~mask] = -1
    return mask, targets, event_index
