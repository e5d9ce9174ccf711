"""One benchmark task's Dagster group run end to end on tiny data, in process (tests/test_benchmark.py,
tests/test_handover_pipeline.py): the settings of a tiny run, the group's jobs and one job's execution."""
from __future__ import annotations

import dagster as dg

from assets.definitions import defs
from assets.episodes import episode_partitions
from assets.resources import TacitSettings


def tiny_settings(base) -> TacitSettings:
    """Two simulated demonstrations at a small camera, a 4-step training and one 1 s trial per split."""
    return TacitSettings(root=str(base / "data"), reports_dir=str(base / "reports"), n_demos=2,
                         camera_width=128, camera_height=72, expert_replay=False, train_max_steps=4,
                         eval_sessions=1, eval_trials_per_placement=1, eval_max_placements=1, eval_horizon_s=1.0,
                         eval_workers=1, demo_start_episodes=0)


def group_defs(task: str, settings: TacitSettings,
               policy_assets: tuple[str, ...] = ("policy", "rollouts")) -> dg.Definitions:
    """The code location's assets with the jobs ``raw``, ``episodes`` (the task's episode partitions),
    ``aggregates`` (labels, coverage, training set), ``policy`` (``policy_assets`` of the task), ``train``
    (the policy alone) and ``report`` (the cross-task ``benchmark/report``)."""
    def key(*a: str) -> dg.AssetKey:
        return dg.AssetKey([task, *a])

    jobs = [dg.define_asset_job("raw", selection=[key("raw_demonstrations")]),
            dg.define_asset_job("episodes", selection=[key("episode_labels")], partitions_def=episode_partitions(task)),
            dg.define_asset_job("aggregates", selection=[key(a) for a in ("labels", "label_coverage", "training_set")]),
            dg.define_asset_job("policy", selection=[key(a) for a in policy_assets]),
            dg.define_asset_job("train", selection=[key("policy")]),
            dg.define_asset_job("report", selection=[dg.AssetKey(["benchmark", "report"])])]
    return dg.Definitions(assets=defs.assets, asset_checks=defs.asset_checks, sensors=defs.sensors, jobs=jobs,
                          resources={"settings": settings})


def run_job(d: dg.Definitions, job: str, instance, **kw):
    """Execute ``job`` of ``d`` in process on ``instance``; it must succeed."""
    result = d.resolve_job_def(job).execute_in_process(instance=instance, **kw)
    assert result.success
    return result


def backfill_episodes(d: dg.Definitions, instance, keys: list[str]):
    """Every registered episode partition in one run (the single-run backfill of ``make run``)."""
    return run_job(d, "episodes", instance, tags={"dagster/asset_partition_range_start": keys[0],
                                                  "dagster/asset_partition_range_end": keys[-1]})
