"""Learning curves: one training run per policy, snapshots at each budget, each evaluated closed loop."""
import dataclasses
from pathlib import Path

import dagster as dg
import pandas as pd

from policies.closed_loop import ClosedLoopConfig
from policies.config import ALL_POLICY_NAMES
from policies.learning_curve import curve_rows, learning_curve, written_snapshots
from tacit_pipeline.common.figures import figure_png
from tacit_pipeline.common.tasks import task_spec
from tacit_pipeline.evaluation.blind_replay import BLIND
from tacit_pipeline.evaluation.report.learning_curves import plot_learning_curves, table_learning_curves
from tacit_pipeline.evaluation.rollout import RolloutConfig

from .compute import GPU_POOL, GPU_STEP_TAGS
from .labels import observation_config, training_set_path
from .plots import png_markdown
from .raw import sim_config
from .resources import TacitSettings
from .training import train_config

# every policy, and the object-blind reference (assets.blind: one row at steps 0, nothing trained)
CURVE_POLICIES = dg.StaticPartitionsDefinition(list(ALL_POLICY_NAMES) + [BLIND.policy])
CURVE_SEED = 1  # the primary training seed (paper §IV-C)
# the table of a partial curve (``TacitSettings.curve_partial``): the snapshots written so far; reports read only
# ``learning_curve.csv``, the finished run's
PARTIAL_CURVE = "learning_curve_partial.csv"


def curve_profile(settings: TacitSettings) -> str:
    """The directory name of the curves: the profile, tagged with the action frame where it is not the profile's
    and with the training-step option where it is not the baseline (a side-by-side curve of another recipe keeps
    its own runs beside the default's)."""
    return settings.profile + settings.action_frame_suffix() + settings.step_option_suffix()


def curve_dir(settings: TacitSettings, task: str, policy: str) -> Path:
    return settings.layout().curve_dir(task, curve_profile(settings), policy)


def curve_rollout_config(settings: TacitSettings, task: str) -> RolloutConfig:
    """The declared trial design of each snapshot (default: every placement of the task (5 for ball and
    peg) x 2 trials x 1 session, the first of the task's evaluation seeds)."""
    from policies.closed_loop import primary_placements

    base = RolloutConfig(placements=primary_placements(task))
    return dataclasses.replace(base, horizon_s=settings.eval_horizon_s,
                               session_seeds=task_spec(task).eval_seeds[: settings.curve_sessions],
                               trials_per_placement=settings.curve_trials_per_placement,
                               lockstep=settings.eval_lockstep)


def read_curves(settings: TacitSettings, task: str) -> pd.DataFrame | None:
    """Every learning-curve table of ``task`` that exists (one per policy), concatenated."""
    files = sorted(settings.layout().curves_dir(task, curve_profile(settings)).glob("*/learning_curve.csv"))
    return pd.concat([pd.read_csv(f) for f in files], ignore_index=True) if files else None


def curves_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "learning_curves"], deps=[dg.AssetKey([task, "training_set"])], group_name=task,
              partitions_def=CURVE_POLICIES, kinds={"pytorch", "csv"}, pool=GPU_POOL,
              op_tags=GPU_STEP_TAGS,
              description="Learning curve of one policy (training seed 1): one training run to the largest budget with "
                          "a snapshot at each budget, every snapshot evaluated closed loop with the declared "
                          "trial design.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        policy = context.partition_key
        out = curve_dir(settings, task, policy)
        if policy == BLIND.policy:
            return blind_curve_result(context, settings, task, out)
        cfg = train_config(settings, settings.curve_val_episodes, budget=max(settings.curve_budgets))
        rc = curve_rollout_config(settings, task)
        cl = ClosedLoopConfig(workers=settings.eval_workers, rollout=rc, sim=sim_config(settings),
                              observation=observation_config(settings, task))

        def on_record(rec: dict) -> None:
            figures = {k: round(float(v), 5) for k, v in rec.items()
                       if k in ("loss", "diffusion", "attention", "val_diffusion", "val_first_action_err")}
            context.log.info(f"{task}/{policy} curve: step {rec['step']}/{rec['total_steps']} {figures}")

        def on_trial(info: dict) -> None:
            context.log.info(f"{task}/{policy} curve trial {info['done']}/{info['total']} (session {info['session']}, "
                             f"placement {info['placement']}): reach {info['reach']}, success {info['success']}, "
                             f"min tip {info['min_tip_distance_mm']:.0f} mm, {info['seconds']:.0f} s")

        budgets = tuple(settings.curve_budgets)
        if settings.curve_partial:  # the snapshots written so far, while (or after) the run trains elsewhere
            snaps = written_snapshots(out, budgets)
            if not snaps:
                raise ValueError(f"{task}/{policy} curve: setting 'curve_partial': expected snapshots of {budgets} "
                                 f"under {out}/snapshots, found none (train the curve first)")
            context.log.info(f"{task}/{policy} curve (partial): snapshots {sorted(snaps)} of {budgets}")
            curves = curve_rows(policy, snaps, out, task, CURVE_SEED, cl, log=context.log.info, on_trial=on_trial)
            csv = out / PARTIAL_CURVE
        else:
            curves = learning_curve(policy, training_set_path(settings, task), out, task, budgets, cfg, CURVE_SEED,
                                    cl, log=context.log.info, on_train_record=on_record, on_trial=on_trial)
            csv = out / "learning_curve.csv"
        from tacit_pipeline.common.atomic import atomic_write_bytes

        # the training step it measured, and the action frame by name (not only in the run's digest)
        curves = curves.assign(step_option=settings.step_option(), action_frame=cfg.policy.action_frame)
        atomic_write_bytes(csv, curves.to_csv(index=False).encode())
        n = len(rc.session_seeds) * len(rc.placements) * rc.trials_per_placement
        return dg.MaterializeResult(metadata={
            "policy": policy, "budgets": ", ".join(map(str, settings.curve_budgets)), "trials_per_snapshot": n,
            "step_option": settings.step_option(),
            "table": dg.MetadataValue.md(table_learning_curves(curves).to_markdown(index=False)),
            "plot": png_markdown(figure_png(plot_learning_curves(curves, f"{task} {policy}")), "learning curve"),
            "path": dg.MetadataValue.path(str(csv)),
        })

    return _asset


def blind_curve_result(context, settings: TacitSettings, task: str, out: Path) -> dg.MaterializeResult:
    """The ``blind_replay`` partition: the object-blind reference on the curve's trial design, one row (steps 0)."""
    from tacit_pipeline.common.atomic import atomic_write_bytes

    from .blind import blind_curve

    rc = curve_rollout_config(settings, task)
    cl = ClosedLoopConfig(workers=settings.eval_workers, rollout=rc, sim=sim_config(settings))
    curves = blind_curve(context, settings, task, rc, cl).assign(step_option=None)  # no training step
    csv = out / "learning_curve.csv"
    atomic_write_bytes(csv, curves.to_csv(index=False).encode())
    return dg.MaterializeResult(metadata={
        "policy": f"{BLIND.policy} ({BLIND.label}, not trained)", "trials_per_snapshot": int(curves["trials"].iloc[0]),
        "table": dg.MetadataValue.md(table_learning_curves(curves).to_markdown(index=False)),
        "path": dg.MetadataValue.path(str(csv))})

