"""Statistics of the report's counts (ours; the paper gives counts alone): the Wilson score interval given
with every count, and the two-sided Fisher exact test of one policy's count against another's on the same
measure. Pure functions of the counts; the level is ``EvalConfig.count_confidence``. Definitions and a worked
example: ``docs/evaluation.md``."""
from __future__ import annotations

import numpy as np
from scipy.stats import fisher_exact, norm

from tacit_pipeline.evaluation.metrics import EvalConfig


def wilson_interval(k: int, n: int, config: EvalConfig = EvalConfig()) -> tuple[float, float]:
    """Wilson score interval (ours, for every reported count) of a proportion ``k / n`` at level
    ``count_confidence``: (c -+ h) / (1 + z^2 / n) with c = p + z^2 / 2n, h = z sqrt(p (1 - p) / n + z^2 / 4n^2),
    z the normal quantile of (1 + level) / 2. Unlike the Wald interval it stays inside [0, 1] and is not empty
    at 0 / n or n / n. Returns (low, high) as fractions."""
    k, n = int(k), int(n)
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"field 'count': expected 0 <= k <= n and n >= 1, got {k}/{n}")
    z = float(norm.ppf(0.5 * (1.0 + config.count_confidence)))
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))


def fisher_exact_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided Fisher exact test (ours, policy against policy on one measure) of ``k1 / n1`` against
    ``k2 / n2``: ``scipy.stats.fisher_exact`` on the 2 x 2 table [[k1, n1 - k1], [k2, n2 - k2]]."""
    for k, n in ((k1, n1), (k2, n2)):
        if n < 1 or not 0 <= k <= n:
            raise ValueError(f"field 'count': expected 0 <= k <= n and n >= 1, got {k}/{n}")
    return float(fisher_exact([[int(k1), int(n1 - k1)], [int(k2), int(n2 - k2)]], alternative="two-sided").pvalue)
