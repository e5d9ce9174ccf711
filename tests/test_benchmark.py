"""The simulation benchmark: a fruit group end to end on tiny data, in process:
raw (2 simulated demonstrations, small camera) -> every episode partition -> labels (θ_on 20, the task's
default, in the observation record) -> a 4-step TACIT training -> one primary and one held-out
closed-loop trial with obj1_* and stage_* columns -> the cross-task benchmark report with Table IV's
fruit cell filled."""
from __future__ import annotations

import dagster as dg
import numpy as np
import pandas as pd
import pytest

from assets.definitions import defs
from assets.episodes import observation_config, registered_episodes
from assets.plan import ALL_EPISODES, stages
from assets.resources import TacitSettings
from tacit_pipeline.common.tasks import task_names
from tacit_pipeline.labels.training_set import read_observation_record
from tacit_pipeline.sim.tasks import BALL_STAGES, stage_metrics
from tests.group_runs import backfill_episodes, group_defs, run_job, tiny_settings

TASK = "fruit"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("bench")
    settings = tiny_settings(base)
    d = group_defs(TASK, settings, ("policy", "rollouts", "heldout_rollouts"))
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        keys = registered_episodes(instance, TASK)
        assert len(keys) == 2
        backfill_episodes(d, instance, keys)
        run_job(d, "aggregates", instance)
        run_job(d, "policy", instance, partition_key="tacit|1")
        report = run_job(d, "report", instance)
    return settings, report


def test_benchmark_tasks_are_groups_with_the_assets_of_ball():
    keys = {"/".join(k.path) for k in defs.resolve_asset_graph().get_all_asset_keys()}
    per_task = {k.split("/", 1)[1] for k in keys if k.startswith("ball/")}
    assert {k.split("/", 1)[0] for k in keys} == set(task_names()) | {"benchmark"}
    for task in task_names(benchmark=True):
        assert {f"{task}/{a}" for a in per_task} <= keys
        assert f"{task}_new_recorded_episodes" in {s.name for s in defs.sensors}
    assert "benchmark/report" in keys


def test_per_task_defaults():
    s = TacitSettings(n_demos=None, eval_trials_per_placement=None)
    assert (s.demos("ball"), s.demos("fruit"), s.demos("cube")) == (10, 50, 50)
    assert (s.eval_trials("peg"), s.eval_trials("cube")) == (2, 3)
    assert (s.task_theta_on("ball"), s.task_theta_on("fruit")) == (5.0, 20.0)
    assert TacitSettings(theta_on=7).task_theta_on("cube") == 7.0
    assert observation_config(s, "cube").events.theta_on == 20
    with pytest.raises(ValueError, match="task cube: field n_demos"):
        TacitSettings(n_demos=0).demos("cube")


def test_sim_plan_trains_a1_a2_tacit_on_every_benchmark_task():
    plan = stages("sim")
    assert plan[1] == [(f"{t}/episode_labels", ALL_EPISODES) for t in ("fruit", "peg_grid", "cube", "handover")]
    assert [p for _, p in plan[3]] == ["a1_dp3|1", "a2_vt_fusion|1", "tacit|1"] * 4
    assert plan[-1] == [("benchmark/report", None)]
    assert all(t in ("ball", "peg") for stage in stages("default") for sel, _ in stage for t in [sel.split("/")[0]])


@pytest.mark.slow
def test_fruit_labels_carry_theta_on_20(run):
    settings, _ = run
    for path in (settings.layout().labels(TASK), settings.layout().training_set(TASK)):
        assert read_observation_record(path)["config"]["events"]["theta_on"] == 20


@pytest.mark.slow
def test_fruit_trials_log_both_objects_and_stages(run):
    settings, _ = run
    for split in ("primary", "heldout"):
        log = pd.read_parquet(settings.layout().rollout(TASK, settings.run_profile, split, "tacit", 1))
        assert {"obj1_x", "obj1_y", "obj1_z", "stage_orange_lifted", "stage_lime_lifted", "eval_seed"} <= set(log)
        assert log["trial"].nunique() == 1 and set(log["eval_seed"]) == {0}
        assert log["time"].diff().dropna().round(6).eq(round(1 / 30, 6)).all()  # the task's 30 Hz
        objects = np.stack([log[[f"{o}_{a}" for a in "xyz"]].to_numpy() for o in ("obj", "obj1")], axis=1)
        assert not np.allclose(objects[:, 0], objects[:, 1])
        for name in ("orange_lifted", "lime_lifted"):  # "reached by step t": never un-reached
            assert np.all(np.diff(log[f"stage_{name}"].to_numpy().astype(int)) >= 0)


@pytest.mark.slow
def test_benchmark_report_fills_table_iv_for_fruit(run):
    settings, report = run
    table = pd.read_csv(f"{settings.reports_dir}/benchmark/table4_sim_success.csv", index_col=0)
    fruit = table.loc[table.index.str.lower().str.startswith("fruit")].iloc[0]
    assert fruit["TACIT"] != "—" and "(" in fruit["TACIT"] and fruit["A1 DP3"] == "—", fruit.to_dict()
    cube = table.loc[table.index.str.lower().str.startswith("cube")].iloc[0]
    assert (cube == "—").all()
    md = open(f"{settings.reports_dir}/benchmark/report.md").read()
    assert "fruit primary, TACIT: 1 rollouts = 1 evaluation seeds" in md
    t5 = pd.read_csv(f"{settings.reports_dir}/benchmark/table5_sim_heldout.csv", index_col=0)
    assert t5.loc[[i for i in t5.index if "orange" in i.lower()][0], "TACIT"] != "—"


@pytest.mark.slow
def test_each_rollout_stores_its_summary_with_what_produced_it_and_the_report_lists_it(run):
    from tacit_pipeline.evaluation import trial_store as ts

    settings, _ = run
    entries = {e.record["key"]["split"]: e for e in ts.read_store(settings.reports_dir, [TASK])}
    assert set(entries) == {"primary", "heldout"}
    md = open(f"{settings.reports_dir}/benchmark/report.md").read()
    for split, e in entries.items():
        rec = e.record
        assert rec["design"]["control_rate_hz"] == 30.0 and rec["design"]["trials_per_placement"] == 1
        assert rec["design"]["session_seeds"] == [0] and len(rec["design"]["placements"]) == 1
        assert rec["settings"]["budget_steps"] == 4 and rec["settings"]["profile"] == settings.profile
        assert rec["settings"]["observation"] != "unknown" and rec["provenance"]["cpu"]["model"]
        assert len(rec["provenance"]["code"]["commit"]) in (40, len("unknown"))
        assert {"stage_orange_lifted", "eval_seed"} <= set(e.trials) and len(e.trials) == 1
        log = pd.read_parquet(settings.layout().rollout(TASK, settings.run_profile, split, "tacit", 1))
        assert set(log["run_id"]) == {rec["run_id"]}  # the per-step log names the run of its summary
        assert f"| {e.source} |" in md
    assert "## Sources" in md and "exist on this machine for: fruit heldout TACIT seed 1; fruit primary TACIT" in md


def test_stage_columns_match_stage_metrics_of_each_prefix():
    from tacit_pipeline.evaluation.trial_log import stage_columns
    from tacit_pipeline.sim.config import TaskConfig

    cfg = TaskConfig()
    T = 12
    o = np.zeros((T, 2, 7))
    o[:, :, 3] = 1.0
    o[:, 0, 2], o[:, 1, 2] = 0.04, 0.03
    o[7:, 0, 2] += 0.2  # the orange rises at step 7, the lime never
    cols = stage_columns(TASK, o, cfg)
    for t in range(T):
        ref = stage_metrics(TASK, o[: t + 1], cfg)
        assert {k: bool(v[t]) for k, v in cols.items()} == {f"stage_{k}": v for k, v in ref.items()}


@pytest.mark.slow
def test_cube_and_ball_trials_log_their_stages():
    from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trial
    from tacit_pipeline.sim.env import SimEnv
    from tacit_pipeline.sim.replay import small_camera

    class Hold:  # holds the observed joint state: nothing moves, no stage is reached
        n_action_steps = 4

        def __call__(self, obs):
            return {"action": obs["state"][:, None].repeat(1, 8, 1)}

    logs = {}
    for task in ("cube", "ball"):
        env = SimEnv(task, small_camera())
        rc = RolloutConfig(horizon_s=0.3, fps=env.fps)
        logs[task] = run_trial(env, Hold(), lambda frame, calib: {"state": frame["robot/state"]}, 3, 7,
                               {"task": task, "policy": "hold", "seed": 1}, rc)
    cube = logs["cube"]
    assert {"obj1_x", "stage_cube1_lift_or_stack", "stage_cube1_stack", "stage_cube2_lift_or_stack"} <= set(cube)
    assert not cube.filter(like="stage_").to_numpy().any() and len(cube) == 10  # 0.3 s at 30 Hz, and the reset
    ball = logs["ball"]  # one object (no obj1_*), its own stages (sim.tasks.BALL_STAGES), none reached holding still
    assert not [c for c in ball if c.startswith("obj1_")]
    assert [c for c in ball if c.startswith("stage_")] == [f"stage_{s}" for s in BALL_STAGES]
    assert not ball.filter(like="stage_").to_numpy().any() and not ball["hand_contact"].any()
