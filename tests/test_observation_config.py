"""The observation config travels with the data: label store, training set and checkpoint record it;
closed-loop evaluation uses the checkpoint's and refuses a different one with one line."""
from __future__ import annotations

import dataclasses

import pytest
import torch
import zarr

from policies import train
from policies.closed_loop import ClosedLoopConfig, evaluate_checkpoint
from tacit_pipeline.evaluation.rollout import RolloutConfig
from tacit_pipeline.labels.clouds import CloudConfig, with_workspace
from tacit_pipeline.labels.observation import (
    ObservationConfig,
    config_from_record,
    episode_labels,
    observation_record,
    record_difference,
)
from tacit_pipeline.labels.training_set import read_observation_record, write_labels_store, write_training_set
from tacit_pipeline.sim.config import SimConfig

from .label_factories import make_episode, schedule
from .policy_factories import tiny_policy_config, tiny_train_config
from .policy_factories import write_training_set as write_synthetic_training_set

BOX = ((0.15, -0.45, 0.012), (1.0, 0.45, 0.7))  # the simulator's ball workspace
OTHER = ((0.2, -0.4, 0.02), (0.9, 0.4, 0.6))


def test_crop_default_is_the_episode_workspace_then_the_room():
    cfg = CloudConfig()
    assert (cfg.crop_min, cfg.crop_max) == (None, None)
    got = with_workspace(cfg, [0.1, 0.2, 0.3], [0.4, 0.5, 0.6])
    assert (got.crop_min, got.crop_max) == ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6))
    explicit = with_workspace(CloudConfig(crop_min=(0, 0, 0), crop_max=(1, 1, 1)), [0.1, 0.2, 0.3], [0.4, 0.5, 0.6])
    assert explicit.crop_max == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="both corners"):
        with_workspace(cfg, [0.1, 0.2, 0.3], None)
    with pytest.raises(ValueError, match="min <= max"):
        with_workspace(CloudConfig(crop_min=(1, 0, 0), crop_max=(0, 1, 1)))


def test_episode_workspace_attribute_sets_the_crop_and_stores_record_it(tmp_path):
    ep = make_episode(schedule(40, 3, [(20, 30, 0, 40)]), episode_id="ep-w")
    wide = episode_labels(ep)
    ep.attrs.update(workspace_min=[0.0, -1.0, -0.1], workspace_max=[1.5, 1.0, 1.5])  # drops the points at x < 0
    narrow = episode_labels(ep)
    assert wide.camera_points[..., 0].min() < 0 <= narrow.camera_points[..., 0].min()
    cfg = ObservationConfig(events=dataclasses.replace(ObservationConfig().events, theta_on=7))
    record = observation_record(with_workspace_cfg(cfg, BOX))
    lstore = write_labels_store(tmp_path / "labels.zarr", [wide], observation=record)
    tstore = write_training_set(tmp_path / "train.zarr", [wide], observation=read_observation_record(lstore))
    for store in (lstore, tstore):
        back = config_from_record(read_observation_record(store))
        assert back.events.theta_on == 7 and (back.cloud.crop_min, back.cloud.crop_max) == BOX


def with_workspace_cfg(cfg: ObservationConfig, box) -> ObservationConfig:
    return dataclasses.replace(cfg, cloud=dataclasses.replace(cfg.cloud, crop_min=box[0], crop_max=box[1]))


def test_record_difference_names_the_field_and_compares_numbers_by_value():
    a = observation_record(with_workspace_cfg(ObservationConfig(), BOX))
    b = observation_record(with_workspace_cfg(ObservationConfig(), OTHER))
    assert record_difference(a["config"], a["config"]) is None
    assert record_difference(a["config"], b["config"]).startswith("cloud.crop_min: stored [0.15, -0.45, 0.012]")
    c = observation_record(dataclasses.replace(ObservationConfig(), events=dataclasses.replace(
        ObservationConfig().events, theta_on=5.0)))
    assert record_difference(observation_record(ObservationConfig())["config"], c["config"]) is None  # 5 == 5.0


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A tiny A2 checkpoint trained on a training set whose observation config has crop box BOX."""
    tmp = tmp_path_factory.mktemp("ckpt")
    arch = dict(n_camera=24, n_tactile_per_arm=900)  # the simulator's 3 x 300 taxels
    ts = write_synthetic_training_set(tmp / "train.zarr", tiny_policy_config("a2_vt_fusion", **arch))
    oc = ObservationConfig(cloud=CloudConfig(crop_min=BOX[0], crop_max=BOX[1], n_camera=24, n_dp3=30))
    zarr.open_group(str(ts), mode="r+").attrs["observation"] = observation_record(oc)
    r = train("a2_vt_fusion", ts, tmp / "run", config=tiny_train_config(steps=2, checkpoint_every=2, **arch), seed=1)
    return r.checkpoint_path, oc


def _closed_loop(observation, **rollout) -> ClosedLoopConfig:
    sim = SimConfig()
    sim.camera.width, sim.camera.height = 64, 36
    rc = RolloutConfig(horizon_s=0.2, placements=(0,), trials_per_placement=1, session_seeds=(0,), **rollout)
    return ClosedLoopConfig(workers=1, rollout=rc, sim=sim, observation=observation)


def test_checkpoint_records_the_training_set_observation_config(checkpoint):
    path, oc = checkpoint
    assert torch.load(path, weights_only=False)["observation"] == observation_record(oc)


def test_evaluation_with_another_crop_box_fails_with_one_line(checkpoint):
    path, oc = checkpoint
    other = dataclasses.replace(oc, cloud=dataclasses.replace(oc.cloud, crop_min=OTHER[0], crop_max=OTHER[1]))
    with pytest.raises(ValueError) as err:
        evaluate_checkpoint(path, "ball", {"task": "ball", "policy": "a2_vt_fusion", "seed": 1}, _closed_loop(other))
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("checkpoint checkpoint.pt: observation config differs from the one the policy was trained")
    assert "cloud.crop_min: stored [0.15, -0.45, 0.012], given [0.2, -0.4, 0.02]" in msg
    with pytest.raises(ValueError, match="field 'n_action_steps': the checkpoint executes 10 actions per call, got 4"):
        evaluate_checkpoint(path, "ball", {"task": "ball"}, _closed_loop(None, n_action_steps=4))


@pytest.mark.parametrize("given", ["stored", "none"])
def test_evaluation_with_the_stored_crop_box_proceeds(checkpoint, given):
    path, oc = checkpoint
    logs, _ = evaluate_checkpoint(path, "ball", {"task": "ball", "policy": "a2_vt_fusion", "seed": 1},
                                  _closed_loop(oc if given == "stored" else None))
    assert len(logs) == 5 and logs["replan"].sum() == 1  # 0.2 s at 20 Hz; one call executes 10 actions
    assert (logs["horizon_s"] == 0.2).all()
