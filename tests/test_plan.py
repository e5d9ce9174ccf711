"""The `make run` and `make reproduce` plans name only assets and partitions that exist."""
from __future__ import annotations

import pytest

from assets.curves import CURVE_POLICIES
from assets.definitions import defs
from assets.plan import ALL_EPISODES, stages
from assets.training import POLICY_PARTITIONS


def _keys() -> set[str]:
    return {"/".join(k.path) for k in defs.resolve_asset_graph().get_all_asset_keys()}


@pytest.mark.parametrize("plan", ["default", "reproduce", "curves", "sim"])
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
