"""The task registry (common/tasks.py): every fact about a task in one entry, read everywhere.

The built-in entries hold the paper's design (Paper §IV-A, §IV-B, §IV "Simulation", §IV-D); a toy task
registered in one place (a copy of ball's spec, and a benchmark copy of peg_grid's at a rate of its own) is
then in the Dagster definitions, `dagster asset list`, the plans, the rollout design, the report's tables,
the validator's rates and the simulator, with nothing else edited.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dagster as dg
import mujoco
import numpy as np
import pandas as pd
import pytest

from assets.definitions import build_definitions
from assets.evaluation import rollout_config
from assets.plan import stages
from assets.resources import TacitSettings
from policies.closed_loop import primary_placements
from tacit_pipeline.common import tasks as reg
from tacit_pipeline.episodes.validate import ValidationConfig
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.metrics import EvalConfig
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.paper_tables import table_heldout, table_reach_success, table_sim_success
from tacit_pipeline.evaluation.report.render import render_report
from tacit_pipeline.evaluation.report.stage_tables import table_stages
from tacit_pipeline.evaluation.report.views import _summary
from tacit_pipeline.labels.contact import EventConfig, task_event_config
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.tasks import HELDOUT, OBJECT_NAMES, PLACEMENTS, SINGLE_TASKS, TASKS, build_model, check_task
from tests.test_report import block

ROOT = Path(__file__).resolve().parents[1]
DAGSTER = Path(sys.executable).parent / "dagster"
TOY = dataclasses.replace(reg.task_spec("ball"), name="toy_ball", label="Toy ball")
TOY_BENCH = dataclasses.replace(reg.task_spec("peg_grid"), name="toy_grid", label="Toy grid",
                                benchmark_label="Toy peg insertion", rate=reg.TaskRate(control_hz=25.0, substeps=20))


@pytest.fixture
def toys():
    """The two toy tasks registered for one test (and removed after it)."""
    reg.register_task(TOY)
    reg.register_task(TOY_BENCH)
    try:
        yield TOY, TOY_BENCH
    finally:
        reg.unregister_task(TOY.name)
        reg.unregister_task(TOY_BENCH.name)


def test_the_builtin_entries_hold_the_papers_design():
    assert reg.task_names() == ("ball", "peg", "fruit", "peg_grid", "cube", "handover")
    assert reg.task_names(benchmark=True) == ("fruit", "peg_grid", "cube", "handover")  # Table IV's row order
    assert reg.task_names(benchmark=False) == ("ball", "peg")
    s = TacitSettings(n_demos=None, eval_trials_per_placement=None)
    # two demonstrations per placement, the paper's sweeps (2 on ball / peg, 3 on the benchmark)
    assert {t: s.demos(t) for t in reg.task_names()} == {"ball": 10, "peg": 10, "fruit": 50, "peg_grid": 18,
                                                          "cube": 50, "handover": 20}
    assert {t: s.eval_trials(t) for t in reg.task_names()} == {"ball": 2, "peg": 2, "fruit": 3, "peg_grid": 3,
                                                                "cube": 3, "handover": 3}
    sim = SimConfig()
    assert {t: sim.for_task(t).fps for t in reg.task_names()} == {"ball": 20.0, "peg": 20.0, "fruit": 30.0,
                                                                   "peg_grid": 30.0, "cube": 30.0, "handover": 30.0}
    assert sim.for_task("ball") is sim and sim.for_task("handover").camera == sim.handover_camera
    assert {t: task_event_config(t).theta_on for t in reg.task_names()} == {"ball": 5, "peg": 5, "fruit": 20,
                                                                             "peg_grid": 20, "cube": 20, "handover": 20}
    assert ValidationConfig().expected_fps == (20.0, 30.0)
    assert [reg.task_spec(t).arms for t in reg.task_names()] == [1, 1, 1, 1, 1, 2]
    assert all(reg.task_spec(t).eval_seeds == (0, 1, 42) for t in reg.task_names())
    assert [reg.benchmark_label(t) for t in reg.task_names(benchmark=True)] == [
        "Fruit placement", "Peg insertion", "Cube stack", "Bimanual handover"]
    assert [reg.task_label(t) for t in reg.task_names()] == ["Ball", "Peg", "Fruit", "Peg grid", "Cube", "Handover"]


@pytest.mark.parametrize("task", reg.task_names())
def test_each_spec_agrees_with_its_scene_family(task):
    """The counts and object names a spec declares are what its family builds: the placements and held-out
    cases, and a free body per object in the scene."""
    spec = reg.task_spec(task)
    assert (len(PLACEMENTS[task]), len(HELDOUT[task])) == (spec.placements, spec.heldout)
    model = build_model(task, SimConfig().for_task(task))
    bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)}
    assert set(spec.objects) <= bodies and OBJECT_NAMES[task] == list(spec.objects)


def test_registration_errors_are_one_line():
    with pytest.raises(ValueError, match="task 'ball': field name: expected a new task"):
        reg.register_task(reg.task_spec("ball"))
    with pytest.raises(ValueError, match=r"task 'towel': field task: expected one of \('ball', 'peg'"):
        reg.task_spec("towel")
    with pytest.raises(ValueError, match="task 'Toy-1': field name"):
        dataclasses.replace(TOY, name="Toy-1")
    with pytest.raises(ValueError, match="task 'toy_ball': field arms: expected >= 1, got 0"):
        dataclasses.replace(TOY, arms=0)
    with pytest.raises(ValueError, match="task 'toy_ball': field camera"):
        dataclasses.replace(TOY, camera="top")
    with pytest.raises(ValueError, match="sim: field task: expected one of"):
        check_task("towel")
    wrong = reg.register_task(dataclasses.replace(TOY, name="toy_wrong", placements=7))
    try:  # the family makes 5 regions, the spec says 7: refused where the placements are read
        with pytest.raises(ValueError, match="task 'toy_wrong': field placements: expected 5 .*got 7"):
            PLACEMENTS[wrong.name]
    finally:
        reg.unregister_task(wrong.name)
    assert "toy_wrong" not in TASKS


def test_a_registered_task_is_a_group_of_the_definitions(toys):
    defs = build_definitions()
    graph = defs.resolve_asset_graph()
    keys = {"/".join(k.path) for k in graph.get_all_asset_keys()}
    per_task = {k.split("/", 1)[1] for k in keys if k.startswith("ball/")}
    assert len(per_task) == 14  # with the object-blind reference's two rollout assets
    for task in ("toy_ball", "toy_grid"):
        assert {f"{task}/{a}" for a in per_task} <= keys
        assert f"{task}_new_recorded_episodes" in {s.name for s in defs.sensors}
    bench = {"/".join(k.path) for k in graph.get(dg.AssetKey(["benchmark", "report"])).parent_keys}
    assert "toy_grid/heldout_rollouts" in bench and not any(k.startswith("toy_ball/") for k in bench)
    checks = {f"{c.asset_key.to_user_string()}:{c.name}" for c in graph.asset_check_keys}
    assert {c.replace("ball/", "toy_ball/", 1) for c in checks if c.startswith("ball/")} <= checks
    # the plans: make run's robot-like tasks, make sim's benchmark
    default, sim = stages("default"), stages("sim")
    assert ("toy_ball/raw_demonstrations", None) in default[0] and ("toy_ball/report", None) in default[-1]
    assert ("toy_grid/policy,toy_grid/rollouts,toy_grid/heldout_rollouts", "tacit|1") in sim[3]
    # and without the toys: the groups are gone again (the registry, not the first import, decides)
    reg.unregister_task("toy_ball")
    try:
        assert not any(k.path[0] == "toy_ball" for k in build_definitions().resolve_asset_graph().get_all_asset_keys())
    finally:
        reg.register_task(TOY)


def test_a_registered_task_is_in_the_rollout_design_and_the_simulator(toys):
    settings = TacitSettings(eval_trials_per_placement=None, eval_sessions=3, eval_horizon_s=30.0)
    design = ts.design_record(rollout_config(settings, "toy_grid"))
    assert design["placements"] == list(range(9)) and design["trials_per_placement"] == 3
    assert design["session_seeds"] == [0, 1, 42]
    assert primary_placements("toy_ball") == (0, 1, 2, 3, 4) and "toy_ball" in SINGLE_TASKS
    # its rate and θ_on: the validator accepts 25 Hz recordings only while the task is registered
    assert SimConfig().for_task("toy_grid").fps == 25.0 and task_event_config("toy_grid").theta_on == 20
    assert task_event_config("toy_ball") == EventConfig()
    assert ValidationConfig().expected_fps == (20.0, 25.0, 30.0)
    # the toy ball is ball's scene, placements and physics: the same reset gives the same frame
    small = SimConfig(camera=CameraConfig(width=32, height=24))
    frames = [SimEnv(t, small).reset(2, 5) for t in ("ball", "toy_ball")]
    for k in ("truth/objects", "camera/depth", "robot/state", "tactile/depth"):
        assert np.array_equal(frames[0][k], frames[1][k]), k


def test_a_registered_task_is_in_the_report_tables(toys, tmp_path):
    log = pd.DataFrame(block("toy_ball", "tacit", 1, 10, 9, 4) + block("toy_grid", "tacit", 1, 10, 10, 3)
                       + block("toy_grid", "a1_dp3", 1, 4, 4, 1, n_moved=2, split="heldout", placements=range(4)))
    cfg = ReportConfig(eval=EvalConfig(n_resamples=50))  # built after registration: the registry's tasks
    assert "toy_ball" in cfg.tasks and "toy_grid" in cfg.sim_tasks and dict(cfg.sim_stage_measures)["toy_grid"]
    s = _summary(log, cfg)
    t2 = table_reach_success(s, cfg)
    assert t2.loc["TACIT", "Toy ball reach"] == "9/10" and t2.loc["TACIT", "Toy ball success"] == "4/10"
    assert t2.loc["TACIT", "Ball reach"] == "—"
    t4 = table_sim_success(s, cfg)
    assert list(t4.index)[-1] == "Toy peg insertion" and t4.loc["Toy peg insertion", "TACIT"].endswith("(3/10)")
    t5 = table_heldout(s, cfg, tasks=("toy_grid",), measures=cfg.sim_stage_measures)
    assert t5.loc["Toy grid moved", "A1 DP3"] == "2/4"
    stage_rows = list(table_stages(s, "toy_ball", cfg).index)  # ball's stages, ball's "placed"
    assert stage_rows[0] == "reached" and "placed" in stage_rows and "over the basket" in stage_rows
    md = render_report(log, None, tmp_path, cfg)["markdown"]
    assert "Toy peg insertion" in md and "Toy ball reach" in md


@pytest.mark.slow
def test_a_registered_task_is_in_dagster_asset_list(tmp_path):
    """The CLI itself lists the group of a task registered in a code location file."""
    location = tmp_path / "toy_location.py"
    location.write_text(textwrap.dedent("""\
        import dataclasses
        from tacit_pipeline.common.tasks import register_task, task_spec
        register_task(dataclasses.replace(task_spec("ball"), name="toy_ball", label="Toy ball"))
        from assets.definitions import build_definitions
        defs = build_definitions()
    """))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DAGSTER_HOME": str(tmp_path)}
    out = subprocess.run([str(DAGSTER), "asset", "list", "-f", str(location)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    listed = set(out.stdout.split())
    assert {"toy_ball/raw_demonstrations", "toy_ball/policy", "toy_ball/rollouts", "ball/report"} <= listed
