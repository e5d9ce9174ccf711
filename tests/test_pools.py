"""Concurrency pools: training, rollout and curve steps hold a slot of the ``gpu`` pool.

With a pool limit of 1, two training partitions launched as two `dagster asset materialize`
processes, the second while the first trains, run one after the other: measured on the default (SQLite) instance and
the in-process executor of `dagster asset materialize`, both of which enforce pool limits in
this Dagster (the executor claims a slot in the instance's storage before a step starts).
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest

from assets.compute import GPU_POOL
from assets.instance import write_instance_yaml
from policies.config import policy_config
from tacit_pipeline.common.paths import DataLayout

from .policy_factories import write_training_set

ROOT = Path(__file__).resolve().parents[1]
DAGSTER = Path(sys.executable).parent / "dagster"
PARTITIONS = ("tacit|1", "tacit|2")  # two training seeds of one policy: two checkpoints, one training set
STEP = "ball__policy"
RUN_TIMEOUT_S = 300
# training steps of the first and the second partition: the first trains long enough that the second run starts
# (imports and all, on a loaded machine too) and reaches the pool while the first still holds the slot
TRAIN_STEPS = (150, 10)
POLL_S = 0.2
POOLED = {"policy", "rollouts", "heldout_rollouts", "learning_curves"}


def test_training_rollout_and_curve_steps_are_in_the_gpu_pool_and_nothing_else_is():
    from assets.definitions import defs
    from tacit_pipeline.common.tasks import task_names

    graph = defs.resolve_asset_graph()
    pools = {"/".join(k.path): graph.get(k).pools or set() for k in graph.get_all_asset_keys()}
    for key, pool in pools.items():
        assert pool == ({GPU_POOL} if key.split("/")[-1] in POOLED else set()), (key, pool)
    assert {k for k, p in pools.items() if p} == {f"{t}/{a}" for t in task_names() for a in POOLED}


def test_default_instance_sets_no_pool_limit(tmp_path):
    """`make run` trains three policies side by side on the default instance: no limit may hold them."""
    write_instance_yaml(tmp_path / "dagster.yaml")
    with dg.DagsterInstance.from_config(str(tmp_path)) as instance:
        assert instance.get_concurrency_config().pool_config.default_pool_limit is None
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).limit is None  # none stored either


def _step_interval(instance: dg.DagsterInstance, run_id: str) -> tuple[float, float]:
    start = instance.all_logs(run_id, of_type=dg.DagsterEventType.STEP_START)
    end = instance.all_logs(run_id, of_type=dg.DagsterEventType.STEP_SUCCESS)
    assert [e.step_key for e in start] == [STEP] and [e.step_key for e in end] == [STEP]
    return start[0].timestamp, end[0].timestamp


@pytest.mark.slow
def test_two_training_partitions_never_overlap_with_a_gpu_limit_of_one(tmp_path, monkeypatch):
    home, data = tmp_path / "dagster_home", tmp_path / "data"
    write_instance_yaml(home / "dagster.yaml")
    ts = DataLayout(str(data)).training_set("ball")
    ts.parent.mkdir(parents=True)
    write_training_set(ts, policy_config("tacit", "cpu"))  # the real training asset, on synthetic data
    env = dict(os.environ, DAGSTER_HOME=str(home), TACIT_DATA_ROOT=str(data), OMP_NUM_THREADS="1")
    for cmd in (["instance", "migrate"], ["instance", "concurrency", "set", GPU_POOL, "1"]):  # the documented commands
        subprocess.run([str(DAGSTER), *cmd], cwd=ROOT, env=env, check=True, capture_output=True)
    launch = lambda p, steps: subprocess.Popen(  # noqa: E731
        [str(DAGSTER), "asset", "materialize", "-m", "assets.definitions", "--select", "ball/policy", "--partition",
         p], cwd=ROOT, env=dict(env, TACIT_TRAIN_MAX_STEPS=str(steps)), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    # The second is launched once the first holds the slot: Dagster 1.13's slot claim is check-then-update
    # (claim_concurrency_slot), so two steps claiming in the same instant can both win it (seen here once,
    # on a loaded machine). A pool limits steps that start apart, not a simultaneous race.
    first = launch(PARTITIONS[0], TRAIN_STEPS[0])
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    deadline = time.monotonic() + RUN_TIMEOUT_S
    with dg.DagsterInstance.get() as instance:
        while not any(instance.all_logs(r.run_id, of_type=dg.DagsterEventType.STEP_START)
                      for r in instance.get_runs()):
            assert first.poll() is None and time.monotonic() < deadline, "the first run never started its step"
            time.sleep(POLL_S)
    procs = [first, launch(PARTITIONS[1], TRAIN_STEPS[1])]
    outputs = [p.communicate(timeout=RUN_TIMEOUT_S)[0] for p in procs]
    for p, out in zip(procs, outputs):
        assert p.returncode == 0, out[-3000:]

    with dg.DagsterInstance.get() as instance:
        runs = instance.get_runs()
        assert sorted(r.tags["dagster/partition"] for r in runs) == sorted(PARTITIONS)
        assert all(r.status == dg.DagsterRunStatus.SUCCESS for r in runs)
        (s1, e1), (s2, e2) = sorted(_step_interval(instance, r.run_id) for r in runs)
        _, second = sorted(runs, key=lambda r: _step_interval(instance, r.run_id))
        assert e1 <= s2, f"training steps overlap: [{s1:.2f}, {e1:.2f}] and [{s2:.2f}, {e2:.2f}]"
        # launched together: the second run had started, and was held by the pool, before the first step ended
        run_start = instance.all_logs(second.run_id, of_type=dg.DagsterEventType.RUN_START)[0].timestamp
        assert run_start < e1, "the second run started only after the first finished: nothing was tested"
        blocked = [e for e in instance.all_logs(second.run_id, of_type=dg.DagsterEventType.ENGINE_EVENT)
                   if e.message == f"Step blocked by limit for pool {GPU_POOL}"]
        assert blocked and blocked[0].timestamp < e1
        assert instance.event_log_storage.get_concurrency_info(GPU_POOL).active_slot_count == 0  # slot released
    for p, steps in zip(PARTITIONS, TRAIN_STEPS):
        policy, seed = p.split("|")  # each under its budget's run profile (TacitSettings.run_profile)
        ckpt = DataLayout(str(data)).checkpoint_dir("ball", f"cpu-{steps}steps", policy, int(seed)) / "checkpoint.pt"
        assert ckpt.exists()
