"""The Dagster code location: `dagster dev -w dagster_workspace.yaml` or `-m assets.definitions`."""
from __future__ import annotations

import os

import dagster as dg

from .curves import CURVE_ASSETS
from .episodes import EPISODE_ASSETS, EPISODE_SENSORS
from .evaluation import EVAL_ASSETS
from .export import EXPORT_ASSETS
from .labels import LABEL_ASSETS, LABEL_CHECKS
from .raw import RAW_ASSETS, RAW_CHECKS
from .resources import TacitSettings
from .training import TRAINING_ASSETS
from .viewer import VIEWER_ASSETS

EXECUTOR_ENV = "TACIT_EXECUTOR"
EXECUTORS = ("in_process", "k8s")


def executor_for(name: str) -> dg.ExecutorDefinition:
    """``in_process`` (default): steps run one after another in the run's process: on a 2-core machine a
    subprocess per step only adds start-up time (torch, open3d, mujoco imports); rollouts parallelise
    inside. ``k8s`` (extra ``k8s``, docs/scaling.md): dagster-k8s's ``k8s_job_executor``, each step
    its own Kubernetes Job with the step's ``dagster-k8s/config`` tag (one GPU for training and rollouts)."""
    if name == "in_process":
        return dg.in_process_executor
    if name == "k8s":
        from dagster_k8s import k8s_job_executor

        return k8s_job_executor
    raise ValueError(f"{EXECUTOR_ENV}={name!r}: expected one of {', '.join(EXECUTORS)}")


defs = dg.Definitions(
    assets=[*RAW_ASSETS, *EPISODE_ASSETS, *LABEL_ASSETS, *TRAINING_ASSETS, *EVAL_ASSETS, *CURVE_ASSETS,
            *EXPORT_ASSETS, *VIEWER_ASSETS],
    asset_checks=[*RAW_CHECKS, *LABEL_CHECKS],
    sensors=EPISODE_SENSORS,
    resources={"settings": TacitSettings()},
    executor=executor_for(os.environ.get(EXECUTOR_ENV, "in_process")),
)
