"""The bimanual floor: the handover group end to end on tiny data, in process (the pattern of
tests/test_benchmark.py): raw (2 simulated two-arm demonstrations, small camera) -> every episode partition ->
labels (arms = 2, per hand, θ_on 20) -> the training set (46-D state/action, 600 camera + 1,800 tactile points)
-> a 4-step TACIT training (two attention heads, 46-D actions) and a 4-step A1 (2,400 camera points) -> one
closed-loop handover trial (arm 1's columns, 46-D actions executed, stage_* columns) -> the benchmark report's
Table IV "Bimanual handover" cell."""
from __future__ import annotations

import dagster as dg
import numpy as np
import pandas as pd
import pytest
import zarr

from assets.episodes import registered_episodes
from assets.resources import TacitSettings
from tacit_pipeline.common.tasks import task_names
from tacit_pipeline.labels.training_set import read_observation_record
from tacit_pipeline.sim.env import SimEnv
from tests.group_runs import backfill_episodes, group_defs, run_job, tiny_settings

TASK = "handover"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("handover")
    settings = tiny_settings(base)
    d = group_defs(TASK, settings)
    executed: list[tuple[int, ...]] = []  # the shape of every action the closed loop applies to the env
    step = SimEnv.step

    def recording_step(self, action):
        if self.task == TASK and not self._recording_demo:
            executed.append(np.shape(action))
        return step(self, action)

    mp = pytest.MonkeyPatch()
    mp.setattr(SimEnv, "_recording_demo", False, raising=False)
    mp.setattr(SimEnv, "step", recording_step)
    with dg.instance_for_test() as instance:
        SimEnv._recording_demo = True
        run_job(d, "raw", instance)
        SimEnv._recording_demo = False
        keys = registered_episodes(instance, TASK)
        assert len(keys) == 2
        backfill_episodes(d, instance, keys)
        run_job(d, "aggregates", instance)
        run_job(d, "policy", instance, partition_key="tacit|1")
        run_job(d, "train", instance, partition_key="a1_dp3|1")  # A1: the 2,400-point camera cloud, no head
        report = run_job(d, "report", instance)
    mp.undo()
    return settings, report, executed


def test_handover_is_the_fourth_benchmark_task():
    s = TacitSettings(n_demos=None, eval_trials_per_placement=None)
    assert task_names(benchmark=True) == ("fruit", "peg_grid", "cube", "handover")
    assert (s.demos(TASK), s.eval_trials(TASK), s.task_theta_on(TASK)) == (20, 3, 20.0)


@pytest.mark.slow
def test_handover_labels_are_per_hand(run):
    settings, _, _ = run
    layout = settings.layout()
    for path in (layout.labels(TASK), layout.training_set(TASK)):
        assert read_observation_record(path)["config"]["events"]["theta_on"] == 20
    labels = zarr.open_group(str(layout.labels(TASK)), mode="r")
    assert len(labels.attrs["episode_ids"]) == 2
    for name in labels.attrs["episode_ids"]:
        g = labels[name]
        assert g.attrs["arms"] == 2
        T = g["action"].shape[0]
        assert g["action"].shape == g["agent_pos"].shape == (T, 46)
        assert g["tacit_mask"].shape == g["contact_mask"].shape == (2, T)
        assert g["tacit_target"].shape == (2, T, 600)
        for hand in (0, 1):  # each hand of the scripted handover touches the jug, and its pre-contact mask is set
            assert g[f"events_h{hand}"].shape[0] >= 1
            assert g["tacit_mask"][hand].any()
        assert g["point_cloud"].shape == (T, 600 + 1800, 6) and g["dp3_points"].shape == (T, 2400, 3)


@pytest.mark.slow
def test_handover_training_set_is_46d_with_600_plus_1800_points(run):
    settings, _, _ = run
    ts = zarr.open_group(str(settings.layout().training_set(TASK)), mode="r")
    assert (ts.attrs["arms"], ts.attrs["n_camera"], ts.attrs["task"]) == (2, 600, TASK)
    N = ts["data/state"].shape[0]
    assert ts["data/state"].shape == ts["data/action"].shape == (N, 46)
    cloud = ts["data/point_cloud"][:50]
    assert ts["data/point_cloud"].shape == (N, 2400, 6) and ts["data/dp3_point_cloud"].shape == (N, 2400, 3)
    assert not cloud[:, 600:, 4].any() and not cloud[:, :600, 5].any()  # camera first, then 2 x 3 x 300 tactile
    assert ts["data/tacit_mask"].shape == (N, 2) and ts["data/tacit_target"].shape == (N, 2, 600)


@pytest.mark.slow
def test_handover_tacit_has_two_heads_and_46d_actions(run):
    from policies.train import load_policy

    settings, _, _ = run
    policy = load_policy(settings.layout().checkpoint_dir(TASK, settings.run_profile, "tacit", 1) / "checkpoint.pt")
    c = policy.config
    assert (c.arms, len(policy.heads), c.state_dim, c.action_dim, c.n_points, c.n_camera) == (2, 2, 46, 46, 2400, 600)


@pytest.mark.slow
def test_handover_a1_sees_2400_camera_points(run):
    from policies.train import load_policy

    settings, _, _ = run
    policy = load_policy(settings.layout().checkpoint_dir(TASK, settings.run_profile, "a1_dp3", 1) / "checkpoint.pt")
    c = policy.config
    assert (c.arms, len(policy.heads), c.cloud_key, c.n_points, c.action_dim) == (2, 0, "dp3_point_cloud", 2400, 46)


@pytest.mark.slow
def test_handover_trial_logs_both_arms_its_stages_and_46d_actions(run):
    settings, _, executed = run
    log = pd.read_parquet(settings.layout().rollout(TASK, settings.run_profile, "primary", "tacit", 1))
    arm1 = [f"{p}_{a}_arm1" for p in ("palm", "tip0", "tip1", "tip2") for a in "xyz"]
    stages = ["stage_jug_lifted", "stage_transferred", "stage_in_basket"]
    assert set(arm1 + stages) <= set(log) and not [c for c in log if c.startswith("obj1_")]
    assert log["trial"].nunique() == 1 and len(log) == len(executed) + 1  # the reset frame, then one per action
    assert set(executed) == {(46,)}
    assert not np.allclose(log[["palm_x", "palm_y", "palm_z"]].to_numpy(), log[arm1[:3]].to_numpy())
    assert log["attn_centroid_x"][log["replan"]].notna().all()
    for name in stages:  # "reached by step t": never un-reached
        assert np.all(np.diff(log[name].to_numpy().astype(int)) >= 0)
    assert log["success"].dtype == bool


@pytest.mark.slow
def test_benchmark_report_fills_table_iv_for_handover(run):
    settings, _, _ = run
    table = pd.read_csv(f"{settings.reports_dir}/benchmark/table4_sim_success.csv", index_col=0)
    row = table.loc["Bimanual handover"]
    assert row["TACIT"].endswith(("(0/1)", "(1/1)")), row.to_dict()  # one trial of TACIT seed 1
    assert row["A1 DP3"] == "—"
    assert (table.drop(index="Bimanual handover") == "—").all().all()
