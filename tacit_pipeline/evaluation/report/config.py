"""What the report shows and what it calls things: ``ReportConfig`` (tasks, seeds, policies, measures, the
smoke-test threshold, the metric definitions), the display labels of policies, tasks and measures, ``MISSING``
(the mark of a policy, seed or task not run), and the label functions every table uses."""
from __future__ import annotations

from dataclasses import dataclass, field

from tacit_pipeline.common.tasks import EVAL_SEEDS, task_label, task_names, task_scene
from tacit_pipeline.evaluation.blind_replay import BLIND, BlindReplayConfig
from tacit_pipeline.evaluation.metrics import EvalConfig

MISSING = "—"
POLICY_LABELS = {
    "a1_dp3": "A1 DP3",
    "a2_vt_fusion": "A2 3D VT fusion",
    "a2_5_attention_unsupervised": "A2.5",
    "tacit_contact": "TACIT-contact",
    "tacit": "TACIT",
    "tacit_oracle": "TACIT oracle (true object position)",
    BLIND.policy: BLIND.label,  # the object-blind reference (evaluation.blind_replay), not trained
}
MEASURE_LABELS = {("ball", "success"): "placed", ("peg", "success"): "inserted",  # (scene family, measure) or measure
                  "reach": "reached", "moved": "moved", "success": "success",
                  # stage metrics of the simulation benchmark (Table V): per-trial ``stage_*`` flags of the log
                  ("fruit", "stage_orange_lifted"): "orange lifted", ("fruit", "stage_lime_lifted"): "lime lifted",
                  ("cube", "stage_cube1_lift_or_stack"): "lift 1 or stack", ("cube", "stage_cube1_stack"): "stack 1",
                  ("cube", "stage_cube2_lift_or_stack"): "lift 2 or stack",
                  # ball and peg stages (sim.stages.BALL_STAGES, PEG_STAGES), handover's and peg_grid's
                  ("peg_grid", "success"): "inserted",  # the paper's simulated peg (Table VI's "Peg inserted")
                  "stage_touched": "touched", "stage_grasped": "grasped", "stage_lifted": "lifted",
                  "stage_over_basket": "over the basket", "stage_released_inside": "released inside",
                  "stage_placed": "placed", "stage_moved": "moved", "stage_above_hole": "above the hole",
                  "stage_inserted": "inserted", "stage_peg_moved": "peg moved", "stage_jug_lifted": "jug lifted",
                  "stage_transferred": "transferred", "stage_in_basket": "in basket"}
# Table V's held-out stage metrics per scene family (the summary's "moved" is peg_grid's displacement)
SIM_STAGE_MEASURES = {"fruit": ("stage_orange_lifted", "stage_lime_lifted"),
                      "cube": ("stage_cube1_lift_or_stack", "stage_cube1_stack", "stage_cube2_lift_or_stack"),
                      "peg_grid": ("moved",)}


@dataclass(frozen=True)
class ReportConfig:
    """What the report shows (paper §IV-C/§V; our defaults where the paper is silent)."""

    # the robot-like tasks of the registry (common.tasks): shown even when absent (as "—"); others appended
    tasks: tuple[str, ...] = field(default_factory=lambda: task_names(benchmark=False))
    primary_seed: int = 1  # the primary tables retain training seed 1 (paper §IV-C)
    seeds: tuple[int, ...] = (1, 2, 3)  # Table VI order
    main_policies: tuple[str, ...] = ("a1_dp3", "a2_vt_fusion", "tacit")
    control_policies: tuple[str, ...] = ("a2_vt_fusion", "a2_5_attention_unsupervised", "tacit_contact", "tacit")
    reference_policy: str = "tacit"  # held-out per-case comparison
    # Table VI's rows per task: the paper's "Peg moved / Peg inserted" (its simulated peg is our peg_grid,
    # 81 trials per seed; our robot-like peg shows the same measures) and "Ball reached / Ball placed"
    control_measures: tuple[tuple[str, tuple[str, ...]], ...] = (("peg", ("moved", "success")),
                                                                 ("peg_grid", ("moved", "success")),
                                                                 ("ball", ("reach", "success")))
    default_measures: tuple[str, ...] = ("reach", "success")
    # Table VI's tasks (its rows, and those of Table VI by seed), in this order; None: the report's tasks, as every
    # other table (``tasks`` then any present). The study's report (``benchmark/report``) names the study's
    # (``assets.study.CONTROL_TASKS``: ball and peg_grid) so that its one Table VI is the paper's
    control_tasks: tuple[str, ...] | None = None
    # tasks whose trials the report was given for Table VI alone: every other table, figure and note leaves them
    # out (the benchmark report reads ball's store for its Table VI; its Table II and the rest stay the benchmark's)
    control_only_tasks: tuple[str, ...] = ()
    # the action-frame table (report.frames, one per task): the frames side by side, the paper's first (the values
    # of policies.config.ACTION_FRAMES, PolicyConfig.action_frame), and per task its measures: reached, then
    # lifted (ball) or moved (peg, peg_grid), then placed / inserted (the trial's success)
    frames: tuple[str, ...] = ("absolute", "relative")
    frame_measures: tuple[tuple[str, tuple[str, ...]], ...] = (("ball", ("reach", "stage_lifted", "success")),
                                                               ("peg", ("reach", "moved", "success")),
                                                               ("peg_grid", ("reach", "moved", "success")))
    heldout_measures: tuple[str, ...] = ("reach", "moved", "success")
    # the simulation benchmark (§IV "Simulation", Tables IV and V): its tasks in the paper's row order, the
    # evaluation seeds whose success rates Table IV averages, and the held-out stage metrics of Table V
    sim_tasks: tuple[str, ...] = field(default_factory=lambda: task_names(benchmark=True))
    eval_seeds: tuple[int, ...] = EVAL_SEEDS
    sim_stage_measures: tuple[tuple[str, tuple[str, ...]], ...] = field(default_factory=lambda: tuple(
        (t, SIM_STAGE_MEASURES[task_scene(t)]) for t in task_names(benchmark=True)
        if task_scene(t) in SIM_STAGE_MEASURES))
    primary_split: str = "primary"
    heldout_split: str = "heldout"
    rings_m: tuple[float, ...] = (0.150, 0.300)  # offset-figure reference rings (paper Fig. 4b)
    dpi: int = 120
    # below this success rate for every policy of a task, the report calls its tables a smoke test (ours:
    # between the paper's baselines, 10-43 %, and TACIT, 67-73 %): policies that have not learned the task
    learned_success_rate: float = 0.5
    eval: EvalConfig = field(default_factory=EvalConfig)  # metric definitions
    # the object-blind reference: its store key (policy, seed) and label; a row / column beside the main policies of
    # Tables II, III, IV, V, the held-out, stage and approach tables, and the per-metric notes (report.blind)
    blind: BlindReplayConfig = field(default_factory=BlindReplayConfig)


def _label(policy: str) -> str:
    return POLICY_LABELS.get(policy, policy)


def _task_name(task: str) -> str:
    return task_label(task)


def _measure_label(task: str, measure: str) -> str:
    return f"{_task_name(task)} {MEASURE_LABELS.get((task_scene(task), measure), MEASURE_LABELS.get(measure, measure))}"
