"""Label coverage statistics as §IV-C reports them ("Label coverage").

Per variant (TACIT, TACIT-contact): events in total and per demonstration, retained frames
/ total frames and the percentage, demonstrations covered (at least one retained frame in
any hand), and retained frames whose aligned target peak is below η. For bimanual data a
frame is counted once per hand (frames_total = sum of T * arms).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from tacit_pipeline.labels.targets import LabelConfig


@dataclass(frozen=True)
class CoverageConfig:
    eta: float = LabelConfig.eta  # peak threshold of the "aligned peak below η" count (docs/method.md)


COLUMNS = (
    "events_total", "events_per_demo", "frames_retained", "frames_total", "retained_percent",
    "demos_covered", "demos_total", "low_peak_frames",
)


def label_coverage(labels: list, config: CoverageConfig = CoverageConfig()) -> pd.DataFrame:
    """Coverage table (index ``tacit``, ``tacit_contact``; columns ``COLUMNS``) over a list of
    ``EpisodeLabels`` (paper §IV-C). Use ``.to_dict("index")`` for a plain dict."""
    n_demo = len(labels)
    events = int(sum(lb.n_events for lb in labels))
    total = int(sum(lb.n_frames * lb.arms for lb in labels))
    rows = {}
    for name, mask_of, target_of in (
        ("tacit", lambda lb: lb.tacit_mask, lambda lb: lb.tacit_target),
        ("tacit_contact", lambda lb: lb.contact_mask, lambda lb: lb.contact_target),
    ):
        retained = 0
        covered = 0
        low = 0
        for lb in labels:
            mask = np.asarray(mask_of(lb), dtype=bool)
            target = np.asarray(target_of(lb))
            n = int(mask.sum())
            retained += n
            covered += int(n > 0)
            if n:
                peak = target.max(axis=-1)
                low += int(np.count_nonzero(mask & (peak < config.eta)))
        rows[name] = {
            "events_total": events,
            "events_per_demo": events / n_demo if n_demo else float("nan"),
            "frames_retained": retained,
            "frames_total": total,
            "retained_percent": 100.0 * retained / total if total else float("nan"),
            "demos_covered": covered,
            "demos_total": n_demo,
            "low_peak_frames": low,
        }
    return pd.DataFrame.from_dict(rows, orient="index", columns=list(COLUMNS))
