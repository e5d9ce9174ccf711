"""A small, valid raw episode built by hand (for format and validator tests)."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from tacit_pipeline.episodes.format import Episode


def pose(t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def tiny_episode(episode_id: str = "ep000", T: int = 60, H: int = 6, W: int = 8, arms: int = 1,
                 source: str = "sim") -> Episode:
    rng = np.random.default_rng(0)
    S, F, D = 3 * arms, 4 * arms, 23 * arms
    K = np.array([[10.0, 0, W / 2], [0, 10.0, H / 2], [0, 0, 1]])
    tip = np.broadcast_to(pose((0.5, 0.0, 0.2)), (T, F, 4, 4)).copy()
    palm = np.broadcast_to(pose((0.45, 0.0, 0.25)), (T, arms, 4, 4)).copy()
    return Episode(
        episode_id=episode_id, task="ball", fps=20.0, arms=arms, placement=2, source=source,
        time=np.arange(T) / 20.0,
        depth=rng.integers(500, 1500, size=(T, H, W)).astype(np.uint16), depth_scale=0.001,
        rgb=rng.integers(0, 255, size=(T, H, W, 3)).astype(np.uint8),
        intrinsics=K, extrinsic=pose((1.2, 0.0, 0.7)),
        tactile_depth=np.full((T, S, 20, 15), 0.009, np.float32),
        tactile_force=np.zeros((T, S, 20, 15), np.float32),
        tactile_valid=np.ones((T, S), bool),
        taxel_positions=np.zeros((20, 15, 3)),
        sensor_to_fingertip=np.broadcast_to(np.eye(4), (S, 4, 4)).copy(),
        fingertip_poses=tip, palm_pose=palm,
        state=np.zeros((T, D), np.float32), action=np.zeros((T, D), np.float32),
        objects=(np.tile([0.5, 0.0, 0.035, 1, 0, 0, 0], (T, 2, 1)) if source == "sim" else None),
        object_names=["ball", "basket"] if source == "sim" else [],
    )


def tree_digest(root: Path) -> str:
    """sha256 over every file below ``root`` (relative path and bytes): "byte-identical store"."""
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return h.hexdigest()
