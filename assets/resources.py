"""Resources of the code location: where data lives and which source feeds each task."""
from __future__ import annotations

import json
import os
from pathlib import Path

import dagster as dg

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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=1, sort_keys=True))
    os.replace(tmp, path)
    return path
