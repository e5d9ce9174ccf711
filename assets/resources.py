"""Resources of the code location: where data lives and which source feeds each task."""
from __future__ import annotations

import json
import os
from pathlib import Path

import dagster as dg

from tacit_pipeline.common.atomic import atomic_write_bytes

TASKS = ("ball", "peg")


class TacitSettings(dg.ConfigurableResource):
    """Project-wide settings. Defaults run the whole paper on the built-in simulator.

    ``recorded_dirs`` maps a task to a directory of recorded episodes in the documented
    format (docs/data-format.md); a task listed there is read from disk instead of being
    simulated, and everything downstream is the same.
    """

    root: str = os.environ.get("TACIT_DATA_ROOT", "data")
    n_demos: int = int(os.environ.get("TACIT_N_DEMOS", "10"))
    sim_seed: int = 0
    camera_width: int = int(os.environ.get("TACIT_CAMERA_WIDTH", "424"))
    camera_height: int = int(os.environ.get("TACIT_CAMERA_HEIGHT", "240"))
    recorded_dirs: dict[str, str] = {}
    profile: str = os.environ.get("TACIT_PROFILE", "cpu")
    # workspace crop of the camera clouds (world, m). Default: the simulator's table workspace,
    # cropped above the table top (z = 0) by more than its depth noise, as DP3 crops the table.
    crop_min: list[float] = [0.15, -0.45, 0.012]
    crop_max: list[float] = [1.0, 0.45, 0.7]
    theta_on: float = 5.0  # cells; SPEC §3: 5 for robot-like data (ours, 20 Hz sim), 20 at the paper's sim scale
    train_max_steps: int = int(os.environ.get("TACIT_TRAIN_MAX_STEPS", "0"))  # 0: the profile's budget
    train_checkpoint_every: int = int(os.environ.get("TACIT_TRAIN_CHECKPOINT_EVERY", "0"))  # steps; 0: the profile's
    train_restart: bool = os.environ.get("TACIT_TRAIN_RESTART", "0").lower() in ("1", "true", "yes")  # ignore a checkpoint of other settings
    observe_every: int = 50  # training steps per context.log line / AssetObservation
    eval_workers: int = int(os.environ.get("TACIT_EVAL_WORKERS", "2"))  # parallel sessions (one core each)
    eval_sessions: int = int(os.environ.get("TACIT_EVAL_SESSIONS", "3"))  # paper: three sessions
    eval_trials_per_placement: int = int(os.environ.get("TACIT_EVAL_TRIALS", "2"))  # paper: two
    eval_horizon_s: float = float(os.environ.get("TACIT_EVAL_HORIZON_S", "30"))  # paper: 30 s
    reports_dir: str = os.environ.get("TACIT_REPORTS_DIR", "reports")
    skip_bad_episodes: bool = False  # True: malformed episodes are skipped and listed by a failing check

    def task_dir(self, task: str) -> Path:
        return Path(self.root) / task

    def sim_raw_dir(self, task: str) -> Path:
        return self.task_dir(task) / "raw"

    def manifest_path(self, task: str) -> Path:
        return self.task_dir(task) / "raw_manifest.json"

    def raw_episode_paths(self, task: str) -> list[Path]:
        """Episode stores of the last materialised raw asset of ``task``."""
        p = self.manifest_path(task)
        if not p.exists():
            raise FileNotFoundError(f"task {task}: raw manifest {p} missing: materialise {task}/raw_demonstrations first")
        return [Path(e) for e in json.loads(p.read_text())["episodes"]]


def write_json_atomic(path: Path, obj) -> Path:
    return atomic_write_bytes(path, json.dumps(obj, indent=1, sort_keys=True).encode())
