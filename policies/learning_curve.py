"""Learning curves: train once, keep a snapshot at each step budget, evaluate each closed loop.

``learning_curve`` trains ``policy_name`` to the largest budget with ``snapshot_steps`` set to
every budget (one run: the snapshots are points along the same optimisation, so the LR schedule
is the run's, not that of a separate shorter run), then evaluates each snapshot's EMA weights in
the simulator with the declared trial design and returns one row per budget: reach, success,
median minimum fingertip distance, tracking slopes with their bootstrap intervals, and the
training / validation figures recorded nearest that step. Trial logs of every snapshot are
written beside the checkpoint (``curve_step<N>.parquet``).

The ``<task>/learning_curves`` asset calls it (``dagster asset materialize -m assets.definitions
--select ball/learning_curves --partition tacit``; budgets and design are settings there).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import pandas as pd

from tacit_pipeline.evaluation.metrics import STAGE_PREFIX, summarise_trials

from .config import TrainConfig

CURVE_LOG = "curve_step{step:07d}.parquet"


def history_at(history: list[dict], step: int) -> dict:
    """The loss-history record at ``step`` or, failing that, the last one before it ({} if none)."""
    before = [r for r in history if r["step"] <= step]
    return dict(before[-1]) if before else {}


def curve_row(policy_name: str, step: int, summary: pd.DataFrame, slopes: pd.DataFrame, record: dict) -> dict:
    """One learning-curve row from a snapshot's per-trial summary and tracking slopes: reach, success, the
    median minimum fingertip distance, the count of trials reaching each stage of the task (``stage_*``, the
    summary's flags of ``sim.stages``), the slopes and the training figures at the step."""
    row = {"policy": policy_name, "steps": int(step), "trials": int(len(summary)),
           "reach": int(summary["reach"].sum()), "success": int(summary["success"].sum()),
           "min_tip_distance_mm": float(1000 * summary["min_tip_distance"].median())}
    for col in (c for c in summary.columns if c.startswith(STAGE_PREFIX)):  # each stage's count (sim.stages)
        row[col] = int(summary[col].dropna().astype(bool).sum())
    for _, s in slopes.iterrows():
        axis = s["axis"]
        row.update({f"slope_{axis}": float(s["beta"]), f"slope_{axis}_lo": float(s["ci_low"]),
                    f"slope_{axis}_hi": float(s["ci_high"])})
    for key in ("loss", "diffusion", "attention", "val_diffusion", "val_first_action_err", "val_chunk_err",
                "train_first_action_err", "train_chunk_err"):
        if key in record:
            row[key] = float(record[key])
    return row


def learning_curve(policy_name: str, training_set_path, out_dir, task: str, budgets: tuple[int, ...],
                   train_config: TrainConfig, seed: int, closed_loop_config, log: Callable[[str], None] = print,
                   on_train_record: Callable[[dict], None] | None = None,
                   on_trial: Callable[[dict], None] | None = None,
                   device: str = "auto") -> pd.DataFrame:
    """Train once to ``max(budgets)`` with a snapshot at every budget, evaluate every snapshot.

    ``closed_loop_config`` is a ``ClosedLoopConfig`` (its rollout config declares the trial
    design); ``on_train_record`` receives the training loop's records, ``on_trial`` each
    finished trial. Returns the curve table (one row per budget, ascending).
    """
    from tacit_pipeline.evaluation.rollout import write_parquet_atomic
    from tacit_pipeline.evaluation.slopes import tracking_slopes

    from .closed_loop import evaluate_checkpoint
    from .train import train

    budgets = tuple(sorted({int(b) for b in budgets}))
    if not budgets or budgets[0] < 1:
        raise ValueError(f"learning curve {policy_name}: setting 'budgets' {budgets}: expected steps >= 1")
    # one schedule for the whole run: its horizon is the largest budget unless the config fixes one
    # (the assets pass a config that ``with_budget`` already fitted to the largest budget)
    cfg = dataclasses.replace(train_config, max_steps=budgets[-1], snapshot_steps=budgets,
                              lr_schedule_steps=train_config.lr_schedule_steps or budgets[-1])
    if budgets[-1] > cfg.lr_schedule_steps and cfg.lr_schedule != "constant":
        raise ValueError(f"learning curve {policy_name}: setting 'budgets' {budgets}: expected steps <= the "
                         f"schedule's horizon {cfg.lr_schedule_steps} (past it the learning rate is 0)")
    result = train(policy_name, training_set_path, out_dir, profile=cfg.profile, seed=seed, log=on_train_record,
                   device=device, config=cfg)
    missing = [b for b in budgets if b not in result.snapshots]
    if missing:
        raise RuntimeError(f"learning curve {policy_name}: snapshots {missing}: missing under {out_dir}/snapshots")
    rows = []
    for step in budgets:
        log(f"{task}/{policy_name}: evaluating the step-{step} snapshot")
        logs, _ = evaluate_checkpoint(result.snapshots[step], task,
                                      dict(task=task, policy=policy_name, seed=seed, steps=step),
                                      closed_loop_config, on_trial=on_trial)
        write_parquet_atomic(logs, Path(out_dir) / CURVE_LOG.format(step=step))
        summary = summarise_trials(logs)
        slopes = tracking_slopes(summary)
        row = curve_row(policy_name, step, summary, slopes, history_at(result.loss_history, step))
        log(f"{task}/{policy_name} step {step}: reach {row['reach']}/{row['trials']}, success "
            f"{row['success']}/{row['trials']}, median min tip distance {row['min_tip_distance_mm']:.0f} mm")
        rows.append(row)
    return pd.DataFrame(rows)
