"""The plans of `make run`, `make reproduce`, `make curves`, `make sim` and `make study` name only assets
and partitions that exist; the study plan's listing carries its estimate and the measurements it uses."""
from __future__ import annotations

import pytest

from assets import run_all
from assets.curves import CURVE_POLICIES
from assets.definitions import defs
from assets.plan import ALL_EPISODES, PLANS, stages
from assets.training import POLICY_PARTITIONS


def _keys() -> set[str]:
    return {"/".join(k.path) for k in defs.resolve_asset_graph().get_all_asset_keys()}


@pytest.mark.parametrize("plan", ["default", "reproduce", "curves", "sim", "study"])
def test_plan_selects_existing_assets_and_partitions(plan):
    keys = _keys()
    partitions = set(POLICY_PARTITIONS.get_partition_keys()) | set(CURVE_POLICIES.get_partition_keys())
    for stage in stages(plan):
        for selection, partition in stage:
            assert set(selection.split(",")) <= keys, selection
            if partition == ALL_EPISODES:  # every episode partition of a per-episode asset, one run
                assert selection.endswith("/episode_labels"), selection
                continue
            assert partition is None or partition in partitions, partition


def test_default_plan_is_the_papers_seed_one_comparison_on_ball_and_peg():
    plan = stages("default")
    assert plan[1] == [(f"{t}/episode_labels", ALL_EPISODES) for t in ("ball", "peg")]
    assert plan[3] == [(f"{t}/policy,{t}/rollouts", f"{p}|1") for t in ("ball", "peg")
                       for p in ("a1_dp3", "a2_vt_fusion", "tacit")]
    assert plan[-1] == [("ball/report", None), ("peg/report", None)]


def test_reproduce_plan_covers_both_tasks_five_policies_three_seeds():
    steps = [s for stage in stages("reproduce") for s in stage if s[1] and s[1] != ALL_EPISODES]
    assert len(steps) == 2 * 5 * 3
    assert all("heldout_rollouts" in sel for sel, _ in steps)


def test_curves_plan_trains_a1_a2_tacit_and_the_oracle_on_ball():
    plan = stages("curves")
    assert plan[3] == [("ball/learning_curves", p) for p in ("a1_dp3", "a2_vt_fusion", "tacit", "tacit_oracle")]
    assert plan[-1] == [("ball/report", None)]


def test_study_is_a_plan_and_parts_belong_to_it_alone():
    assert PLANS == ("default", "reproduce", "curves", "sim", "study")
    with pytest.raises(ValueError, match="parts select steps of the study plan only"):
        stages("sim", parts="table4")
    with pytest.raises(SystemExit):
        run_all.main(["--plan", "sim", "--only", "table4", "--list"])


def test_study_listing_gives_each_step_its_estimate_and_names_the_measurements(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # an empty store and no checkpoint here: every step listed, training counted
    monkeypatch.delenv("TACIT_STUDY_PARTS", raising=False)
    assert run_all.main(["--plan", "study", "--only", "table6-seed1", "--list", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "stage 3: asset materialize -m assets.definitions --select ball/policy,ball/rollouts --partition tacit|1" \
        in out
    # the study's budget at the measured rates; under the paper's frame, whose budget curve has not given its
    # verdict (policies.config.study_budget), the profile's 2,000 steps: 2,000 x 0.22 s + 30 x 600 x 3.0 ms = 494 s
    assert "primary for table6-seed1 | ~8 core-min: training 2,000 steps x 0.22 s + primary 30 trials x 600 " \
           "steps x 3.0 ms" in out
    assert "heldout" not in out  # the subset has no Table V cell; peg_grid's shared cell fills Table IV too
    assert "--select peg_grid/policy,peg_grid/rollouts --partition tacit|1\n    primary for table4, table6-seed1" in out
    total = [line for line in out.splitlines() if line.startswith("estimate: ")]
    assert len(total) == 1 and "core-hours at the measured rates" in total[0]
    for name in ("ball_control_step_s = 0.003", "fruit_control_step_s = 0.0264", "train_step_s_tacit = 0.22"):
        assert name in out
