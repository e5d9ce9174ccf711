"""LeRobot's statistics of a LeRobot v3 dataset: per episode and their aggregate.

The statistics are LeRobot's (``episode_stats``, ``aggregate_stats``: the same statistics, names and
shapes); they go to the ``stats/<feature>/<stat>`` columns of ``meta/episodes`` (``stats_columns``)
and to ``meta/stats.json``. Their parameters are ``LeRobotExportConfig``'s.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.episodes.format import Episode
from tacit_pipeline.export.lerobot_format import LeRobotExportConfig, feature_values


def quantile_name(q: float) -> str:
    """LeRobot's name of quantile ``q``: ``q01`` for 0.01 (``int(q * 100)``, zero-padded)."""
    return f"q{int(q * 100):02d}"


def image_sample_indices(frames: int, config: LeRobotExportConfig) -> np.ndarray:
    """The frames of an episode whose images the statistics read (LeRobot's ``sample_indices``):
    every frame up to ``image_samples_min`` frames, else ``frames ** image_samples_power`` of them
    (between ``image_samples_min`` and ``image_samples_max``), evenly spaced, first and last included."""
    low = min(config.image_samples_min, frames)
    n = max(low, min(int(frames**config.image_samples_power), config.image_samples_max))
    return np.round(np.linspace(0, frames - 1, n)).astype(int)


def image_stride(height: int, width: int, config: LeRobotExportConfig) -> int:
    """The pixel stride of a sampled image (LeRobot's ``auto_downsample_height_width``): 1 below
    ``image_downsample_from`` pixels on the longer side, else int(longer side / ``image_downsample_to``)."""
    if max(width, height) < config.image_downsample_from:
        return 1
    return int((width if width > height else height) / config.image_downsample_to)


def stat_rows(values: np.ndarray, ft: dict, config: LeRobotExportConfig) -> tuple[np.ndarray, int]:
    """(rows (N, D), count) of one episode's feature as LeRobot's ``compute_episode_stats`` reduces
    it: a video's sampled frames (``image_sample_indices``, strided by ``image_stride``) give one row
    per pixel and a column per channel, count the sampled frames; an array feature of shape
    (..., D) gives every element but its last axis as a row (D columns; scalars one), count the frames."""
    values = np.asarray(values)
    if ft["dtype"] in ("video", "image"):
        idx = image_sample_indices(len(values), config)
        k = image_stride(values.shape[1], values.shape[2], config)
        frames = values[idx][:, ::k, ::k]
        return frames.reshape(-1, frames.shape[-1]), len(idx)
    return values.reshape(-1, 1 if values.ndim == 1 else values.shape[-1]), int(values.shape[0])


def histogram_quantile(hist: np.ndarray, edges: np.ndarray, target: float) -> float:
    """The value below which ``target`` of the histogram's counts lie, linear within its bin
    (LeRobot's ``RunningQuantileStats._compute_single_quantile``)."""
    cumsum = np.cumsum(hist)
    idx = int(np.searchsorted(cumsum, target))
    if idx == 0:
        return float(edges[0])
    if idx >= len(cumsum):
        return float(edges[-1])
    before = cumsum[idx - 1]
    in_bin = cumsum[idx] - before
    if in_bin == 0:
        return float(edges[idx])
    return float(edges[idx] + (target - before) / in_bin * (edges[idx + 1] - edges[idx]))


def histogram_bins(edges: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The bin of each value among ``edges`` as np.histogram bins them (LeRobot's histograms): bin j
    holds edges[j] <= x < edges[j + 1], the last bin its right edge too; -1 outside."""
    bins = len(edges) - 1
    j = np.searchsorted(edges, values, side="right") - 1
    j = np.where(j == bins, np.where(values == edges[-1], bins - 1, -1), j)
    return j


def _integer_counts(rows: np.ndarray, blocks: list[slice], lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Per column, how often each value lo..hi occurs (integer or bool rows)."""
    lo64, hi64 = lo.astype(np.int64), hi.astype(np.int64)
    counts = [np.zeros(int(h - lo) + 1, np.int64) for lo, h in zip(lo64, hi64)]
    for b in blocks:
        block = rows[b]
        for i, c in enumerate(counts):
            c += np.bincount(block[:, i].astype(np.int64) - lo64[i], minlength=len(c))
    return counts


def column_stats(rows: np.ndarray, count: int, config: LeRobotExportConfig) -> dict[str, np.ndarray]:
    """One feature's statistics over ``rows`` (N, D), per column, as LeRobot's ``get_feature_stats``
    on one batch: ``min`` and ``max`` (in the rows' dtype), ``mean`` and ``std`` (population),
    ``count`` (``[count]``), and each quantile read from a histogram of ``quantile_bins`` equal bins
    over [min - ``histogram_pad``, max + ``histogram_pad``] (``histogram_bins``, ``histogram_quantile``).
    Mean and std are float64 (LeRobot squares the rows in their own dtype, which overflows for uint8
    and uint16): integer and bool columns (of a range below a block) from the count of each of their
    values, exactly, other columns in two passes; blocks of ``stats_block_values`` values bound the memory."""
    n, d = rows.shape
    step = max(1, config.stats_block_values // max(d, 1))
    blocks = [slice(a, min(a + step, n)) for a in range(0, n, step)]
    lo, hi = rows.min(axis=0), rows.max(axis=0)
    bins = config.quantile_bins
    edges = [np.linspace(lo[i] - config.histogram_pad, hi[i] + config.histogram_pad, bins + 1) for i in range(d)]
    hist = np.zeros((d, bins))
    counted = rows.dtype.kind in "biu" and n and int((hi.astype(np.int64) - lo.astype(np.int64)).max()) < step
    if counted:
        mean, m2 = np.zeros(d), np.zeros(d)
        for i, c in enumerate(_integer_counts(rows, blocks, lo, hi)):
            values = np.arange(len(c), dtype=np.int64) + int(lo[i])
            mean[i] = (values * c).sum() / n
            m2[i] = (c * np.square(values - mean[i])).sum()
            present = c > 0
            hist[i] = np.bincount(histogram_bins(edges[i], values[present].astype(rows.dtype)), weights=c[present],
                                  minlength=bins)
    else:
        mean = sum(rows[b].sum(axis=0, dtype=np.float64) for b in blocks) / n
        m2 = sum(np.square(rows[b].astype(np.float64) - mean).sum(axis=0) for b in blocks)
        for b in blocks:
            block = rows[b]
            for i in range(d):
                j = histogram_bins(edges[i], block[:, i])
                hist[i] += np.bincount(j[j >= 0], minlength=bins)
    out = {"min": lo, "max": hi, "mean": mean, "std": np.sqrt(m2 / n), "count": np.array([count], np.int64)}
    for q in config.quantiles:
        out[quantile_name(q)] = np.array([histogram_quantile(hist[i], edges[i], q * n) for i in range(d)])
    return out


def feature_episode_stats(values: np.ndarray, ft: dict, config: LeRobotExportConfig) -> dict[str, np.ndarray]:
    """One feature's entry of an episode's statistics, shaped as LeRobot stores it: (D,) for an
    array feature of shape (..., D) ((1,) for scalars), (C, 1, 1) in [0, 1] for a video of C channels."""
    st = column_stats(*stat_rows(values, ft, config), config)
    if ft["dtype"] in ("video", "image"):
        st = {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in st.items()}
    return st


def episode_stats(ep: Episode, standard: dict[str, np.ndarray], features: dict[str, dict],
                  config: LeRobotExportConfig) -> dict[str, dict[str, np.ndarray]]:
    """The statistics of one episode, every feature (LeRobot's ``compute_episode_stats``; a video's
    from the raw frames, as LeRobot's from the frames it encodes)."""
    return {key: feature_episode_stats(feature_values(ep, standard, key), ft, config)
            for key, ft in features.items()}


def aggregate_stats(episodes: list[dict[str, dict[str, np.ndarray]]]) -> dict[str, dict[str, np.ndarray]]:
    """``meta/stats.json`` of per-episode statistics, LeRobot's ``aggregate_stats``: min of the mins,
    max of the maxes, the count-weighted mean, the std of the union (each episode's variance plus
    its squared distance to the mean, count-weighted), counts summed, each quantile the
    count-weighted mean of the episodes' quantiles."""
    out = {}
    for key in dict.fromkeys(k for ep in episodes for k in ep):
        sts = [ep[key] for ep in episodes if key in ep]
        means = np.stack([s["mean"] for s in sts])
        variances = np.stack([np.square(s["std"]) for s in sts])
        counts = np.stack([s["count"] for s in sts])
        total = counts.sum(axis=0)
        while counts.ndim < means.ndim:
            counts = counts[..., None]
        mean = (means * counts).sum(axis=0) / total
        variance = ((variances + np.square(means - mean)) * counts).sum(axis=0) / total
        agg = {"min": np.stack([s["min"] for s in sts]).min(axis=0),
               "max": np.stack([s["max"] for s in sts]).max(axis=0),
               "mean": mean, "std": np.sqrt(variance), "count": total}
        for q in (k for k in sts[0] if k[:1] == "q" and k[1:].isdigit()):
            if all(q in s for s in sts):
                agg[q] = (np.stack([s[q] for s in sts]) * counts).sum(axis=0) / total
        out[key] = agg
    return out


def stats_columns(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """An episode's statistics as the ``stats/<feature>/<stat>`` columns of ``meta/episodes``."""
    return {f"stats/{key}/{name}": value for key, st in stats.items() for name, value in st.items()}
