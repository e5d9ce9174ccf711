"""Closed-loop rollouts (§IV-D) and the report of the paper's tables and figures (§V)."""
import dataclasses
from pathlib import Path

import dagster as dg
import pandas as pd

from policies.checkpoint import CHECKPOINT_NAME
from policies.checkpoint_info import checkpoint_settings
from policies.closed_loop import (
    ClosedLoopConfig,
    checkpoint_protocol,
    evaluate_checkpoint,
    example_from_npz,
    example_to_npz,
    primary_placements,
)
from policies.diagnostics import demo_start_diagnostic
from tacit_pipeline.common.provenance import capture_provenance
from tacit_pipeline.common.tasks import EVAL_SEEDS, task_names, task_spec
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.demo_start import DemoStartConfig, plot_demo_start
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.frames import FrameInputs
from tacit_pipeline.evaluation.report.render import render_report
from tacit_pipeline.evaluation.rollout import RolloutConfig, write_parquet_atomic
from tacit_pipeline.evaluation.slopes import tracking_slopes
from tacit_pipeline.labels.coverage import label_coverage
from tacit_pipeline.labels.training_set import read_labels_store

from .compute import GPU_POOL, GPU_STEP_TAGS
from .curves import read_curves
from .labels import coverage_config, labels_path, observation_config
from .plots import png_markdown
from .raw import read_raw_manifest, sim_config
from .resources import TacitSettings
from .training import POLICY_PARTITIONS, checkpoint_dir, partition_policy_seed, train_config

SPLITS = {"rollouts": "primary", "heldout_rollouts": "heldout"}
# the object-blind reference's rollout assets (assets.blind), which every report reads beside them
BLIND_SPLITS = {"blind_rollouts": "primary", "blind_heldout_rollouts": "heldout"}


def rollout_path(settings: TacitSettings, task: str, split: str, policy: str, seed: int) -> Path:
    return settings.layout().rollout(task, settings.run_profile, split, policy, seed)


def rollout_config(settings: TacitSettings, task: str) -> RolloutConfig:
    """The trial design of ``task``: every primary placement of the task (5 regions; 25 joint configurations
    of fruit and cube), ``settings.eval_trials(task)`` sweeps per evaluation seed, the first ``eval_sessions``
    of the task's evaluation seeds (``TaskSpec.eval_seeds``: 0, 1, 42; the held-out split replaces the
    placements by the task's held-out cases)."""
    base = RolloutConfig(placements=primary_placements(task))
    return dataclasses.replace(base, horizon_s=settings.eval_horizon_s,
                               session_seeds=task_spec(task).eval_seeds[: settings.eval_sessions],
                               trials_per_placement=settings.eval_trials(task), lockstep=settings.eval_lockstep)


def closed_loop_config(settings: TacitSettings, task: str, split: str) -> ClosedLoopConfig:
    """The closed-loop config of one rollout asset of ``task`` (``split``: primary or heldout) before the
    checkpoint's own protocol is applied (``closed_loop.checkpoint_protocol``)."""
    return ClosedLoopConfig(split=split, workers=settings.eval_workers, rollout=rollout_config(settings, task),
                            sim=sim_config(settings), observation=observation_config(settings, task),
                            max_placements=settings.eval_max_placements)


def sim_record(settings: TacitSettings, task: str) -> dict:
    """The simulator settings that this code location sets (camera resolution, start-pose jitter), as a
    stored trial summary records them."""
    sim = sim_config(settings).for_task(task)
    return {"camera": [int(sim.camera.width), int(sim.camera.height)], "start_arm_jitter": float(sim.start_arm_jitter)}


def run_settings(settings: TacitSettings, task: str, checkpoint: str) -> dict:
    """The settings a stored trial summary records (and its digest separates): the checkpoint's profile,
    training budget, schedule horizon and training/observation identities, and ``sim_record``."""
    return {**checkpoint_settings(checkpoint), "sim": sim_record(settings, task)}


def demo_start_metadata(context, settings: TacitSettings, task: str, checkpoint: str) -> dict:
    """Diagnostic: the policy run closed loop from exactly the first
    ``settings.demo_start_episodes`` simulated demonstrations' initial states, palm trajectory
    against the demonstration's (a table, and the plot of the first)."""
    m = read_raw_manifest(settings, task)
    if settings.demo_start_episodes <= 0 or m.get("source") != "simulator":
        return {}
    rows, plot = [], None
    for path in m["episodes"][: settings.demo_start_episodes]:
        cfg = DemoStartConfig(horizon_s=settings.demo_start_horizon_s or None)
        res = demo_start_diagnostic(checkpoint, path, config=cfg)  # the simulator as the recording had it
        rows.append(res.summary())
        context.log.info(f"{task}: from the start of {res.episode_id}: max palm deviation "
                         f"{res.max_deviation_mm:.0f} mm, first above {res.threshold_mm:.0f} mm at "
                         f"{res.first_exceed_s} s, reach {res.reach}, success {res.success}")
        if plot is None:
            plot = png_markdown(plot_demo_start(res), f"closed loop from the start of {res.episode_id}")
    return {"from_demo_start": dg.MetadataValue.md(pd.DataFrame(rows).to_markdown(index=False)),
            "from_demo_start_plot": plot}


def rollout_asset(task: str, name: str) -> dg.AssetsDefinition:
    split, spec = SPLITS[name], task_spec(task)
    cases, seeds = spec.heldout if split == "heldout" else spec.placements, ", ".join(map(str, spec.eval_seeds))

    @dg.asset(key=[task, name], deps=[dg.AssetKey([task, "policy"])], group_name=task,
              partitions_def=POLICY_PARTITIONS, kinds={"parquet"}, pool=GPU_POOL, op_tags=GPU_STEP_TAGS,
              description=f"Closed-loop trials of one checkpoint in the simulator ({split} placements): every "
                          f"{split} placement of the task ({cases} cases) x settings.eval_trials(task) sweeps "
                          f"(default {spec.eval_trials}) x the evaluation seeds {seeds}, "
                          f"30 s at the task's {spec.rate.control_hz:g} Hz; every log has per-step stage_* columns "
                          "(docs/evaluation.md), a two-object task's logs add obj1_*.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        policy, seed = partition_policy_seed(context)
        ckpt = checkpoint_dir(settings, task, policy, seed) / CHECKPOINT_NAME
        if not ckpt.exists():
            raise FileNotFoundError(f"task {task}: checkpoint {ckpt} missing: materialise {task}/policy "
                                    f"[{policy}|{seed}] first")
        cfg = closed_loop_config(settings, task, split)
        design = ts.design_record(checkpoint_protocol(str(ckpt), task, cfg).rollout)  # as the closed loop runs it
        record_settings, run_id = run_settings(settings, task, str(ckpt)), ts.new_run_id()

        def on_trial(info: dict) -> None:
            context.log.info(f"{task}/{policy}/seed{seed} {split}: trial {info['done']}/{info['total']} of session "
                             f"{info['session']} (placement {info['placement']}): reach {info['reach']}, success "
                             f"{info['success']}, min tip {info['min_tip_distance_mm']:.0f} mm, "
                             f"{info['seconds']:.0f} s")

        logs, example = evaluate_checkpoint(
            str(ckpt), task, dict(task=task, policy=policy, seed=seed), cfg,
            progress=lambda d, n: context.log.info(f"{task}/{policy}/seed{seed} {split}: session {d}/{n} done"),
            on_trial=on_trial)
        out = rollout_path(settings, task, split, policy, seed)
        logs[ts.RUN_ID_COLUMN] = run_id  # ties the per-step log to its stored summary (report figures)
        write_parquet_atomic(logs, out)
        example_to_npz(example, out.with_suffix(".attention.npz"))
        summary = ev.summarise_trials(logs.drop(columns=[ts.RUN_ID_COLUMN]))
        # the attention table's kept frames, stored beside the summary so that a report elsewhere computes it
        attention = ev.attention_frame_errors(logs) if all(c in logs for c in ev.ATTENTION_COLUMNS) else None
        stored = ts.write_summary(settings.reports_dir, summary, task=task, policy=policy, seed=seed, split=split,
                                  design=design, settings=record_settings, run_id=run_id, attention=attention,
                                  provenance=capture_provenance(exclude=(settings.reports_dir, settings.root)))
        context.log.info(f"{task}/{policy}/seed{seed} {split}: per-trial summary stored in {stored}")
        slopes = tracking_slopes(summary) if split == "primary" else pd.DataFrame()
        md = {
            "trials": int(len(summary)), "reach": int(summary.reach.sum()), "success": int(summary.success.sum()),
            "moved": int(summary.moved.sum()),
            "median_min_tip_distance_mm": float(1000 * summary.min_tip_distance.median()),
            "phases": dg.MetadataValue.md(summary.phase.value_counts().to_frame().to_markdown()),
            "path": dg.MetadataValue.path(str(out)),
            "trial_summary": dg.MetadataValue.path(str(stored)),
        }
        if len(slopes):
            md["tracking_slopes"] = dg.MetadataValue.md(slopes.to_markdown(index=False))
        if split == "primary":
            md.update(demo_start_metadata(context, settings, task, str(ckpt)))
        return dg.MaterializeResult(metadata=md)

    return _asset


def read_rollout_logs(settings: TacitSettings, tasks) -> dict[str, pd.DataFrame]:
    """Every per-step rollout log (primary and held-out) of ``tasks`` on this machine, by file."""
    dirs = [settings.layout().rollouts_dir(t, settings.run_profile) for t in tasks]
    files = [f for d in dirs for f in sorted(d.glob("*/*.parquet"))]
    return {str(f): pd.read_parquet(f) for f in files}


@dataclasses.dataclass(frozen=True)
class ReportInputs:
    """What a report renders from (``report_inputs``)."""

    logs: pd.DataFrame | None  # the per-step rows of the chosen runs that exist here
    summaries: pd.DataFrame  # the chosen per-trial summaries, one per cell (trial_store.select_sources)
    sources: pd.DataFrame  # one row per summary found
    n_files: int  # local per-step logs read
    attention: ts.StoredAttention  # the attention frames the chosen summaries stored
    frames: FrameInputs  # the whole store and the study's preferences, for the action-frame tables


def report_inputs(settings: TacitSettings, tasks) -> ReportInputs:
    """What a report renders from: every stored per-trial summary of ``tasks`` (``reports_dir/<task>/trials``)
    plus this machine's per-step logs whose run has none, one per cell (``trial_store.select_sources``);
    the per-step rows of the chosen runs that exist here; the sources; the number of local logs; the
    attention frames the chosen summaries stored; and the action-frame tables' inputs (``frame_inputs``)."""
    local = read_rollout_logs(settings, tasks)
    stored = ts.read_store(settings.reports_dir, tasks)
    entries = stored + ts.unstored_logs(local, stored)
    cfg = train_config(settings, 0)
    summaries, sources = ts.select_sources(entries, budget=cfg.total_steps, step_option=settings.step_option(),
                                           action_frame=cfg.policy.action_frame)
    return ReportInputs(ts.selected_logs(local, summaries), summaries, sources, len(local),
                        ts.selected_attention(entries, summaries), frame_inputs(settings, stored))


def frame_inputs(settings: TacitSettings, entries: list) -> FrameInputs:
    """The action-frame tables' inputs (``report.frames``): every stored summary ``entries``, whatever the report's
    own frame, budget and step filters, and the study's preferences among a cell's summaries: per action frame
    the budget the study trains under that frame, and its training step (``study.study_settings`` of these settings
    with no budget nor step option set)."""
    from policies.step_options import AUTO

    from .study import study_settings

    budgets = {f: train_config(study_settings(settings.model_copy(update={
        "action_frame": f, "train_max_steps": 0, "train_step_option": AUTO})), 0).total_steps
        for f in ReportConfig().frames}
    step = study_settings(settings.model_copy(update={"train_max_steps": 0, "train_step_option": AUTO})).step_option()
    return FrameInputs(entries=list(entries), budgets=budgets, step_option=step)


def recipe_notice(settings: TacitSettings) -> str:
    """The line under a report's title that says which recipe its policies were trained with (the filters of
    ``report_inputs``): action frame, budget and schedule, training step."""
    cfg = train_config(settings, 0)
    frame = cfg.policy.action_frame
    frame_text = "absolute joint targets (the paper's, DP3's)" if frame == "absolute" else f"{frame} actions"
    return (f"Recipe of the policies shown: `{settings.profile}` profile, {frame_text}, {cfg.total_steps} training "
            f"steps of a {cfg.schedule_steps}-step {cfg.lr_schedule} schedule, the {settings.step_option()} training "
            "step. Stored summaries of other recipes are listed under Sources and not shown; the object-blind "
            "reference, trained on nothing, is shown beside every recipe.")


def report_metadata(res: dict, n_files: int, path: Path, sources: pd.DataFrame | None = None) -> dict:
    md = {"rollout_files": n_files, "report": dg.MetadataValue.md(res["markdown"]),
          "path": dg.MetadataValue.path(str(path))}
    if sources is not None:
        md["trial_summaries"] = int(sources["used"].sum()) if len(sources) else 0
        md["shadowed_summaries"] = int((~sources["used"]).sum()) if len(sources) else 0
    for f in res["files"]:
        if str(f).endswith(".png"):
            md[Path(f).stem] = png_markdown(Path(f).read_bytes(), Path(f).stem)
    return md


def report_tasks(task: str) -> tuple[str, ...]:
    """The tasks the report of ``task`` renders: every robot-like task (ball and peg: Table II has a column
    pair for each, Table III a row each) for a robot-like one, else the task alone (peg_grid's Table VI)."""
    robot_like = task_names(benchmark=False)
    return robot_like if task in robot_like else (task,)


def report_asset(task: str) -> dg.AssetsDefinition:
    tasks = report_tasks(task)

    @dg.asset(key=[task, "report"], group_name=task, kinds={"markdown"},
              deps=[dg.AssetKey([t, n]) for t in tasks for n in ("rollouts", "heldout_rollouts", "label_coverage",
                                                                   *BLIND_SPLITS)],
              description="The paper's Tables II, III, VI, the held-out table, label coverage and the figures, "
                          "with a stage table (counts, Wilson intervals, TACIT's Fisher p) and a failure table "
                          "(last stage reached, the paper's categories) per task, from every per-trial summary "
                          f"stored under reports_dir/<task>/trials of {', '.join(tasks)} (and this machine's rollout "
                          "logs that have none), with a Sources table; missing cells show as —.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        base = settings.layout().rollouts_dir(task, settings.run_profile)
        inputs = report_inputs(settings, tasks)
        logs, summaries, sources, n_files = inputs.logs, inputs.summaries, inputs.sources, inputs.n_files
        context.log.info(f"{task}: report over {int(sources['used'].sum()) if len(sources) else 0} per-trial "
                         f"summaries ({len(sources)} found) and {n_files} local rollout logs")
        coverage = {t: label_coverage(read_labels_store(labels_path(settings, t)), coverage_config(settings, t))
                    for t in tasks if labels_path(settings, t).exists()} or None
        example = None
        for pol in ("tacit", "tacit_contact", "a2_5_attention_unsupervised"):
            example = example_from_npz(base / "primary" / f"{pol}_seed1.attention.npz")
            if example is not None:
                break
        out_dir = Path(settings.reports_dir) / task
        res = render_report(logs, coverage, out_dir, attention_example=example, curves=read_curves(settings, task),
                            summaries=summaries, sources=sources, attention=inputs.attention,
                            action_frames=inputs.frames, notice=recipe_notice(settings))
        return dg.MaterializeResult(metadata=report_metadata(res, n_files, out_dir / "report.md", sources))

    return _asset


BENCHMARK_GROUP = "benchmark"


def benchmark_report_config(tasks: tuple[str, ...], control_tasks: tuple[str, ...]) -> ReportConfig:
    """The study's report config (paper Tables IV, V and VI): Table VI over ``control_tasks`` (the study's,
    ``assets.study.CONTROL_TASKS``: ball and peg_grid) in the paper's row order (``ReportConfig.control_measures``:
    peg before ball), and a control task that is not a benchmark task (ball) read for Table VI alone
    (``control_only_tasks``), so that Table II, the stage tables and the rest stay the benchmark tasks'."""
    order = [t for t, _ in ReportConfig().control_measures]
    ordered = sorted(control_tasks, key=lambda t: (order.index(t) if t in order else len(order),
                                                   control_tasks.index(t)))
    return ReportConfig(control_tasks=tuple(ordered), control_only_tasks=tuple(t for t in ordered if t not in tasks))


def benchmark_report_asset(tasks: tuple[str, ...], control_tasks: tuple[str, ...] = ()) -> dg.AssetsDefinition:
    """One report over every simulation-benchmark task: Table IV with a row per task and Table V with each
    task's stage metrics, from whichever rollouts exist ('—' for the rest), and the design each run used; and the
    study's Table VI over ``control_tasks`` (the primary rollouts of those that are not benchmark tasks, e.g.
    ball's, feed Table VI alone: ``benchmark_report_config``)."""
    rc = benchmark_report_config(tasks, control_tasks)
    read = tuple(dict.fromkeys(tasks + rc.control_only_tasks))

    @dg.asset(key=[BENCHMARK_GROUP, "report"], group_name=BENCHMARK_GROUP, kinds={"markdown"},
              deps=[dg.AssetKey([t, n]) for t in tasks for n in (*SPLITS, *BLIND_SPLITS)]
              + [dg.AssetKey([t, "rollouts"]) for t in rc.control_only_tasks]
              + [dg.AssetKey([t, "label_coverage"]) for t in tasks],
              description="The simulation benchmark (§IV 'Simulation'): Table IV (success per evaluation seed "
                          f"{', '.join(map(str, EVAL_SEEDS))}, mean ± SD and pooled counts) and Table V (held-out "
                          f"stage metrics, TACIT minus each baseline in pp) over {', '.join(tasks)}, Table VI over "
                          f"{', '.join(rc.control_tasks or ())}, from every "
                          "per-trial summary stored under "
                          "reports_dir/<task>/trials, with the rollout design and a Sources table; missing cells "
                          "show as —.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        inputs = report_inputs(settings, read)
        logs, summaries, sources, n_files = inputs.logs, inputs.summaries, inputs.sources, inputs.n_files
        context.log.info(f"benchmark: report over {int(sources['used'].sum()) if len(sources) else 0} per-trial "
                         f"summaries ({len(sources)} found) and {n_files} local rollout logs of {', '.join(read)}")
        coverage = {t: label_coverage(read_labels_store(labels_path(settings, t)), coverage_config(settings, t))
                    for t in tasks if labels_path(settings, t).exists()} or None
        out_dir = Path(settings.reports_dir) / BENCHMARK_GROUP
        res = render_report(logs, coverage, out_dir, config=rc, summaries=summaries, sources=sources,
                            attention=inputs.attention, action_frames=inputs.frames, notice=recipe_notice(settings))
        return dg.MaterializeResult(metadata=report_metadata(res, n_files, out_dir / "report.md", sources))

    return _asset

