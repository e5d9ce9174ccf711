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
CURVE_LOG_RECORD = "curve_step{step:07d}.json"  # what a snapshot's stored trial logs were run on (its reuse key)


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


def _snapshot_key(snapshot, closed_loop_config, task: str) -> dict:
    """What a snapshot's evaluation depends on: the snapshot file's bytes (sha256) and the trial design, simulator
    and observation settings of the closed loop that runs it."""
    import hashlib

    from tacit_pipeline.evaluation.trial_store import design_record

    from .closed_loop import checkpoint_protocol, trial_configs

    cfg = checkpoint_protocol(str(snapshot), task, closed_loop_config)
    rc, oc = trial_configs(task, cfg)
    return {"snapshot_sha256": hashlib.sha256(Path(snapshot).read_bytes()).hexdigest(),
            "design": design_record(rc), "split": cfg.split, "sim": repr(cfg.sim), "observation": repr(oc),
            "max_placements": int(cfg.max_placements)}


def evaluate_snapshot(policy_name: str, step: int, snapshot, out_dir, task: str, seed: int, closed_loop_config,
                      on_trial: Callable[[dict], None] | None = None) -> pd.DataFrame:
    """The trial logs of one snapshot on the curve's design, kept beside the run (``CURVE_LOG``) with the key they
    were run on (``CURVE_LOG_RECORD``: the snapshot's bytes and the closed loop's design and settings). A snapshot
    evaluated before with the same key is read back instead of run again, so a curve whose training stopped and
    resumed, or whose early snapshots were evaluated while it trained (``TacitSettings.curve_partial``), spends
    no trial twice."""
    import json

    from tacit_pipeline.common.atomic import atomic_write_bytes
    from tacit_pipeline.evaluation.rollout import write_parquet_atomic

    from .closed_loop import evaluate_checkpoint

    log_path, rec_path = (Path(out_dir) / f.format(step=step) for f in (CURVE_LOG, CURVE_LOG_RECORD))
    key = _snapshot_key(snapshot, closed_loop_config, task)
    if log_path.exists() and rec_path.exists() and json.loads(rec_path.read_text()) == key:
        return pd.read_parquet(log_path)
    logs, _ = evaluate_checkpoint(snapshot, task, dict(task=task, policy=policy_name, seed=seed, steps=step),
                                  closed_loop_config, on_trial=on_trial)
    write_parquet_atomic(logs, log_path)
    atomic_write_bytes(rec_path, json.dumps(key, indent=1, sort_keys=True).encode())
    return logs


def curve_rows(policy_name: str, snapshots: dict[int, str], out_dir, task: str, seed: int, closed_loop_config,
               history: list[dict] | None = None, log: Callable[[str], None] = print,
               on_trial: Callable[[dict], None] | None = None) -> pd.DataFrame:
    """One curve row per snapshot (``{step: checkpoint}``, ascending), each evaluated by ``evaluate_snapshot``."""
    from tacit_pipeline.evaluation.slopes import tracking_slopes

    rows = []
    for step in sorted(snapshots):
        log(f"{task}/{policy_name}: evaluating the step-{step} snapshot")
        logs = evaluate_snapshot(policy_name, step, snapshots[step], out_dir, task, seed, closed_loop_config,
                                 on_trial=on_trial)
        summary = summarise_trials(logs)
        row = curve_row(policy_name, step, summary, tracking_slopes(summary), history_at(history or [], step))
        log(f"{task}/{policy_name} step {step}: reach {row['reach']}/{row['trials']}, success "
            f"{row['success']}/{row['trials']}, median min tip distance {row['min_tip_distance_mm']:.0f} mm")
        rows.append(row)
    return pd.DataFrame(rows)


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
    return curve_rows(policy_name, {b: result.snapshots[b] for b in budgets}, out_dir, task, seed,
                      closed_loop_config, result.loss_history, log=log, on_trial=on_trial)


def written_snapshots(out_dir, budgets: tuple[int, ...]) -> dict[int, str]:
    """The snapshots of ``budgets`` that a curve's training run (finished or still running) has written so far."""
    from .checkpoint import snapshot_paths

    found = snapshot_paths(out_dir)
    return {int(b): found[int(b)] for b in sorted(budgets) if int(b) in found}
