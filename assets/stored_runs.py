"""Which per-trial summary a rollout asset would store, and whether the store already holds it.

A rollout asset of (task, policy, training seed, split) stores its summary under
``<reports_dir>/<task>/trials/<policy>__seed<k>__<split>__<digest>`` (``trial_store``), the digest of
the run's design and settings. Both are derived here from the settings alone, the way the asset and
the policy asset derive them, without a checkpoint and without training:

* the design: the asset's closed-loop config (``evaluation.closed_loop_config``) with the task's
  control rate, the split's placements and ``max_placements`` applied as the closed loop applies
  them, and the ``n_action_steps`` of the policy config that training builds;
* the settings: those of the checkpoint that the policy asset's training config
  (``training.train_config``) writes at its budget (``checkpoint_info.planned_settings``), with the
  observation record of a simulated training set (the label chain's config with the simulator's
  workspace box, which the simulated episodes record) and ``evaluation.sim_record``.

A task read from recorded or LeRobot data has its crop box in its own calibration: its observation
record is read from this machine's training set where one exists, else the run cannot be matched.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from tacit_pipeline.common.tasks import task_spec
from tacit_pipeline.evaluation import trial_store as ts

from .resources import TacitSettings


@dataclass(frozen=True)
class ExpectedRun:
    """What the rollout asset of one (task, policy, seed, split) stores with the current settings."""

    task: str
    policy: str
    seed: int
    split: str
    design: dict
    settings: dict | None  # None: not derivable here (recorded data without a local training set)
    digest: str | None
    trials: int  # placements x trials per placement x evaluation seeds of the design

    @property
    def name(self) -> str | None:
        return None if self.digest is None else ts.entry_name(self.policy, self.seed, self.split, self.digest)

    @property
    def horizon_steps(self) -> int:
        """Control steps of a trial that runs its whole horizon (a failing one)."""
        return int(round(self.design["horizon_s"] * self.design["control_rate_hz"]))


STATUS_KINDS = ("stored", "missing", "other", "short", "unreadable", "underivable")


@dataclass(frozen=True)
class StoreStatus:
    """Whether the store holds the expected run's summary (``entry``), and why (one line). ``kind``:
    stored; missing (nothing of the cell); other (summaries of other design or settings only); short
    (fewer trials than the design); unreadable; underivable (settings not derivable here)."""

    done: bool
    reason: str
    entry: Path | None = None
    kind: str = "missing"


def arms(task: str) -> int:
    return task_spec(task).arms


def planned_train_config(settings: TacitSettings):
    """The ``TrainConfig`` the policy asset trains every policy with."""
    from .training import train_config

    return train_config(settings, settings.train_val_episodes)


def planned_policy_config(settings: TacitSettings, task: str, policy: str):
    """The ``PolicyConfig`` training builds for ``policy`` on ``task`` (``train.train``: the profile's
    architecture with the variant and the training set's arms)."""
    from policies.config import policy_config

    return policy_config(policy, planned_train_config(settings).policy, arms(task))


def planned_design(settings: TacitSettings, task: str, policy: str, split: str) -> dict:
    """``trial_store.design_record`` of the closed loop the rollout asset runs."""
    # the closed loop's own rule for rate, split and max_placements (checkpoint_protocol applies it too)
    from policies.closed_loop import trial_configs

    from .evaluation import closed_loop_config

    rc, _ = trial_configs(task, closed_loop_config(settings, task, split))
    rc = dataclasses.replace(rc, n_action_steps=planned_policy_config(settings, task, policy).n_action_steps)
    return ts.design_record(rc)


def simulated(settings: TacitSettings, task: str) -> bool:
    return not settings.recorded_dirs.get(task) and not settings.lerobot_dirs.get(task)


def planned_observation_record(settings: TacitSettings, task: str) -> dict | None:
    """The observation record of ``task``'s training set: for simulated data, the label chain's config
    with the simulator's workspace box (what every simulated episode records as its calibration's
    workspace); for recorded data, this machine's training set's record, else None."""
    from tacit_pipeline.labels.observation import observation_record, with_calibration_workspace

    from .episodes import observation_config
    from .labels import training_set_path
    from .raw import sim_config

    if not simulated(settings, task):
        from tacit_pipeline.labels.training_set import read_observation_record

        path = training_set_path(settings, task)
        return read_observation_record(path) if path.exists() else None
    box = sim_config(settings).for_task(task).task
    # as an episode's attributes hold it (JSON lists of floats)
    calib = json.loads(json.dumps({"workspace_min": list(box.workspace_min), "workspace_max": list(box.workspace_max)}))
    return observation_record(with_calibration_workspace(observation_config(settings, task), calib))


def planned_settings(settings: TacitSettings, task: str, policy: str) -> dict | None:
    """``evaluation.run_settings`` of the checkpoint the policy asset trains, or None (not derivable)."""
    from policies.checkpoint_info import planned_settings as checkpoint_planned

    from .evaluation import sim_record

    obs = planned_observation_record(settings, task)
    if obs is None:
        return None
    return {**checkpoint_planned(planned_train_config(settings), obs), "sim": sim_record(settings, task)}


def expected_run(settings: TacitSettings, task: str, policy: str, seed: int, split: str) -> ExpectedRun:
    design = planned_design(settings, task, policy, split)
    record = planned_settings(settings, task, policy)
    digest = None if record is None else ts.settings_digest(design, record)
    trials = len(design["placements"]) * design["trials_per_placement"] * len(design["session_seeds"])
    return ExpectedRun(task, policy, int(seed), split, design, record, digest, int(trials))


def store_status(settings: TacitSettings, run: ExpectedRun) -> StoreStatus:
    """Whether ``<reports_dir>/<task>/trials`` holds ``run``'s summary with every trial of its design."""
    store = ts.store_dir(settings.reports_dir, run.task)
    what = f"{run.task} {run.policy} seed {run.seed} {run.split}"
    if run.digest is None:
        return StoreStatus(False, f"{what}: settings not derivable without a training set (recorded data)",
                           kind="underivable")
    entry = store / run.name
    if entry.is_dir():
        try:
            stored = ts.read_summary(entry, task=run.task)
        except ValueError as exc:
            return StoreStatus(False, f"{what}: stored summary unreadable: {exc}", entry, "unreadable")
        n = int(stored.record["trials"])
        if n < run.trials:
            return StoreStatus(False, f"{what}: stored summary {entry} has {n} of the design's {run.trials} trials",
                               entry, "short")
        return StoreStatus(True, f"{what}: stored, {n} trials, in {entry}", entry, "stored")
    prefix = ts.entry_name(run.policy, run.seed, run.split, "")
    others = sorted(p.name for p in store.glob(f"{prefix}*") if p.is_dir()) if store.is_dir() else []
    if others:
        return StoreStatus(False, f"{what}: no summary of these design and settings (digest {run.digest}); the "
                                  f"store has {', '.join(others)} of others", kind="other")
    return StoreStatus(False, f"{what}: no summary stored")


def blind_store_status(settings: TacitSettings, task: str, split: str) -> StoreStatus:
    """Whether the store holds the object-blind reference's summary (``assets.blind``) of ``task`` on ``split`` for
    the current design (a trained policy's, ``planned_design`` of ``BlindReplayConfig.design_policy``) and simulator
    settings, with every trial. Its settings also name the replayed demonstration, which only the raw episodes tell,
    so an entry of this design and simulator counts whichever demonstration it names (the study reruns it with
    ``--rerun``)."""
    from tacit_pipeline.evaluation.blind_replay import BLIND

    from .evaluation import sim_record

    design = planned_design(settings, task, BLIND.design_policy, split)
    trials = len(design["placements"]) * design["trials_per_placement"] * len(design["session_seeds"])
    what = f"{task} {BLIND.policy} {split}"
    store = ts.store_dir(settings.reports_dir, task)
    prefix = ts.entry_name(BLIND.policy, BLIND.seed, split, "")
    for entry in sorted(store.glob(f"{prefix}*")) if store.is_dir() else []:
        try:
            stored = ts.read_summary(entry, task=task)
        except ValueError as exc:
            return StoreStatus(False, f"{what}: stored summary unreadable: {exc}", entry, "unreadable")
        rec = stored.record
        if rec["design"] == design and rec["settings"].get("sim") == sim_record(settings, task) \
                and int(rec["trials"]) >= trials:
            return StoreStatus(True, f"{what}: stored, {rec['trials']} trials, in {entry}", entry, "stored")
    return StoreStatus(False, f"{what}: no summary of this design stored")
