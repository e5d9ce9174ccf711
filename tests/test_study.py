"""The study plan (`make study`, assets/study.py): its cells and their trials against the paper's design
(Tables IV, V and VI), the order of its steps, the parts a subset selects, the resume rule on a store
holding finished summaries (with the expected entry derived from the settings alone and checked against
what the rollout asset records on a tiny run), and --commit-results on a temporary git repository."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import dagster as dg
import pandas as pd
import pytest

from assets import run_all
from assets.commit_results import CommitRefused, ResultCommitter, commit_message
from assets.episodes import registered_episodes
from assets.plan import ALL_EPISODES, SIM_POLICIES
from assets.resources import TacitSettings
from assets.stored_runs import expected_run, store_status
from assets.study import CONTROL_TASKS, parse_parts, parse_tasks, rollout_cells, study_cells, study_plan, study_settings
from assets.study_estimate import MEASURED, step_estimate, wall_seconds
from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import task_names
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.sim.tasks import HELDOUT
from tests.group_runs import backfill_episodes, group_defs, run_job, tiny_settings

# the paper's design (§IV "Simulation" and §IV-D): rollouts per policy of Table IV (primary) and Table V
# (held-out), and Table VI's trials per training seed
PAPER_PRIMARY = {"fruit": 225, "peg_grid": 81, "cube": 225, "handover": 90}
PAPER_HELDOUT = {"fruit": 144, "peg_grid": 36, "cube": 144}
PAPER_CONTROL = {"ball": 30, "peg_grid": 81}
CONTROL_POLICIES = ("a2_vt_fusion", "a2_5_attention_unsupervised", "tacit_contact", "tacit")  # A2, A2.5, TACIT-c, TACIT


def paper_settings(base: Path, **kw) -> TacitSettings:
    """The paper's trial design whatever the environment sets (three evaluation seeds, every placement, the
    task's sweeps, 30 s), data and store under ``base``."""
    design = dict(root=str(base / "data"), reports_dir=str(base / "reports"), eval_sessions=3,
                  eval_trials_per_placement=None, eval_max_placements=0, eval_horizon_s=PROTOCOL.horizon_s,
                  train_max_steps=0, train_lr_schedule_steps=0)
    return TacitSettings(**{**design, **kw})


def rollout_steps(plan) -> list[list[tuple[str, str]]]:
    return [[s for s in st if s[1] and s[1] != ALL_EPISODES] for st in plan.stages
            if any(s[1] and s[1] != ALL_EPISODES for s in st)]


def summary(n: int) -> pd.DataFrame:
    """A hand-built per-trial summary of ``n`` trials (the store keeps whatever columns it is given)."""
    return pd.DataFrame({"trial": range(n), "reach": [True] * n, "success": [i % 3 == 0 for i in range(n)]})


def store(settings: TacitSettings, task: str, policy: str, seed: int, split: str, n: int | None = None, **changes):
    """Store a finished summary of the run the rollout asset would store (``changes``: other settings)."""
    run = expected_run(settings, task, policy, seed, split)
    return ts.write_summary(settings.reports_dir, summary(run.trials if n is None else n), task=task, policy=policy,
                            seed=seed, split=split, design=run.design, settings={**run.settings, **changes},
                            provenance=None)


# --------------------------------------------------------------------------- design


def test_trials_per_policy_are_the_papers(tmp_path):
    s = paper_settings(tmp_path)
    for task, n in PAPER_PRIMARY.items():
        assert expected_run(s, task, "tacit", 1, "primary").trials == n, task
    for task, n in PAPER_HELDOUT.items():
        assert expected_run(s, task, "tacit", 1, "heldout").trials == n, task
    # handover's held-out count is not in the paper's text: its 8 held-out configurations x 3 sweeps x 3 seeds
    assert expected_run(s, "handover", "a1_dp3", 1, "heldout").trials == len(HELDOUT["handover"]) * 3 * 3 == 72
    for task, n in PAPER_CONTROL.items():
        for seed in (1, 2, 3):
            assert expected_run(s, task, "a2_5_attention_unsupervised", seed, "primary").trials == n
    # the rates of the closed loop: ball at 20 Hz (600 steps of 30 s), the benchmark tasks at 30 Hz
    assert expected_run(s, "ball", "tacit", 1, "primary").horizon_steps == 600
    assert expected_run(s, "fruit", "tacit", 1, "primary").horizon_steps == 900


def test_study_cells_are_tables_iv_v_and_vi_each_once():
    cells = study_cells()
    keys = [c.key for c in cells]
    assert len(keys) == len(set(keys))
    sim = {(t, p, 1, sp) for t in task_names(benchmark=True) for p in SIM_POLICIES for sp in ("primary", "heldout")}
    control = {(t, p, k, "primary") for t in CONTROL_TASKS for p in CONTROL_POLICIES for k in (1, 2, 3)}
    assert CONTROL_POLICIES == ReportConfig().control_policies and SIM_POLICIES == ("a1_dp3", "a2_vt_fusion", "tacit")
    assert set(keys) == sim | control
    assert len(keys) == 4 * 3 * 2 + 2 * 4 * 3 - 2  # peg_grid A2 and TACIT at seed 1: one rollout for IV and VI
    shared = {c.key: c.parts for c in cells if len(c.parts) > 1}
    assert shared == {("peg_grid", "a2_vt_fusion", 1, "primary"): ("table4", "table6-seed1"),
                      ("peg_grid", "tacit", 1, "primary"): ("table4", "table6-seed1")}


def test_study_plan_steps_and_their_order(tmp_path):
    s = paper_settings(tmp_path)
    plan = study_plan(s, resume=False)
    steps = [st for stage in plan.stages for st in stage]
    assert len(steps) == len(set(steps))  # no step twice
    data = [st for st in steps if st[1] in (None, ALL_EPISODES) and not st[0].endswith("/report")
            and "/blind_" not in st[0]]
    assert len(data) == 3 * 5 and plan.stages[0][0] == ("ball/raw_demonstrations", None)  # 5 tasks, 3 data stages
    assert plan.stages[-1] == [("ball/report", None), ("peg_grid/report", None), ("benchmark/report", None)]
    # the object-blind reference: one step per evaluated task before the reports, held-out where the task has cells
    blind = dict(plan.stages[-2])
    assert set(blind) == {f"{t}/blind_rollouts,{t}/blind_heldout_rollouts" for t in
                          ("ball", "peg_grid", "fruit", "cube", "handover") if t != "ball"} | {"ball/blind_rollouts"}
    assert set(blind.values()) == {None}
    stages = rollout_steps(plan)
    assert len(stages) == 3 and sum(map(len, stages)) == 34  # 24 sim cells in 12 steps + 24 - 2 Table VI steps
    seeds = [{int(p.split("|")[1]) for _, p in st} for st in stages]
    assert seeds == [{1}, {2}, {3}]  # seed 1 of every column, Tables IV/V included, finishes before seeds 2 and 3
    for st in stages:  # the cheapest first within a stage
        cost = [step_estimate(s, x).seconds for x in st]
        assert cost == sorted(cost) and None not in cost
    first = stages[0]
    assert first[:4] == [("ball/policy,ball/rollouts", f"{p}|1") for p in CONTROL_POLICIES]  # Table VI ball first
    assert ("peg_grid/policy,peg_grid/rollouts,peg_grid/heldout_rollouts", "tacit|1") in first
    assert ("peg_grid/policy,peg_grid/rollouts", "tacit|1") not in first
    # the trials per policy and training seed the plan rolls out, from the rollout configs the assets use
    trials: dict[tuple, int] = {}
    for st in stages:
        for sel, part in st:
            for task, policy, seed, split in rollout_cells(sel, part):
                key = (task, split, policy, seed)
                assert key not in trials, key
                trials[key] = expected_run(s, task, policy, seed, split).trials
    for task, n in PAPER_PRIMARY.items():
        assert {trials[(task, "primary", p, 1)] for p in SIM_POLICIES} == {n}
    for task, n in PAPER_HELDOUT.items():
        assert {trials[(task, "heldout", p, 1)] for p in SIM_POLICIES} == {n}
    for task, n in PAPER_CONTROL.items():
        assert {trials[(task, "primary", p, k)] for p in CONTROL_POLICIES for k in (1, 2, 3)} == {n}
    assert len(trials) == len(study_cells())


def test_parts_select_a_subset(tmp_path):
    s = paper_settings(tmp_path)
    plan = study_plan(s, ["table6-seed1"], resume=False)
    (stage,) = rollout_steps(plan)
    assert len(stage) == 8 and {p.split("|")[1] for _, p in stage} == {"1"}
    assert ("peg_grid/policy,peg_grid/rollouts", "tacit|1") in stage  # without Table V's held-out rollouts
    assert plan.stages[0] == [("ball/raw_demonstrations", None), ("peg_grid/raw_demonstrations", None)]
    assert plan.stages[-1] == [("ball/report", None), ("peg_grid/report", None)]
    sim = study_plan(s, "sim", resume=False)
    assert sum(map(len, rollout_steps(sim))) == 12 and sim.stages[-1] == [("benchmark/report", None)]
    assert study_plan(s, "reports", resume=False).stages == [[("ball/report", None), ("peg_grid/report", None),
                                                            ("benchmark/report", None)]]
    assert parse_parts(["table4,table6-seed3"]) == ("table4", "table6-seed3") and parse_parts([""]) == parse_parts(None)
    with pytest.raises(ValueError, match=r"^study part 'table7': expected one of table4, "):
        parse_parts(["table7"])


def test_tasks_keep_one_tasks_cells_of_every_table(tmp_path):
    s = paper_settings(tmp_path)
    plan = study_plan(s, "all", resume=False, tasks=["peg_grid"])
    steps = [st for stage in rollout_steps(plan) for st in stage]
    assert {sel.split("/")[0] for sel, _ in steps} == {"peg_grid"}
    cells = {c for sel, part in steps for c in rollout_cells(sel, part)}
    want = {c.key for c in study_cells() if c.task == "peg_grid"}  # Table IV, V and VI cells of peg_grid
    assert cells == want and len(want) == 3 * 2 + 3 * 4 - 2  # A1/A2/TACIT x 2 splits + 4 columns x 3 seeds - shared
    assert plan.stages[0] == [("peg_grid/raw_demonstrations", None)]  # no other task's data
    assert plan.stages[-1] == [("peg_grid/report", None), ("benchmark/report", None)]
    ball = study_plan(s, "table6-seed1,reports", resume=False, tasks="ball")
    assert ball.stages[-1] == [("ball/report", None)]  # ball is no benchmark task: no benchmark report
    assert parse_tasks(["fruit, ball", "fruit"]) == ("fruit", "ball") and parse_tasks([""]) is None
    with pytest.raises(ValueError, match=r"^study task 'peg': expected one of fruit, "):
        parse_tasks("peg")  # peg is make run's task, in no table of the study


def test_run_all_tasks_is_for_the_study_plan_alone(capsys):
    with pytest.raises(SystemExit):
        run_all.main(["--tasks", "peg_grid", "--list"])
    assert "--only and --tasks select parts of --plan study" in capsys.readouterr().err


def test_the_study_trains_its_profiles_budget_unless_one_is_set(tmp_path):
    from assets.stored_runs import expected_run
    from assets.study import study_settings
    from policies.config import STUDY_BUDGET_STEPS

    s = study_settings(paper_settings(tmp_path, action_frame="relative"))  # the recipe whose curve chose 8,000
    assert s.train_max_steps == STUDY_BUDGET_STEPS[("cpu", "relative")] == 8000
    # the cells it expects are those of that budget, on a cosine that spans it
    run = expected_run(s, "ball", "tacit", 1, "primary")
    assert (run.settings["budget_steps"], run.settings["schedule_steps"]) == (8000, 8000)
    assert study_settings(paper_settings(tmp_path, train_max_steps=3000)).train_max_steps == 3000
    assert study_settings(paper_settings(tmp_path, profile="paper")).train_max_steps == 0  # no entry: its own
    # the step option: the study's where auto, one set stays (and names its own run profile)
    assert s.train_step_option == "baseline" and s.run_profile == "cpu-8000steps-relative"
    bf16 = study_settings(paper_settings(tmp_path, train_step_option="bf16", action_frame="relative"))
    assert bf16.train_step_option == "bf16" and bf16.run_profile == "cpu-8000steps-relative-bf16"


def test_estimate_counts_training_and_every_trial_at_its_horizon(tmp_path):
    s = paper_settings(tmp_path)
    est = step_estimate(s, ("ball/policy,ball/rollouts", "tacit|1"))
    expected = 2000 * MEASURED["train_step_s_tacit"].value + 30 * 600 * MEASURED["ball_control_step_s"].value
    assert est.seconds == pytest.approx(expected) and "30 trials x 600 steps" in est.basis
    trained = step_estimate(s, ("ball/policy,ball/rollouts", "tacit|1"), trained=True)
    assert trained.seconds == pytest.approx(30 * 600 * MEASURED["ball_control_step_s"].value)
    two = step_estimate(s, ("handover/policy,handover/rollouts", "a1_dp3|1"))
    expected_two = 2000 * MEASURED["train_step_s_a1"].value * 1.73 + 90 * 900 * 0.0442
    assert two.seconds == pytest.approx(expected_two) and "two arms" in two.basis
    assert wall_seconds([[100.0, 100.0, 100.0], [50.0]], parallel=2) == pytest.approx(150 + 50)


# --------------------------------------------------------------------------- resume


def test_a_stored_summary_skips_its_cell_and_only_that(tmp_path):
    s = paper_settings(tmp_path)
    done = store(s, "ball", "tacit", 1, "primary")
    store(s, "peg_grid", "tacit", 1, "primary")  # shared by Tables IV and VI: its held-out cell remains
    store(s, "ball", "a2_vt_fusion", 1, "primary", budget_steps=4)  # other settings: not this design's result
    store(s, "ball", "tacit_contact", 1, "primary", n=10)  # fewer trials than the design gives
    plan = study_plan(s)
    skipped = {(x.task, x.policy, x.seed): reasons for x, reasons in plan.skipped}
    assert list(skipped) == [("ball", "tacit", 1)]
    assert skipped[("ball", "tacit", 1)] == [f"ball tacit seed 1 primary: stored, 30 trials, in {done}"]
    steps = [st for stage in plan.stages for st in stage]
    assert ("ball/policy,ball/rollouts", "tacit|1") not in steps
    assert ("peg_grid/policy,peg_grid/heldout_rollouts", "tacit|1") in steps
    assert ("peg_grid/policy,peg_grid/rollouts,peg_grid/heldout_rollouts", "tacit|1") not in steps
    assert ("ball/policy,ball/rollouts", "a2_vt_fusion|1") in steps
    other = plan.status[("ball", "a2_vt_fusion", 1, "primary")]
    assert (other.done, other.kind) == (False, "other")
    assert "the store has a2_vt_fusion__seed1__primary__" in other.reason
    short = plan.status[("ball", "tacit_contact", 1, "primary")]
    assert (short.done, short.kind) == (False, "short") and "has 10 of the design's 30 trials" in short.reason
    assert plan.status[("ball", "a2_5_attention_unsupervised", 1, "primary")].kind == "missing"
    assert ("ball/policy,ball/rollouts", "tacit_contact|1") in steps
    # a changed design (one evaluation seed) is a new digest: nothing of the full design counts for it
    one = paper_settings(tmp_path, eval_sessions=1)
    assert not store_status(one, expected_run(one, "ball", "tacit", 1, "primary")).done
    assert [x for x, _ in study_plan(s, resume=False).skipped] == []


@pytest.fixture(scope="module")
def tiny_ball(tmp_path_factory):
    """A ball group end to end on tiny data: TACIT seed 1 trained 4 steps, one primary and one held-out trial."""
    base = tmp_path_factory.mktemp("study_ball")
    settings = tiny_settings(base)
    d = group_defs("ball", settings, ("policy", "rollouts", "heldout_rollouts"))
    with dg.instance_for_test() as instance:
        run_job(d, "raw", instance)
        backfill_episodes(d, instance, registered_episodes(instance, "ball"))
        run_job(d, "aggregates", instance)
        run_job(d, "policy", instance, partition_key="tacit|1")
    return settings


@pytest.mark.slow
def test_the_derived_entry_is_what_the_rollout_asset_stores(tiny_ball):
    settings = tiny_ball
    stored = {e.record["key"]["split"]: e for e in ts.read_store(settings.reports_dir, ["ball"])}
    assert set(stored) == {"primary", "heldout"}
    for split, e in stored.items():
        run = expected_run(settings, "ball", "tacit", 1, split)
        assert run.design == e.record["design"]
        assert run.settings == e.record["settings"]
        assert run.digest == e.record["digest"] and run.trials == e.record["trials"] == 1
        assert store_status(settings, run).done
    plan = study_plan(settings, "table6-seed1")
    assert [(x.task, x.policy, x.seed) for x, _ in plan.skipped] == [("ball", "tacit", 1)]
    steps = [st for stage in plan.stages for st in stage]
    assert ("ball/policy,ball/rollouts", "tacit|1") not in steps and ("ball/policy,ball/rollouts", "a2_vt_fusion|1") \
        in steps


# --------------------------------------------------------------------------- --commit-results


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True, text=True).stdout


def make_repo(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    git(path, "init", "-q")
    for k, v in (("user.name", "Study Test"), ("user.email", "study@example.invalid"), ("commit.gpgsign", "false")):
        git(path, "config", k, v)
    (path / "README.md").write_text("repo\n")
    git(path, "add", "README.md")
    git(path, "commit", "-q", "-m", "initial")
    return path


def committed_files(repo: Path, rev: str = "HEAD") -> list[str]:
    return git(repo, "show", "--name-only", "--format=", rev).split()


def test_commit_results_commits_the_store_entry_alone(tmp_path):
    repo = make_repo(tmp_path / "repo")
    s = paper_settings(repo)
    entry = store(s, "ball", "tacit", 1, "primary")
    other = store(s, "ball", "a2_vt_fusion", 1, "primary")
    (repo / "README.md").write_text("changed, not staged\n")
    (repo / "notes.txt").write_text("untracked\n")
    c = ResultCommitter.open(repo, s.reports_dir)
    sha = c.commit(entry, commit_message("ball", "tacit", 1, "primary", 30))
    assert sha == git(repo, "rev-parse", "HEAD").strip()
    assert git(repo, "log", "-1", "--format=%s").strip() == "ball tacit seed 1 primary: 30 trials, summary stored"
    rel = entry.relative_to(repo).as_posix()
    assert sorted(committed_files(repo)) == [f"{rel}/run.json", f"{rel}/trials.csv"]
    status = git(repo, "status", "--porcelain", "--untracked-files=all")
    assert " M README.md" in status and "?? notes.txt" in status
    assert f"?? {other.relative_to(repo).as_posix()}/run.json" in status  # another entry: not this step's
    assert c.commit(entry, "again") is None  # nothing new: no empty commit
    with pytest.raises(CommitRefused, match="expected a store entry"):
        c.commit(repo / "reports" / "ball", "not an entry")


def test_commit_results_refuses_other_staged_changes(tmp_path):
    repo = make_repo(tmp_path / "repo")
    s = paper_settings(repo)
    entry = store(s, "ball", "tacit", 1, "primary")
    c = ResultCommitter.open(repo, s.reports_dir)
    (repo / "README.md").write_text("staged\n")
    git(repo, "add", "README.md")
    head = git(repo, "rev-parse", "HEAD")
    for attempt in (lambda: ResultCommitter.open(repo, s.reports_dir), lambda: c.commit(entry, "msg")):
        with pytest.raises(CommitRefused) as exc:
            attempt()
        assert "\n" not in str(exc.value) and "1 other staged change(s) (first: README.md)" in str(exc.value)
    assert git(repo, "rev-parse", "HEAD") == head
    with pytest.raises(CommitRefused, match="lies outside the checkout"):
        ResultCommitter.open(repo, tmp_path / "elsewhere")
    with pytest.raises(CommitRefused, match="is not a git checkout"):
        ResultCommitter.open(tmp_path, "reports")


FAKE_STEP = """
import json, sys
import pandas as pd
from tacit_pipeline.evaluation import trial_store as ts
for e in json.load(open(sys.argv[1])).get(sys.argv[2] + "@" + sys.argv[3], []):
    n = e.pop("trials")
    ts.write_summary("reports", pd.DataFrame({"trial": range(n), "success": [False] * n}), provenance=None, **e)
"""


@pytest.mark.slow
def test_run_all_study_skips_what_is_stored_and_commits_what_finishes(tmp_path, monkeypatch, capsys):
    """`run_all --plan study --only table6-seed1 --commit-results` with each Dagster step replaced by a
    stand-in that stores the summary the rollout asset would: the seven stored cells are skipped, the one
    left runs and is committed alone."""
    repo = make_repo(tmp_path / "repo")
    monkeypatch.chdir(repo)
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "dagster_home"))
    monkeypatch.delenv("TACIT_STUDY_PARTS", raising=False)
    # what run_all reads: the store "reports" under the checkout (the current directory), the study's budget
    s = study_settings(TacitSettings())
    cells = [c for c in study_cells() if "table6-seed1" in c.parts]
    left = ("ball", "tacit", 1, "primary")
    for c in cells:
        if c.key != left:
            store(s, *c.key)
    run = expected_run(s, *left)
    steps = {"ball/policy,ball/rollouts@tacit|1": [dict(task="ball", policy="tacit", seed=1, split="primary",
                                                        design=run.design, settings=run.settings, trials=run.trials)]}
    (tmp_path / "steps.json").write_text(json.dumps(steps))
    ran = []

    def fake(selection, partition, resolve=True):
        ran.append((selection, partition))
        return [sys.executable, "-c", FAKE_STEP, str(tmp_path / "steps.json"), selection, str(partition)]

    monkeypatch.setattr(run_all, "command", fake)
    monkeypatch.setattr(run_all, "prepare_instance", lambda: None)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(sys.path))
    (repo / "README.md").write_text("changed, not staged\n")
    assert run_all.main(["--plan", "study", "--only", "table6-seed1", "--commit-results", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert sum(line.startswith("skip ") for line in out.splitlines()) == 7
    assert "skip ball/policy,ball/rollouts --partition a2_vt_fusion|1: ball a2_vt_fusion seed 1 primary: stored, " \
           "30 trials, in reports/ball/trials/a2_vt_fusion__seed1__primary__" in out
    assert [p for _, p in ran if p and p != ALL_EPISODES] == ["tacit|1"]
    assert ("peg_grid/raw_demonstrations", None) not in ran and ("peg_grid/report", None) in ran
    assert git(repo, "log", "-1", "--format=%s").strip() == "ball tacit seed 1 primary: 30 trials, summary stored"
    assert git(repo, "rev-list", "--count", "HEAD").strip() == "2"
    assert all(f.startswith(f"reports/ball/trials/{run.name}/") for f in committed_files(repo))
    assert " M README.md" in git(repo, "status", "--porcelain")
    # with another change staged the option refuses before any step runs
    git(repo, "add", "README.md")
    ran.clear()
    with pytest.raises(SystemExit) as exc:
        run_all.main(["--plan", "study", "--only", "reports", "--commit-results"])
    assert "other staged change(s)" in str(exc.value) and "\n" not in str(exc.value) and ran == []
