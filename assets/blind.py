"""The object-blind reference (docs/evaluation.md, "The object-blind reference"): the centre demonstration's
recorded actions replayed closed loop on a trained policy's trial design (§IV-D), stored as policy
``blind_replay`` so that every report shows, per metric, whether a policy blind to the object already passes it."""

import dagster as dg
import pandas as pd

from policies.closed_loop import ClosedLoopConfig, evaluate_replay, replay_protocol
from tacit_pipeline.common.provenance import capture_provenance
from tacit_pipeline.common.tasks import task_spec
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation import trial_store as ts
from tacit_pipeline.evaluation.blind_replay import BLIND, centre_episode, replay_actions, start_positions
from tacit_pipeline.evaluation.rollout import RolloutConfig, write_parquet_atomic
from tacit_pipeline.evaluation.slopes import tracking_slopes

from .evaluation import BLIND_SPLITS, closed_loop_config, rollout_path, sim_record
from .resources import TacitSettings


def blind_n_action_steps(settings: TacitSettings, task: str) -> int:
    """The actions per policy call of the trained policy whose design the reference copies
    (``BlindReplayConfig.design_policy``), as training builds it."""
    from .stored_runs import planned_policy_config

    return int(planned_policy_config(settings, task, BLIND.design_policy).n_action_steps)


def blind_demonstration(settings: TacitSettings, task: str):
    """The raw episode store the reference replays (``blind_replay.centre_episode`` over the task's raw manifest,
    in its order) and the start xy of it."""
    paths = settings.raw_episode_paths(task)
    chosen = centre_episode(paths)
    return chosen, start_positions([chosen])[0]


def blind_settings(settings: TacitSettings, task: str, episode, start_xy) -> dict:
    """The settings record of the reference's stored summary: that it is a reference (``trial_store.REFERENCE_FIELD``,
    kept beside every budget), the demonstration it replays and the simulator settings; no training budget."""
    return {ts.REFERENCE_FIELD: BLIND.label, "demonstration": episode.name.removesuffix(".zarr"),
            "demonstration_start_xy": [[round(float(v), 6) for v in xy] for xy in start_xy],
            "sim": sim_record(settings, task)}


def run_blind(context, settings: TacitSettings, task: str, cfg: ClosedLoopConfig, meta: dict) -> tuple:
    """Evaluate the reference on ``cfg``'s design; returns (per-step logs, per-trial summary, design, settings)."""
    from tacit_pipeline.episodes.format import JOINTS_PER_ARM

    steps = blind_n_action_steps(settings, task)
    episode, start_xy = blind_demonstration(settings, task)
    rc = replay_protocol(task, cfg, steps).rollout
    actions = replay_actions(episode, rc.fps, JOINTS_PER_ARM * task_spec(task).arms)
    context.log.info(f"{task}: object-blind replay of {episode.name} ({len(actions)} actions at {rc.fps:g} Hz, start "
                     f"xy {start_xy.round(3).tolist()}), {steps} actions per call")

    def on_trial(info: dict) -> None:
        context.log.info(f"{task}/{BLIND.policy} {cfg.split}: trial {info['done']}/{info['total']} of session "
                         f"{info['session']} (placement {info['placement']}): reach {info['reach']}, success "
                         f"{info['success']}, min tip {info['min_tip_distance_mm']:.0f} mm, {info['seconds']:.0f} s")

    logs = evaluate_replay(actions, task, meta, cfg, steps, on_trial=on_trial)
    return logs, ev.summarise_trials(logs), ts.design_record(rc), blind_settings(settings, task, episode, start_xy)


def blind_rollout_asset(task: str, name: str) -> dg.AssetsDefinition:
    split, spec = BLIND_SPLITS[name], task_spec(task)

    @dg.asset(key=[task, name], deps=[dg.AssetKey([task, "raw_demonstrations"])], group_name=task,
              kinds={"parquet"},
              description=f"The object-blind reference ({split} placements; docs/evaluation.md): the demonstration "
                          "starting nearest the centroid of the demonstrated placements, its recorded actions replayed "
                          "closed loop whatever the scene, on the trial design of the trained policies' "
                          f"{task}/{'rollouts' if split == 'primary' else 'heldout_rollouts'} (evaluation seeds "
                          f"{', '.join(map(str, spec.eval_seeds))}); stored as policy {BLIND.policy}, seed "
                          f"{BLIND.seed}.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        cfg = closed_loop_config(settings, task, split)
        run_id = ts.new_run_id()
        logs, summary, design, record = run_blind(
            context, settings, task, cfg, dict(task=task, policy=BLIND.policy, seed=BLIND.seed))
        out = rollout_path(settings, task, split, BLIND.policy, BLIND.seed)
        logs[ts.RUN_ID_COLUMN] = run_id
        write_parquet_atomic(logs, out)
        stored = ts.write_summary(settings.reports_dir, summary, task=task, policy=BLIND.policy, seed=BLIND.seed,
                                  split=split, design=design, settings=record, run_id=run_id,
                                  provenance=capture_provenance(exclude=(settings.reports_dir, settings.root)))
        context.log.info(f"{task}/{BLIND.policy} {split}: per-trial summary stored in {stored}")
        md = {"demonstration": record["demonstration"], "trials": int(len(summary)),
              "reach": int(summary.reach.sum()), "success": int(summary.success.sum()),
              "moved": int(summary.moved.sum()),
              "median_min_tip_distance_mm": float(1000 * summary.min_tip_distance.median()),
              "design": dg.MetadataValue.json(design),
              "path": dg.MetadataValue.path(str(out)), "trial_summary": dg.MetadataValue.path(str(stored))}
        slopes = tracking_slopes(summary) if split == "primary" else pd.DataFrame()
        if len(slopes):
            md["tracking_slopes"] = dg.MetadataValue.md(slopes.to_markdown(index=False))
        return dg.MaterializeResult(metadata=md)

    return _asset


def blind_curve(context, settings: TacitSettings, task: str, rc: RolloutConfig, cl: ClosedLoopConfig) -> pd.DataFrame:
    """The reference's learning-curve row (``policies.learning_curve.curve_row``, steps 0: nothing is trained) on
    the curve's trial design ``rc``; its per-step log beside it."""
    from policies.learning_curve import CURVE_LOG, curve_row

    from .curves import curve_dir

    logs, summary, _, _ = run_blind(context, settings, task, cl, dict(task=task, policy=BLIND.policy, seed=BLIND.seed,
                                                                      steps=0))
    write_parquet_atomic(logs, curve_dir(settings, task, BLIND.policy) / CURVE_LOG.format(step=0))
    return pd.DataFrame([curve_row(BLIND.policy, 0, summary, tracking_slopes(summary), {})])
