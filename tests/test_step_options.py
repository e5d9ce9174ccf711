"""The run-time choice of a training-step option (policies/step_options.py, docs/performance.md): the curve
rule on hand-built curve rows whose verdict is known, auto's choice over measured speed-ups, the choice kept
per machine, and the settings that carry the option into the training config, the run profile and the
curves' directory."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from assets.curves import curve_profile
from assets.resources import TacitSettings
from assets.training import train_config
from policies import step_options as so


def rows(*counts, trials=20):
    """Curve rows (steps 2k, 4k, 8k) from (success, lifted) pairs."""
    return [{"steps": s, "trials": trials, "success": k, "stage_lifted": lift}
            for s, (k, lift) in zip((2000, 4000, 8000), counts)]


BASE = rows((1, 5), (7, 13), (6, 19))  # TACIT's baseline curve on ball (relative_8k.csv)


def test_the_eligible_options_pass_the_rule_on_their_committed_curves():
    """ELIGIBLE is the rule's verdict on the committed side-by-side curve, not a claim typed beside it."""
    import pandas as pd

    curves = Path(__file__).resolve().parents[1] / "reports" / "ball" / "learning_curves"
    base = pd.read_csv(curves / "relative_8k.csv").query("policy == 'tacit'")
    option = pd.read_csv(curves / "tacit_max_pool_bf16_8k.csv")
    assert set(option["step_option"]) == {"max_pool+bf16"} and set(option["policy"]) == {"tacit"}
    ok, why = so.curve_not_worse(option.to_dict("records"), base.to_dict("records"))
    assert ok, why
    assert set(so.ELIGIBLE) == {"max_pool+bf16"}


def test_curve_rule_accepts_an_option_within_the_margin():
    ok, why = so.curve_not_worse(rows((0, 4), (6, 12), (4, 17)), BASE)
    assert ok and why.startswith("8000 steps: success 4 against 6, stage_lifted 17 against 19 of 20")


@pytest.mark.parametrize("option, reason", [
    (rows((1, 5), (7, 13), (3, 19)), "8000 steps: success 3 against 6: expected at least 4"),
    (rows((1, 5), (7, 13), (6, 16)), "8000 steps: stage_lifted 16 against 19: expected at least 17"),
    (rows((1, 5), (0, 13), (6, 19)), "4000 steps: success 0 against 7 (Fisher p = 0.008)"),
    (rows((1, 5), (7, 13)), "budgets [2000, 4000] against the baseline's [2000, 4000, 8000]: expected the same"),
    (rows((1, 5), (7, 13), (6, 19), trials=30), "2000 steps: 30 trials against 20: expected the same design"),
])
def test_curve_rule_refuses_a_worse_or_other_curve(option, reason):
    ok, why = so.curve_not_worse(option, BASE)
    assert not ok and why.startswith(reason), why


def test_a_fewer_success_snapshot_without_significance_passes():
    # 4k: 4 against 7 of 20 is Fisher p = 0.48, not below 0.05; the final budget is within the margin
    assert so.curve_not_worse(rows((1, 5), (4, 13), (6, 19)), BASE)[0]


def test_auto_takes_the_fastest_eligible_option_past_the_threshold():
    speed = {"max_pool": 1.05, "bf16": 1.6, "max_pool+bf16": 1.9}
    assert so.choose_step_option(speed, eligible={"bf16": "curve"}) == "bf16"  # the faster one is not eligible
    assert so.choose_step_option(speed, eligible={"bf16": "c", "max_pool+bf16": "c"}) == "max_pool+bf16"
    assert so.choose_step_option(speed, eligible={"max_pool": "curve"}) == "baseline"  # 1.05 < 1.10
    assert so.choose_step_option(speed, eligible={}) == "baseline"


def test_auto_without_an_eligible_option_measures_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr(so, "ELIGIBLE", {})

    def measure(options):
        raise AssertionError("measured")

    assert so.resolve_step_option("auto", measure) == ("baseline", {})
    assert so.machine_choice(tmp_path / "c.json", "auto", measure) == "baseline"
    assert not (tmp_path / "c.json").exists()
    assert so.resolve_step_option("bf16", measure) == ("bf16", {})  # a named option is itself


def test_the_machine_choice_is_measured_once_and_kept(monkeypatch, tmp_path):
    monkeypatch.setattr(so, "ELIGIBLE", {"bf16": "a curve"})
    calls = []

    def measure(options):
        calls.append(options)
        return {"bf16": 1.5, "bf16_median": 1.4}

    path = tmp_path / "step_option.json"
    assert so.machine_choice(path, "auto", measure) == "bf16"
    assert so.machine_choice(path, "auto", measure) == "bf16" and calls == [("bf16",)]
    record = json.loads(path.read_text())
    assert record["chosen"] == "bf16" and record["key"]["eligible"] == ["bf16"] and record["speedups"]["bf16"] == 1.5
    monkeypatch.setattr(so, "ELIGIBLE", {"bf16": "a curve", "max_pool": "another"})  # another rule: measured again
    assert so.machine_choice(path, "auto", lambda o: {"bf16": 1.05, "max_pool": 1.02}) == "baseline"


def test_a_runs_settings_record_names_its_option_only_where_it_is_not_the_baseline():
    from policies.checkpoint import identity_knobs
    from policies.checkpoint_info import settings_record

    base = train_config(TacitSettings(train_step_option="baseline"), 0)
    fast = so.apply_step_option(base, "max_pool+bf16")
    assert "step_option" not in settings_record(identity_knobs(base), 2000, None)  # as before options existed
    assert settings_record(identity_knobs(fast), 2000, None)["step_option"] == "max_pool+bf16"
    assert so.option_of(identity_knobs(so.apply_step_option(base, "bf16"))) == "bf16"


def test_settings_carry_the_option_into_config_profile_and_curves(tmp_path):
    s = TacitSettings(root=str(tmp_path), train_step_option="max_pool+bf16", train_max_steps=8000)
    cfg = train_config(s, 0)
    assert cfg.autocast_bf16 and cfg.policy.pointnet_pool == "max"
    assert s.run_profile == "cpu-8000steps-max_pool+bf16" and curve_profile(s) == "cpu-max_pool+bf16"
    base = TacitSettings(root=str(tmp_path), train_step_option="baseline", train_max_steps=8000)
    cfg0 = train_config(base, 0)
    assert not cfg0.autocast_bf16 and cfg0.policy.pointnet_pool == "amax"
    assert base.run_profile == "cpu-8000steps" and curve_profile(base) == "cpu"
    with pytest.raises(ValueError, match=r"^train step option 'fast': expected auto or one of baseline, max_pool"):
        TacitSettings(root=str(tmp_path), train_step_option="fast").step_option()


def test_the_action_frame_is_named_in_the_record_and_tags_profile_and_curves(tmp_path):
    """The cpu profile trains the paper's absolute joint targets; relative actions are a setting, named in every
    run's settings record and tagged in its run profile and curves' directory."""
    from policies.checkpoint import identity_knobs
    from policies.checkpoint_info import settings_record

    paper_frame = TacitSettings(root=str(tmp_path), train_step_option="baseline", train_max_steps=8000)
    relative = TacitSettings(root=str(tmp_path), train_step_option="baseline", train_max_steps=8000,
                             action_frame="relative")
    explicit = TacitSettings(root=str(tmp_path), train_step_option="baseline", action_frame="absolute")
    assert train_config(paper_frame, 0).policy.action_frame == "absolute"
    assert train_config(relative, 0).policy.action_frame == "relative"
    assert settings_record(identity_knobs(train_config(paper_frame, 0)), 8000, None)["action_frame"] == "absolute"
    assert settings_record(identity_knobs(train_config(relative, 0)), 8000, None)["action_frame"] == "relative"
    assert (paper_frame.run_profile, curve_profile(paper_frame)) == ("cpu-8000steps", "cpu")
    assert (relative.run_profile, curve_profile(relative)) == ("cpu-8000steps-relative", "cpu-relative")
    assert (explicit.run_profile, curve_profile(explicit)) == ("cpu", "cpu")  # the profile's own frame: no tag
