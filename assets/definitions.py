"""The Dagster code location: `dagster dev -w dagster_workspace.yaml` or `-m assets.definitions`."""
from __future__ import annotations

import dagster as dg

from .curves import CURVE_ASSETS
from .evaluation import EVAL_ASSETS
from .labels import LABEL_ASSETS, LABEL_CHECKS
from .raw import RAW_ASSETS, RAW_CHECKS
from .resources import TacitSettings
from .training import TRAINING_ASSETS

defs = dg.Definitions(
    assets=[*RAW_ASSETS, *LABEL_ASSETS, *TRAINING_ASSETS, *EVAL_ASSETS, *CURVE_ASSETS],
    asset_checks=[*RAW_CHECKS, *LABEL_CHECKS],
    resources={"settings": TacitSettings()},
    # steps run one after another in the run's process: on a 2-core machine a subprocess per
    # step only adds start-up time (torch, open3d, mujoco imports); rollouts parallelise inside.
    executor=dg.in_process_executor,
)
