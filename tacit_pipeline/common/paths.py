"""Where every stage's output lives: ``<root>/<task>/...`` (one place for the layout).

Assets, benchmarks and notebooks derive every path from ``DataLayout``; nothing else joins
path pieces by hand.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class DataLayout:
    """The data tree under ``root`` (``TACIT_DATA_ROOT``, default ``data``)."""

    root: str | os.PathLike = "data"

    def task_dir(self, task: str) -> Path:
        return Path(self.root) / task

    def step_option_choice(self) -> Path:
        """This machine's measured choice of a training-step option (``policies.step_options.machine_choice``)."""
        return Path(self.root) / "step_option.json"

    def raw_dir(self, task: str) -> Path:
        """Simulated raw episodes (``<episode>.zarr``)."""
        return self.task_dir(task) / "raw"

    def lerobot_import_dir(self, task: str) -> Path:
        """Raw episodes imported from the LeRobot v3 dataset of ``settings.lerobot_dirs``."""
        return self.task_dir(task) / "raw_lerobot"

    def lerobot_export(self, task: str) -> Path:
        """The LeRobot v3 copy of the raw episodes (``meta/``, ``data/``, ``videos/``)."""
        return self.task_dir(task) / "lerobot"

    def raw_manifest(self, task: str) -> Path:
        """The episode list of the last materialised raw asset."""
        return self.task_dir(task) / "raw_manifest.json"

    def labels(self, task: str) -> Path:
        """The per-episode label store."""
        return self.task_dir(task) / "labels.zarr"

    def episode_labels(self, task: str, episode: str) -> Path:
        """One episode's label store: the ``<task>/episode_labels`` partition ``episode``."""
        return self.task_dir(task) / "episodes" / episode / "labels.zarr"

    def bad_episodes(self, task: str) -> Path:
        return self.task_dir(task) / "labels_bad_episodes.json"

    def label_coverage(self, task: str) -> Path:
        return self.task_dir(task) / "label_coverage.csv"

    def episode_view(self, task: str, episode_id: str) -> Path:
        """The Rerun recording of one episode (``<task>/episode_view`` asset, ``tacit-view``)."""
        return self.task_dir(task) / "views" / f"{episode_id}.rrd"

    def training_set(self, task: str) -> Path:
        """The DP3 replay-buffer training set."""
        return self.task_dir(task) / "training_set.zarr"

    def checkpoint_dir(self, task: str, profile: str, policy: str, seed: int) -> Path:
        return self.task_dir(task) / "policies" / profile / policy / f"seed{seed}"

    def rollouts_dir(self, task: str, profile: str) -> Path:
        """Trial logs of every split (``<split>/<policy>_seed<k>.parquet``)."""
        return self.task_dir(task) / "rollouts" / profile

    def rollout(self, task: str, profile: str, split: str, policy: str, seed: int) -> Path:
        return self.rollouts_dir(task, profile) / split / f"{policy}_seed{seed}.parquet"

    def curves_dir(self, task: str, profile: str) -> Path:
        """Learning curves of every policy (``<policy>/learning_curve.csv``, snapshots, trial logs)."""
        return self.task_dir(task) / "curves" / profile

    def curve_dir(self, task: str, profile: str, policy: str) -> Path:
        return self.curves_dir(task, profile) / policy
