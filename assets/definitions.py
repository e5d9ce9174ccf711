"""The Dagster code location: `dagster dev -w dagster_workspace.yaml` or `-m assets.definitions`."""
from __future__ import annotations

import dagster as dg

from .raw import RAW_ASSETS, RAW_CHECKS
from .resources import TacitSettings

defs = dg.Definitions(
    assets=[*RAW_ASSETS],
    asset_checks=[*RAW_CHECKS],
    resources={"settings": TacitSettings()},
)
