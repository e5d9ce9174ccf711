"""Per-episode partitions: a new recorded episode is registered by the sensor and
labelled alone; the other partitions' files stay byte-identical, and the task-level label
store, coverage and training set equal those of a from-scratch run over the same episodes."""
from __future__ import annotations

import shutil

import dagster as dg
import numpy as np
import pandas as pd
import pytest
import zarr

from assets.episodes import episode_partitions, registered_episodes
from assets.resources import TacitSettings
from tacit_pipeline.episodes.format import write_episode
from tacit_pipeline.labels.training_set import read_labels_store

from .factories import tree_digest
from .group_runs import backfill_episodes, group_defs, run_job
from .label_factories import make_episode, schedule

TASK = "ball"
KEY = dg.AssetKey([TASK, "episode_labels"])


def _episode(i: int):
    # one contact run per episode, at a different onset and depth each, so the episodes differ
    return make_episode(schedule(160, 3, [(40 + 5 * i, 100 + 5 * i, 0, 20 + 3 * i)]), episode_id=f"e{i}")


def _settings(root, recorded) -> TacitSettings:
    # the synthetic scene sits around the world origin: a box that keeps it
    return TacitSettings(root=str(root), recorded_dirs={TASK: str(recorded)},
                         crop_min=[-1.0, -1.0, -0.1], crop_max=[1.5, 1.0, 1.5])


def _materialized_partitions(result) -> list[str]:
    return sorted(m.partition for m in result.asset_materializations_for_node(result.job_def.nodes[0].name))


def _partition_digests(root, names) -> dict[str, str]:
    return {n: tree_digest(root / TASK / "episodes" / n / "labels.zarr") for n in names}


def _labels_metadata(result) -> dict:
    mat = next(m for m in result.get_asset_materialization_events() if m.asset_key == dg.AssetKey([TASK, "labels"]))
    return {k: v.value for k, v in mat.materialization.metadata.items()}


@pytest.fixture(scope="module")
def incremental(tmp_path_factory):
    base = tmp_path_factory.mktemp("partitions")
    rec, root = base / "recorded", base / "data"
    for i in range(5):
        write_episode(rec, _episode(i))
    settings = _settings(root, rec)
    d = group_defs(TASK, settings)
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        first = [f"e{i}" for i in range(5)]
        assert registered_episodes(instance, TASK) == first
        assert _materialized_partitions(backfill_episodes(d, instance, first)) == first
        run_job(d, "aggregates", instance)
        before = _partition_digests(root, first)

        write_episode(rec, _episode(5))  # a new recording lands in the watched directory
        sensor = d.get_sensor_def(f"{TASK}_new_recorded_episodes")
        with dg.build_sensor_context(instance=instance, resources={"settings": settings},
                                     definitions=d) as ctx:
            tick = sensor(ctx)
        assert isinstance(tick, dg.SensorResult)
        [add] = tick.dynamic_partitions_requests
        assert add.partition_keys == ["e5"] and add.partitions_def_name == episode_partitions(TASK).name
        [request] = tick.run_requests
        assert request.partition_key == "e5" and list(request.asset_selection) == [KEY]
        instance.add_dynamic_partitions(add.partitions_def_name, add.partition_keys)  # what the daemon applies
        one = run_job(d, "episodes", instance, partition_key=request.partition_key)
        assert _materialized_partitions(one) == ["e5"]
        after = _partition_digests(root, first)
        aggregate = run_job(d, "aggregates", instance)
        with dg.build_sensor_context(instance=instance, resources={"settings": settings}, definitions=d) as ctx:
            again = sensor(ctx)  # nothing new on the next tick
    return dict(root=root, rec=rec, before=before, after=after, labels_md=_labels_metadata(aggregate), again=again)


@pytest.mark.slow
def test_a_new_episode_touches_only_its_own_partition(incremental):
    assert incremental["after"] == incremental["before"]  # the five earlier partitions, byte for byte
    assert (incremental["root"] / TASK / "episodes" / "e5" / "labels.zarr").is_dir()
    assert isinstance(incremental["again"], dg.SkipReason)  # the next tick finds nothing new


@pytest.mark.slow
def test_the_task_level_assets_gather_six_reusing_every_partition(incremental):
    md = incremental["labels_md"]
    assert md["episodes"] == 6 and md["reused_partitions"] == 6 and md["labelled_in_this_run"] == 0
    ts = zarr.open_group(str(incremental["root"] / TASK / "training_set.zarr"), mode="r")
    assert list(ts.attrs["episode_ids"]) == [f"e{i}" for i in range(6)]
    assert ts["meta/episode_ends"].shape == (6,)


@pytest.mark.slow
def test_incremental_equals_from_scratch(incremental, tmp_path):
    """Six episodes from scratch in one run (no partition materialised: the labels asset labels
    them itself) give the same label store, coverage and training-set arrays."""
    rec = tmp_path / "recorded"
    shutil.copytree(incremental["rec"], rec)
    d = group_defs(TASK, _settings(tmp_path / "data", rec))
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        md = _labels_metadata(run_job(d, "aggregates", instance))
    assert md["reused_partitions"] == 0 and md["labelled_in_this_run"] == 6
    a_root, b_root = incremental["root"] / TASK, tmp_path / "data" / TASK
    a = zarr.open_group(str(a_root / "training_set.zarr"), mode="r")
    b = zarr.open_group(str(b_root / "training_set.zarr"), mode="r")
    assert sorted(a["data"].array_keys()) == sorted(b["data"].array_keys())
    for k in a["data"].array_keys():
        np.testing.assert_array_equal(a["data"][k][...], b["data"][k][...], err_msg=k)
    np.testing.assert_array_equal(a["meta/episode_ends"][...], b["meta/episode_ends"][...])
    assert a.attrs["observation"] == b.attrs["observation"]
    coverage = [pd.read_csv(r / "label_coverage.csv") for r in (a_root, b_root)]
    pd.testing.assert_frame_equal(*coverage)
    for x, y in zip(read_labels_store(a_root / "labels.zarr"), read_labels_store(b_root / "labels.zarr")):
        assert x.episode_id == y.episode_id and x.events == y.events
        np.testing.assert_array_equal(x.contact_mask, y.contact_mask)
        np.testing.assert_array_equal(x.tacit_target, y.tacit_target)


@pytest.mark.slow
def test_a_changed_raw_store_is_relabelled_not_reused(incremental, tmp_path):
    """A partition built from other bytes of its raw store is stale: the labels asset labels the
    episode again (and says so) instead of reusing it."""
    rec = tmp_path / "recorded"
    shutil.copytree(incremental["rec"], rec)
    root = tmp_path / "data"
    shutil.copytree(incremental["root"], root)
    changed = _episode(9)
    changed.episode_id = "e2"
    shutil.rmtree(rec / "e2.zarr")
    write_episode(rec, changed)
    d = group_defs(TASK, _settings(root, rec))
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        md = _labels_metadata(run_job(d, "aggregates", instance))
    assert md["reused_partitions"] == 5 and md["labelled_in_this_run"] == 1
    [e2] = [x for x in read_labels_store(root / TASK / "labels.zarr") if x.episode_id == "e2"]
    [stale] = read_labels_store(root / TASK / "episodes" / "e2" / "labels.zarr")
    assert e2.events[0][0].start != stale.events[0][0].start  # the new bytes' event, not the partition's


@pytest.mark.slow
def test_a_set_with_two_crop_boxes_is_refused_naming_the_episode(tmp_path):
    """Each episode is labelled with its own workspace box; a set that mixes boxes would mix
    policy inputs, so the labels asset refuses it in one line naming the episode and the field."""
    rec = tmp_path / "recorded"
    for i, xmin in enumerate((-1.0, -0.9)):
        ep = _episode(i)
        ep.attrs.update(workspace_min=[xmin, -1.0, -0.1], workspace_max=[1.5, 1.0, 1.5])
        write_episode(rec, ep)
    settings = TacitSettings(root=str(tmp_path / "data"), recorded_dirs={TASK: str(rec)})  # no explicit crop
    d = group_defs(TASK, settings)
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        result = d.resolve_job_def("aggregates").execute_in_process(instance=instance, raise_on_error=False)
    assert not result.success
    [failure] = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    err = failure.event_specific_data.error
    messages = []
    while err is not None:
        messages.append(err.message.strip())
        err = err.cause
    line = next(m for m in messages if m.startswith("ValueError: episode e1"))
    assert "\n" not in line and "config.cloud.crop_min" in line and "settings.crop_min/crop_max" in line
    assert not (tmp_path / "data" / TASK / "labels.zarr").exists()
