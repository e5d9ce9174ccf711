"""The Dagster code location: `dagster dev -w dagster_workspace.yaml` or `-m assets.definitions`.

``build_definitions`` builds one asset group per registered task (``common.tasks``: the same assets for
every task) and the cross-task benchmark report over the simulation-benchmark tasks; ``defs`` is it over
the registry as imported. A task registered before building (``register_task``) is a group like the others.
"""
from __future__ import annotations

import os
from collections.abc import Iterable

import dagster as dg

from tacit_pipeline.common.tasks import task_names, task_spec

from .blind import BLIND_SPLITS, blind_rollout_asset
from .curves import curves_asset
from .episodes import episode_labels_asset, new_episodes_sensor
from .evaluation import SPLITS, benchmark_report_asset, report_asset, rollout_asset
from .export import lerobot_export_asset
from .labels import coverage_asset, labels_asset, labels_check, training_set_asset
from .raw import raw_demonstrations_asset, raw_validation_check
from .resources import TacitSettings
from .study import CONTROL_TASKS
from .training import policy_asset
from .viewer import episode_view_asset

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
        from dagster_k8s import k8s_job_executor  # the optional extra k8s

        return k8s_job_executor
    raise ValueError(f"{EXECUTOR_ENV}={name!r}: expected one of {', '.join(EXECUTORS)}")


def task_assets(task: str) -> list[dg.AssetsDefinition]:
    """Every asset of one task's group: raw demonstrations, per-episode labels, label store, coverage and
    training set, the policy x seed checkpoints, primary and held-out rollouts, the object-blind reference's
    rollouts (assets.blind), the report, learning curves, the LeRobot export and the episode viewer."""
    return [raw_demonstrations_asset(task), episode_labels_asset(task), labels_asset(task), coverage_asset(task),
            training_set_asset(task), policy_asset(task), *(rollout_asset(task, n) for n in SPLITS),
            *(blind_rollout_asset(task, n) for n in BLIND_SPLITS), report_asset(task), curves_asset(task),
            lerobot_export_asset(task), episode_view_asset(task)]


def build_definitions(tasks: Iterable[str] | None = None) -> dg.Definitions:
    """The code location over ``tasks`` (default: every registered task, in registry order)."""
    tasks = task_names() if tasks is None else tuple(tasks)
    benchmark = tuple(t for t in tasks if task_spec(t).benchmark)
    return dg.Definitions(
        assets=[a for t in tasks for a in task_assets(t)]
        + [benchmark_report_asset(benchmark, tuple(t for t in CONTROL_TASKS if t in tasks))],
        asset_checks=[c for t in tasks for c in (raw_validation_check(t), labels_check(t))],
        sensors=[new_episodes_sensor(t) for t in tasks],
        resources={"settings": TacitSettings()},
        executor=executor_for(os.environ.get(EXECUTOR_ENV, "in_process")),
    )


defs = build_definitions()
