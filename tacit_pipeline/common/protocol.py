"""Protocol values that several pipeline stages share, each owned here once (layer 0).

The label chain (contact evidence), the simulator (gel sensor), the rollouts and the
diagnostics all need the same activation depth and horizon. Each stage's config reads its
default from ``PROTOCOL``; closed-loop evaluation passes the label chain's value on to the
rollout, so the stages cannot disagree at run time.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Protocol:
    """The paper's shared protocol values (docs/method.md, paper §III-A, §IV-D)."""

    active_depth: float = 0.0085  # m; a taxel is active when its gel depth is strictly below this (§III-A, §IV-D)
    horizon_s: float = 30.0  # s; policy-execution horizon of a trial and cap of a demonstration (§IV-D)


PROTOCOL = Protocol()
