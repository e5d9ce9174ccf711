"""The object-blind reference (evaluation.blind_replay, assets.blind, report.blind): which demonstration it
replays, that each trial of a lockstep batch gets the demonstration's actions from its own reset on, that the
store keeps its entry beside every budget's policies, and (slow) the asset on a tiny simulated ball set through
to the report's row."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tacit_pipeline.episodes.format import FormatError, write_episode
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.blind_replay import (
    BLIND,
    BlindReplay,
    centre_demonstration,
    centre_episode,
    clock_builder,
    replay_actions,
)
from tacit_pipeline.evaluation.lockstep import lockstep_width, run_lockstep
from tacit_pipeline.evaluation.metrics import EvalConfig, summarise_trials
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.render import render_report
from tacit_pipeline.evaluation.rollout import RolloutConfig
from tests.factories import tiny_episode
from tests.test_report import block
from tests.test_trial_store import DESIGN, PROV, SETTINGS

CFG = ReportConfig(eval=EvalConfig(n_resamples=200))


# --------------------------------------------------------------------------- the demonstration


def test_centre_demonstration_is_nearest_the_centroid_ties_in_episode_order():
    # the five regions' centroid is (0.5, 0.0); episode 3 starts on it
    xy = [(0.4, -0.1), (0.6, -0.1), (0.4, 0.1), (0.5, 0.0), (0.6, 0.1)]
    assert centre_demonstration(xy) == 3
    # a skewed set: centroid (0.2, 0.0) lies nearest episode 1, not the middle of the extent
    assert centre_demonstration([(0.0, 0.0), (0.25, 0.0), (0.0, 0.0), (0.55, 0.0)]) == 1
    # two equally near: the first in episode order
    assert centre_demonstration([(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0)]) == 0
    assert centre_demonstration([(1.0, 0.0), (-1.0, 0.0)]) == 0
    # two objects: the joint configuration as one vector
    pairs = np.array([[(0.0, 0.0), (1.0, 1.0)], [(0.5, 0.5), (0.5, 0.5)], [(1.0, 1.0), (0.0, 0.0)]])
    assert centre_demonstration(pairs) == 1
    with pytest.raises(ValueError, match="start_xy"):
        centre_demonstration(np.zeros((0, 2)))


def _store(root, name, xy, actions=None, fps=20.0):
    ep = tiny_episode(name, T=12)
    ep.fps = fps
    ep.objects = np.zeros((12, 1, 7))
    ep.objects[:, 0, :2] = xy
    ep.objects[:, 0, 3] = 1.0
    if actions is not None:
        ep.action = actions.astype(np.float32)
    return write_episode(root, ep)


def test_centre_episode_and_its_actions_from_raw_stores(tmp_path):
    acts = np.arange(12 * 23, dtype=np.float64).reshape(12, 23) / 100
    paths = [_store(tmp_path, "a", (0.4, -0.1)), _store(tmp_path, "b", (0.5, 0.01), acts),
             _store(tmp_path, "c", (0.6, 0.1))]
    chosen = centre_episode(paths)
    assert chosen.name == "b.zarr"
    np.testing.assert_allclose(replay_actions(chosen, 20.0, 23), acts.astype(np.float32))
    with pytest.raises(FormatError, match=r"episode b: attribute 'fps': expected the rollout's control rate 30 Hz"):
        replay_actions(chosen, 30.0, 23)
    with pytest.raises(FormatError, match=r"episode b: array 'robot/action': expected \(T >= 1, 46\)"):
        replay_actions(chosen, 20.0, 46)


# --------------------------------------------------------------------------- the replay in a lockstep batch


class StepEnv:
    """A SimEnv stand-in that records every action it is given; ``time`` is steps / fps as SimEnv's."""

    fps = 20.0

    def __init__(self):
        self.k, self.applied = 0, []

    def calibration(self):
        return {}

    def reset(self, placement, seed):
        self.k = 0
        self.applied.append([])
        return self.frame()

    def step(self, action):
        self.applied[-1].append(np.asarray(action).copy())
        self.k += 1
        return self.frame()

    def frame(self):
        return {"time": self.k / self.fps, "tactile/depth": np.full((3, 2, 2), 0.02), "tactile/valid": np.ones(3, bool),
                "robot/palm_pose": np.eye(4)[None], "robot/fingertip_poses": np.tile(np.eye(4), (4, 1, 1))}

    def success(self):
        return False

    def object_position(self):
        return np.zeros(3)


def test_each_lockstep_trial_replays_from_its_own_reset_and_holds_the_last_action():
    T, n = 7, 3  # a demonstration shorter than the horizon, replanned every 3 steps
    actions = np.arange(T)[:, None] * np.ones((1, 23))
    policy = BlindReplay(actions, n_action_steps=n, horizon=5)
    rc = RolloutConfig(horizon_s=0.6, fps=20.0, n_action_steps=n, lockstep=2)  # 12 steps per trial
    assert lockstep_width(policy, rc) == 2  # stateless: the loop may batch it
    envs = [StepEnv(), StepEnv()]
    # three trials on two envs: the third starts in the first env once its first trial has finished
    specs = [(p, 0, {"trial": i}) for i, p in enumerate((0, 1, 2))]
    calls = []

    def spy(obs, generator=None):
        calls.append(obs["trial_step"].tolist())
        return policy(obs, generator=generator)

    spy.per_sample_generators = True
    run_lockstep(envs, specs, spy, clock_builder(rc.fps), rc)
    want = np.minimum(np.arange(rc.n_steps), T - 1)
    trials = [a for e in envs for a in e.applied]
    assert len(trials) == 3
    for applied in trials:
        got = np.asarray(applied)[:, 0]
        np.testing.assert_array_equal(got, want)  # the demonstration in order, then its last action held
    assert [0, 0] in calls and any(len(c) == 2 for c in calls)  # batched calls


def test_replay_batch_indexes_each_trial_by_its_own_step():
    actions = np.arange(10)[:, None] * np.ones((1, 4))
    out = BlindReplay(actions, n_action_steps=2, horizon=4)({"trial_step": np.array([0, 3, 9])})["action"]
    assert out.shape == (3, 4, 4)
    np.testing.assert_array_equal(out[:, :, 0].numpy(), [[0, 1, 2, 3], [3, 4, 5, 6], [9, 9, 9, 9]])


def test_lockstep_staggered_starts_keep_each_trial_s_own_clock():
    """A finished trial's env takes the next trial at a later tick than its neighbour's reset: each replay still
    starts at the demonstration's first action."""
    actions = np.arange(40)[:, None] * np.ones((1, 23))
    rc = RolloutConfig(horizon_s=0.3, fps=20.0, n_action_steps=2, lockstep=2, stop_on_success=True)

    class Stagger(StepEnv):
        def __init__(self, stop_after):
            super().__init__()
            self.stop_after = stop_after

        def success(self):
            return self.k >= self.stop_after

    envs = [Stagger(2), Stagger(10 ** 6)]  # env 0's trials end early: its next trial starts mid-way of env 1's
    run_lockstep(envs, [(0, 0, {"trial": i}) for i in range(4)], BlindReplay(actions, 2, 4), clock_builder(rc.fps), rc)
    for e in envs:
        for applied in e.applied:
            got = np.asarray(applied)[:, 0]
            np.testing.assert_array_equal(got, np.arange(len(got)))
    assert len(envs[0].applied) >= 2 and len(envs[1].applied[0]) == rc.n_steps


# --------------------------------------------------------------------------- the store and the report


BLIND_SETTINGS = {ts.REFERENCE_FIELD: BLIND.label, "demonstration": "sim_ball_002_p2_s2",
                  "sim": {"camera": [424, 240], "start_arm_jitter": 0.0}}


def _stored(tmp_path):
    log = pd.DataFrame(block("ball", "tacit", 1, 30, 20, 10))
    ts.write_summary(tmp_path, summarise_trials(log), task="ball", policy="tacit", seed=1, split="primary",
                     design=DESIGN, settings=SETTINGS, provenance=PROV, run_id="run-tacit")
    blind = pd.DataFrame(block("ball", BLIND.policy, BLIND.seed, 30, 30, 0))
    ts.write_summary(tmp_path, summarise_trials(blind), task="ball", policy=BLIND.policy, seed=BLIND.seed,
                     split="primary", design=DESIGN, settings=BLIND_SETTINGS, provenance=PROV, run_id="run-blind")
    return ts.read_store(tmp_path, ["ball"])


def test_select_sources_keeps_the_reference_whatever_the_budget_and_step_option(tmp_path):
    entries = _stored(tmp_path)
    for budget, option in ((2000, None), (8000, None), (8000, "max_pool"), (None, "bf16")):
        summaries, sources = ts.select_sources(entries, budget=budget, step_option=option)
        kept = set(summaries["policy"]) if len(summaries) else set()
        assert BLIND.policy in kept, (budget, option)
        assert ("tacit" in kept) == (budget in (None, 2000) and option in (None, "baseline")), (budget, option)
        row = sources[sources["policy"] == BLIND.policy].iloc[0]
        assert row["used"] and pd.isna(row["budget_steps"]) and pd.isna(row["step_option"])
    assert [ts.is_reference(e) for e in entries] == [e.record["key"]["policy"] == BLIND.policy for e in entries]


def test_report_shows_the_blind_row_and_says_what_it_already_passes(tmp_path):
    summaries, sources = ts.select_sources(_stored(tmp_path), budget=2000)
    res = render_report(None, out_dir=tmp_path / "out", config=CFG, summaries=summaries, sources=sources)
    table2 = pd.read_csv(tmp_path / "out" / "table2_reach_success.csv", index_col=0)
    assert table2.loc[BLIND.label, "Ball reach"] == "30/30" and table2.loc[BLIND.label, "Ball success"] == "0/30"
    assert table2.loc["TACIT", "Ball reach"] == "20/30"
    stages = pd.read_csv(tmp_path / "out" / "table_stages_ball.csv", index_col=0)
    assert stages.loc["reached", BLIND.label].startswith("30/30 (")
    approach = pd.read_csv(tmp_path / "out" / "table_approach.csv", index_col=0)
    assert str(approach.loc[f"ball {BLIND.label}", "Pre-arrival"]) == "0"
    md = res["markdown"]
    assert "## Object-blind reference" in md
    line = next(s for s in md.splitlines() if s.startswith("- **ball, primary**"))
    assert "already meets reached" in line and "cannot show localisation" in line
    assert "reached: the object-blind replay passes in 30/30" in line
    assert "placed: the object-blind replay passes in 0/30" in line and "placed" in line.split("can still")[0]
    # peg has trials of no reference: the report says the entry is missing
    log = pd.DataFrame(block("peg", "tacit", 1, 10, 10, 4))
    ts.write_summary(tmp_path, summarise_trials(log), task="peg", policy="tacit", seed=1, split="primary",
                     design=DESIGN, settings=SETTINGS, provenance=PROV, run_id="run-peg")
    summaries, sources = ts.select_sources(ts.read_store(tmp_path, ["ball", "peg"]), budget=2000)
    md = render_report(None, out_dir=tmp_path / "out2", config=CFG, summaries=summaries, sources=sources)["markdown"]
    assert "**peg, primary**: the object-blind replay entry is missing (materialise peg/blind_rollouts)" in md


# --------------------------------------------------------------------------- end to end on the simulator


@pytest.mark.slow  # two simulated ball demonstrations, five short closed-loop trials, the report (about a minute)
def test_blind_asset_on_simulated_ball_stores_the_design_and_the_report_shows_it(tmp_path):
    import dagster as dg

    from assets.blind import blind_rollout_asset
    from assets.evaluation import report_asset
    from assets.raw import sim_config
    from assets.resources import TacitSettings, write_json_atomic
    from assets.stored_runs import planned_design
    from tacit_pipeline.sim.cli import generate_dataset

    settings = TacitSettings(root=str(tmp_path / "data"), reports_dir=str(tmp_path / "reports"), eval_sessions=1,
                             eval_trials_per_placement=1, eval_horizon_s=1.5, eval_workers=1, camera_width=64,
                             camera_height=36, train_step_option="baseline")
    paths = generate_dataset("ball", settings.sim_raw_dir("ball"), n=2, seed=0, config=sim_config(settings),
                             progress=False)
    write_json_atomic(settings.manifest_path("ball"), {"task": "ball", "source": "simulator",
                                                       "episodes": [str(p) for p in paths], "rejected": {},
                                                       "warnings": []})
    res = dg.materialize([blind_rollout_asset("ball", "blind_rollouts"), report_asset("ball")],
                         resources={"settings": settings})
    assert res.success
    entries = [e for e in ts.read_store(settings.reports_dir, ["ball"]) if e.record["key"]["policy"] == BLIND.policy]
    assert len(entries) == 1
    rec = entries[0].record
    # the trial design of a trained policy's rollouts, as the study's planner derives it for TACIT
    assert rec["design"] == planned_design(settings, "ball", "tacit", "primary")
    assert rec["key"]["seed"] == BLIND.seed and rec["trials"] == 5 and "budget_steps" not in rec["settings"]
    assert rec["settings"]["demonstration"] == centre_episode(paths).name.removesuffix(".zarr")
    assert rec["settings"][ts.REFERENCE_FIELD] == BLIND.label and rec["settings"]["sim"]["camera"] == [64, 36]
    assert sorted(entries[0].trials["placement"]) == [0, 1, 2, 3, 4]
    text = (tmp_path / "reports" / "ball" / "report.md").read_text()
    row = next(s for s in text.splitlines() if s.startswith(f"| {BLIND.label} |"))
    assert row.count("/5") == 2  # Table II: the reference's ball reach and success over its 5 trials
    assert "- **ball, primary** (5 trials of" in text  # the per-metric notes
    # the learning curve's reference row: steps 0, the curve's design (1 session x 5 placements x 2 trials)
    from assets.curves import curve_dir, curves_asset

    res = dg.materialize([curves_asset("ball")], resources={"settings": settings}, partition_key=BLIND.policy)
    assert res.success
    curve = pd.read_csv(curve_dir(settings, "ball", BLIND.policy) / "learning_curve.csv")
    assert list(curve.policy) == [BLIND.policy] and list(curve.steps) == [0]
    assert list(curve.trials) == [5 * settings.curve_trials_per_placement * settings.curve_sessions]
    assert "stage_touched" in curve
