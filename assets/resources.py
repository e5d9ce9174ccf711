"""Resources of the code location: where data lives and which source feeds each task."""
from __future__ import annotations

import json
import os
from pathlib import Path

import dagster as dg

from tacit_pipeline.common.atomic import atomic_write_bytes
from tacit_pipeline.common.paths import DataLayout
from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import task_spec
from tacit_pipeline.evaluation.rollout_config import DEFAULT_LOCKSTEP
from tacit_pipeline.labels.contact import task_event_config
from tacit_pipeline.sim.camera import CameraConfig


def _env_int(name: str) -> int | None:
    v = os.environ.get(name, "").strip()
    return int(v) if v else None


class TacitSettings(dg.ConfigurableResource):
    """Project-wide settings. Defaults run the whole paper on the built-in simulator.

    ``recorded_dirs`` maps a task to a directory of recorded episodes in the documented
    format (docs/data-format.md); a task listed there is read from disk instead of being
    simulated, and everything downstream is the same.
    """

    root: str = os.environ.get("TACIT_DATA_ROOT", DataLayout.root)
    # simulated demonstrations per task: n_demos (env TACIT_N_DEMOS) overrides every task; None: the task's
    # n_demos_per_task entry, else its registry default (TaskSpec.n_demos: 10 for ball and peg, the paper's 50 for
    # fruit and cube, 18 for peg_grid, 20 for handover)
    n_demos: int | None = _env_int("TACIT_N_DEMOS")
    n_demos_per_task: dict[str, int] = {}
    sim_seed: int = 0
    camera_width: int = int(os.environ.get("TACIT_CAMERA_WIDTH", CameraConfig.width))  # default: the simulator's
    camera_height: int = int(os.environ.get("TACIT_CAMERA_HEIGHT", CameraConfig.height))
    recorded_dirs: dict[str, str] = {}
    # {task: LeRobot v3 dataset dir}: imported into the raw format (layout lerobot_import_dir) instead of
    # simulating, then gated like recorded episodes; lerobot_mappings {task: mapping JSON} names its features
    # (absent: the names of our own export), docs/data-format.md "LeRobot v3"
    lerobot_dirs: dict[str, str] = {}
    lerobot_mappings: dict[str, str] = {}
    profile: str = os.environ.get("TACIT_PROFILE", "cpu")
    # workspace crop of the camera clouds (world, m). None: each episode's own workspace box (the simulator's
    # task writes its table workspace into the episode attributes; recorded data may too).
    crop_min: list[float] | None = None
    crop_max: list[float] | None = None
    # θ_on (cells) of the label chain for every task; None: each task's own default
    # (labels.contact.task_event_config, TaskSpec.theta_on: 5 for ball/peg and recorded data, 20 for the paper's
    # simulation tasks; docs/method.md)
    theta_on: float | None = None
    train_max_steps: int = int(os.environ.get("TACIT_TRAIN_MAX_STEPS", "0"))  # 0: the profile's budget
    # the LR schedule's horizon in steps, every run alike (policies.config.with_budget); 0: the profile's, stretched
    # to a larger budget (a policy's train_max_steps, a learning curve's largest); > 0: fixed, a budget past it refused
    train_lr_schedule_steps: int = int(os.environ.get("TACIT_LR_SCHEDULE_STEPS", "0"))
    train_checkpoint_every: int = int(os.environ.get("TACIT_TRAIN_CHECKPOINT_EVERY", "0"))  # steps; 0: the profile's
    # the training step's speed option, every policy alike (policies.step_options): "auto" (an option a side-by-side
    # learning curve showed not worse, where it is measured faster on this CPU; else the baseline), "baseline" or
    # an option by name (max_pool, bf16, max_pool+bf16)
    train_step_option: str = os.environ.get("TACIT_TRAIN_STEP_OPTION", "auto")
    # ignore a checkpoint of other settings and train from step 0
    train_restart: bool = os.environ.get("TACIT_TRAIN_RESTART", "0").lower() in ("1", "true", "yes")
    observe_every: int = 50  # training steps per context.log line / AssetObservation
    eval_workers: int = int(os.environ.get("TACIT_EVAL_WORKERS", "2"))  # parallel sessions (one core each)
    # trials each worker steps together, one policy call per replan on their batch (RolloutConfig.lockstep; the
    # default is the fastest width measured, docs/performance.md; 1: one trial at a time)
    eval_lockstep: int = int(os.environ.get("TACIT_EVAL_LOCKSTEP", str(DEFAULT_LOCKSTEP)))
    eval_sessions: int = int(os.environ.get("TACIT_EVAL_SESSIONS", "3"))  # paper: three sessions
    # sweeps: trials per placement and evaluation seed. eval_trials_per_placement (env TACIT_EVAL_TRIALS) overrides
    # every task; None: the task's eval_trials_per_task entry, else its registry default (TaskSpec.eval_trials: the
    # paper's 3 for the benchmark tasks, 2 for ball and peg)
    eval_trials_per_placement: int | None = _env_int("TACIT_EVAL_TRIALS")
    eval_trials_per_task: dict[str, int] = {}
    # only the first N placements of each split (0: every placement); for short runs, the report states the design
    eval_max_placements: int = int(os.environ.get("TACIT_EVAL_PLACEMENTS", "0"))
    eval_horizon_s: float = float(os.environ.get("TACIT_EVAL_HORIZON_S", PROTOCOL.horizon_s))  # paper: 30 s
    reports_dir: str = os.environ.get("TACIT_REPORTS_DIR", "reports")
    # whole demonstrations held out of each policy's training for validation figures (0: the reported
    # policies train on all demonstrations, as the paper's)
    train_val_episodes: int = int(os.environ.get("TACIT_TRAIN_VAL_EPISODES", "0"))
    val_every: int = int(os.environ.get("TACIT_VAL_EVERY", "500"))  # training steps between validation records
    # the policies' action parameterisation, every policy alike (PolicyConfig.action_frame); "": the profile's
    action_frame: str = os.environ.get("TACIT_ACTION_FRAME", "")
    # training-only proprioception augmentation, every policy alike (TrainConfig.state_noise_std / state_dropout;
    # ours): noise std in the normaliser's [-1, 1] units, and the probability of replacing a sample's state
    train_state_noise_std: float = float(os.environ.get("TACIT_STATE_NOISE_STD", "0"))
    train_state_dropout: float = float(os.environ.get("TACIT_STATE_DROPOUT", "0"))
    expert_replay: bool = True  # replay every simulated demonstration open loop in the raw asset
    # closed loop from exactly the first N simulated demonstrations' initial states (rollout asset; 0: off)
    demo_start_episodes: int = int(os.environ.get("TACIT_DEMO_START_EPISODES", "1"))
    demo_start_horizon_s: float = float(os.environ.get("TACIT_DEMO_START_HORIZON_S", "0"))  # 0: the demo's length
    # start-pose variation of simulated resets (demonstrations and evaluation alike), SimConfig.start_arm_jitter
    start_arm_jitter: float = float(os.environ.get("TACIT_START_JITTER", "0"))
    # learning curves: budgets of one training run, and the declared (smaller) trial design per snapshot; the
    # defaults are the budget curve's (docs/results.md "The budget question under the paper's action frame"):
    # snapshots at 2k, 4k, 8k and 16k steps of one 16,000-step cosine, 20 trials each (5 x 2 x 2 evaluation seeds)
    curve_budgets: list[int] = [int(b) for b in
                                os.environ.get("TACIT_CURVE_BUDGETS", "2000,4000,8000,16000").split(",")]
    curve_sessions: int = int(os.environ.get("TACIT_CURVE_SESSIONS", "2"))  # evaluation sessions (the task's seeds)
    curve_trials_per_placement: int = int(os.environ.get("TACIT_CURVE_TRIALS", "2"))
    curve_val_episodes: int = int(os.environ.get("TACIT_CURVE_VAL_EPISODES", "0"))  # demos held out of the curve run
    # evaluate only the snapshots the curve's run has written so far (it may still be training in another process)
    # into learning_curve_partial.csv; each snapshot's trials are kept and reused by the finished curve
    curve_partial: bool = os.environ.get("TACIT_CURVE_PARTIAL", "0").lower() in ("1", "true", "yes")
    skip_bad_episodes: bool = False  # True: malformed episodes are skipped and listed by a failing check

    def demos(self, task: str) -> int:
        """Simulated demonstrations of ``task``: ``n_demos`` when set, else the task's ``n_demos_per_task``
        entry, else its registry default ``TaskSpec.n_demos``."""
        n = self.n_demos if self.n_demos is not None else self.n_demos_per_task.get(task, task_spec(task).n_demos)
        if int(n) < 1:
            raise ValueError(f"task {task}: field n_demos: expected >= 1 demonstrations, got {n}")
        return int(n)

    def eval_trials(self, task: str) -> int:
        """Sweeps of ``task``'s rollouts (trials per placement and evaluation seed), as ``demos`` resolves."""
        n = self.eval_trials_per_placement if self.eval_trials_per_placement is not None else \
            self.eval_trials_per_task.get(task, task_spec(task).eval_trials)
        if int(n) < 1:
            raise ValueError(f"task {task}: field eval_trials_per_placement: expected >= 1 sweeps, got {n}")
        return int(n)

    def task_theta_on(self, task: str) -> float:
        """θ_on of ``task``'s label chain: the ``theta_on`` override, else the task's default."""
        return float(self.theta_on) if self.theta_on is not None else float(task_event_config(task).theta_on)

    def layout(self) -> DataLayout:
        """Every path of the run (``<root>/<task>/...``)."""
        return DataLayout(self.root)

    @property
    def run_profile(self) -> str:
        """The profile's directory name under ``policies/`` and ``rollouts/``: the profile, tagged with the
        step budget and schedule horizon where settings fix them (``cpu-8000steps``, ``cpu-6000steps-lr8000``),
        so that runs of one profile at different budgets (`make run`'s and the study's) keep their own
        checkpoints and trial logs instead of one refusing to resume the other's; with the action frame where it
        is not the profile's (``cpu-8000steps-relative``); and with the training-step option where it is not the
        baseline (``cpu-8000steps-max_pool+bf16``)."""
        tag = self.profile
        if self.train_max_steps > 0:
            tag += f"-{self.train_max_steps}steps"
        if self.train_lr_schedule_steps > 0:
            tag += f"-lr{self.train_lr_schedule_steps}"
        return tag + self.action_frame_suffix() + self.step_option_suffix()

    def action_frame_suffix(self) -> str:
        """``-<frame>`` where ``action_frame`` sets a frame other than the profile's own (``-relative`` on the
        ``cpu`` profile, whose frame is the paper's absolute joint targets), else empty: the tag of run profiles
        and of the curves' directory, so that the two recipes keep their own checkpoints, logs and curves."""
        from policies.config import profile_config

        own = profile_config(self.profile).policy.action_frame
        return f"-{self.action_frame}" if self.action_frame and self.action_frame != own else ""

    def step_option_suffix(self) -> str:
        """``-<option>`` for a training step other than the baseline, else empty: the tag of run profiles and
        of the curves' directory."""
        option = self.step_option()
        return "" if option == "baseline" else f"-{option}"

    def step_option(self) -> str:
        """The training-step option of this run: ``train_step_option`` resolved on this machine
        (``policies.step_options.machine_choice``; ``auto`` is measured once and kept in the data root)."""
        from policies.step_options import machine_choice

        return machine_choice(self.layout().step_option_choice(), self.train_step_option)

    def task_dir(self, task: str) -> Path:
        return self.layout().task_dir(task)

    def sim_raw_dir(self, task: str) -> Path:
        return self.layout().raw_dir(task)

    def manifest_path(self, task: str) -> Path:
        return self.layout().raw_manifest(task)

    def raw_episode_paths(self, task: str) -> list[Path]:
        """Episode stores of the last materialised raw asset of ``task``."""
        p = self.manifest_path(task)
        if not p.exists():
            raise FileNotFoundError(f"task {task}: raw manifest {p} missing: "
                                    f"materialise {task}/raw_demonstrations first")
        return [Path(e) for e in json.loads(p.read_text())["episodes"]]


def write_json_atomic(path: Path, obj) -> Path:
    return atomic_write_bytes(path, json.dumps(obj, indent=1, sort_keys=True).encode())
