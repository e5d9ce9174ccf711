"""Tracking slope (paper §IV-D, Eq. 5, Table III): the least-squares fit q_j = β o_j + α of the palm at
closest approach on the object position over the trials of one checkpoint and horizontal axis, with a 95 %
interval from a seeded bootstrap that resamples whole placements (clusters). ``tracking_slope`` fits one axis
from arrays; ``tracking_slopes`` fits every checkpoint and axis of a trial log or its per-trial summary
(``metrics.summarise_trials``)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from tacit_pipeline.evaluation.metrics import (
    APPROACH_RULE,
    APPROACH_RULE_COLUMN,
    EvalConfig,
    group_keys,
    summarise_trials,
)


@dataclass(frozen=True)
class SlopeResult:
    """Tracking slope β and intercept α with a cluster-bootstrap interval (paper §IV-D)."""

    beta: float
    alpha: float
    ci_low: float
    ci_high: float
    contains_zero: bool
    contains_one: bool
    n_trials: int = 0
    n_placements: int = 0
    n_degenerate: int = 0  # resamples with a single distinct placement (slope undefined)


def _slope_from_sums(n, so, sq, soo, soq):
    """Least-squares slope and intercept from sufficient statistics (broadcasts)."""
    den = n * soo - so * so
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = (n * soq - so * sq) / den
        alpha = (sq - beta * so) / n
    return beta, alpha, den


def cluster_bootstrap_counts(n_clusters: int, config: EvalConfig = EvalConfig()) -> np.ndarray:
    """Cluster bootstrap design (B, P) int: row b says how many times each of the P
    placements enters resample b. Each resample draws P placements with replacement and
    takes *all* trials of each drawn placement, so a resample is a multiset of whole
    placements. Seeded by ``config.seed``."""
    if n_clusters < 1:
        raise ValueError(f"field 'placement': expected at least one placement, got {n_clusters}")
    rng = np.random.default_rng(config.seed)
    draws = rng.integers(0, n_clusters, size=(config.n_resamples, n_clusters))
    counts = np.zeros((config.n_resamples, n_clusters), dtype=np.int64)
    np.add.at(counts, (np.arange(config.n_resamples)[:, None], draws), 1)
    return counts


def tracking_slope(q, o, placement, config: EvalConfig = EvalConfig()) -> SlopeResult:
    """Tracking slope (paper §IV-D, Eq. 5): least-squares fit q_j = β o_j + α + ε_j over
    trials j of one horizontal axis, with a 95 % percentile interval from a bootstrap over
    placements.

    Args: ``q (J,)`` palm coordinate at closest approach, ``o (J,)`` per-placement median
    object coordinate, ``placement (J,)`` placement label of each trial.

    The bootstrap resamples the placements (the independent unit, §IV-D), each with all its
    trials, ``n_resamples`` times (``cluster_bootstrap_counts``), refits β on each resample
    and takes the (1-c)/2 and (1+c)/2 percentiles. ``scipy.stats.bootstrap`` resamples
    observations of each sample independently and has no cluster option, and resamples that
    draw a single placement have no defined slope, so this is an explicit seeded cluster
    bootstrap; such degenerate resamples are dropped and counted in ``n_degenerate``.
    """
    q = np.asarray(q, dtype=np.float64)
    o = np.asarray(o, dtype=np.float64)
    pl = np.asarray(placement)
    if q.ndim != 1 or q.shape != o.shape or pl.shape != q.shape:
        raise ValueError(f"fields 'q', 'o', 'placement': expected equal (J,) shapes, got {q.shape}, {o.shape}, "
                         f"{pl.shape}")
    if not (np.isfinite(q).all() and np.isfinite(o).all()):
        raise ValueError("fields 'q', 'o': expected finite values")
    labels, inv = np.unique(pl, return_inverse=True)
    if labels.size < 2:
        raise ValueError(f"field 'placement': expected at least two placements for a slope, got {labels.size}")
    beta, alpha, den = _slope_from_sums(q.size, o.sum(), q.sum(), (o * o).sum(), (o * q).sum())
    if not den > 0:
        raise ValueError("field 'o': expected object positions that differ between placements")
    # per-placement sufficient statistics, then every resample as a weighted sum of them
    stats = np.stack([np.bincount(inv, weights=w, minlength=labels.size)
                      for w in (np.ones_like(o), o, q, o * o, o * q)], axis=1)  # (P, 5)
    counts = cluster_bootstrap_counts(labels.size, config)
    tot = counts @ stats  # (B, 5)
    b, _, d = _slope_from_sums(*tot.T)
    scale = max(float(np.ptp(o)), 1e-12) ** 2 * tot[:, 0] ** 2
    ok = d > 1e-9 * scale
    lo_q, hi_q = 50 * (1 - config.confidence), 50 * (1 + config.confidence)
    lo, hi = np.percentile(b[ok], [lo_q, hi_q]) if ok.any() else (np.nan, np.nan)
    return SlopeResult(beta=float(beta), alpha=float(alpha), ci_low=float(lo), ci_high=float(hi),
                       contains_zero=bool(lo <= 0.0 <= hi), contains_one=bool(lo <= 1.0 <= hi),
                       n_trials=int(q.size), n_placements=int(labels.size),
                       n_degenerate=int((~ok).sum()))


def _summary(df: pd.DataFrame, config: EvalConfig) -> pd.DataFrame:
    return df if "q_x" in df.columns else summarise_trials(df, config)


def tracking_slopes(trials_df: pd.DataFrame, config: EvalConfig = EvalConfig()) -> pd.DataFrame:
    """Tracking slopes (paper §IV-D, Table III) per checkpoint and horizontal axis.

    Accepts a per-step trial log or the output of ``summarise_trials``. Returns one row per
    (task, [split], policy, seed, axis) with the ``SlopeResult`` fields; a checkpoint whose
    trials cover fewer than two distinct placements gets NaN fields.
    """
    s = _summary(trials_df, config)
    keys = group_keys(s)
    rows = []
    for key, g in s.groupby(keys, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        for a in config.slope_axes:
            row = dict(zip(keys, key), axis=a)
            try:
                res = tracking_slope(g[f"q_{a}"].to_numpy(), g[f"o_{a}"].to_numpy(),
                                     g["placement"].to_numpy(), config)
                row.update(vars(res))
            except ValueError:
                row.update(beta=np.nan, alpha=np.nan, ci_low=np.nan, ci_high=np.nan,
                           contains_zero=False, contains_one=False, n_trials=len(g),
                           n_placements=int(g["placement"].nunique()), n_degenerate=0)
            rows.append(row)
    return pd.DataFrame(rows)


def approach_rows(summary: pd.DataFrame, logs: pd.DataFrame | None = None,
                  config: EvalConfig = EvalConfig()) -> tuple[pd.DataFrame, list[tuple]]:
    """The per-trial rows whose closest approach is the paper's (``metrics.APPROACH_RULE``: against the located
    start o_j), for Table III and the offsets figure. A checkpoint whose stored summary holds an earlier rule's
    (against the moving object) is summarised again from its per-step rows in ``logs`` where they exist here;
    where they do not, it is left out and returned among the cells (task, split, policy, seed) that say so."""
    if summary.empty:
        return summary, []
    keys = group_keys(summary)
    current = summary[APPROACH_RULE_COLUMN].eq(APPROACH_RULE) if APPROACH_RULE_COLUMN in summary else \
        pd.Series(False, index=summary.index)
    out, gone = [summary[current]], []
    for key, g in summary[~current].groupby(keys, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        rows = None
        if logs is not None and not logs.empty and all(k in logs for k in keys):
            rows = logs[np.logical_and.reduce([logs[k].eq(v).to_numpy() for k, v in zip(keys, key)])]
        if rows is not None and len(rows) and rows["trial"].nunique() == len(g):
            out.append(summarise_trials(rows, config))
        else:
            gone.append(tuple(dict(zip(keys, key)).get(k) for k in ("task", "split", "policy", "seed")))
    return pd.concat(out, ignore_index=True), gone
