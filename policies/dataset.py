"""The training set (DP3 replay-buffer zarr, docs/INTERFACES.md) in memory, and its windows.

``TrainingSet`` reads the arrays a policy needs; ``window_indices`` cuts every episode into
diffusion_policy SequenceSampler windows (1 observation step conditions 20 actions; frames
outside the episode repeat its first / last frame); ``BatchSampler`` draws seeded minibatches
as a pure function of the step (so a resumed run draws exactly the batches it would have).
The attention targets are chosen by policy (``tacit_*`` or ``contact_*``); their frame mask
v_t only ever masks the attention loss.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import zarr

from tacit_pipeline.common.integrity import verify_store

from .config import PolicyConfig
from .normalizer import fit_stats

TARGET_KEYS = {"tacit": ("tacit_target", "tacit_mask"), "contact": ("contact_target", "contact_mask")}


def window_indices(episode_ends: np.ndarray, horizon: int, pad_before: int, pad_after: int) -> np.ndarray:
    """(W, horizon) frame indices of every window, as diffusion_policy's SequenceSampler.

    Window starts run from ``-pad_before`` to ``len - horizon + pad_after`` inside each
    episode; indices outside the episode are clamped to its first / last frame (padding by
    repetition). Episodes too short for one window contribute none.
    """
    ends = np.asarray(episode_ends, dtype=np.int64)
    starts = np.concatenate([[0], ends[:-1]])
    rows = []
    offsets = np.arange(horizon)
    for s, e in zip(starts, ends):
        length = int(e - s)
        for w in range(-pad_before, length - horizon + pad_after + 1):
            rows.append(s + np.clip(w + offsets, 0, length - 1))
    if not rows:
        return np.zeros((0, horizon), dtype=np.int64)
    return np.stack(rows).astype(np.int64)


def relative_chunks(action: np.ndarray, state: np.ndarray, windows: np.ndarray, obs_index: int) -> np.ndarray:
    """State-relative action chunks: ``action[w] - state[w[obs_index]]`` for every window w, (W, horizon, D)."""
    return action[windows] - state[windows[:, obs_index]][:, None, :]


@dataclass
class TrainingSet:
    """The arrays of one training-set store that a policy reads (all in memory)."""

    path: str
    arms: int
    n_camera: int
    episode_ends: np.ndarray  # (E,)
    state: np.ndarray  # (T, 23 * arms)
    action: np.ndarray  # (T, 23 * arms)
    cloud_key: str
    cloud: np.ndarray  # (T, N, C)
    attn_target: np.ndarray | None  # (T, arms, n_camera)
    attn_mask: np.ndarray | None  # (T, arms)
    attrs: dict
    object_position: np.ndarray | None = None  # (T, 3) simulator truth, oracle diagnostic only

    @property
    def n_frames(self) -> int:
        return int(self.state.shape[0])

    def fingerprint(self) -> str:
        """Hash of the arrays read, so a checkpoint is only resumed on the same data."""
        h = hashlib.sha256()
        for a in (self.episode_ends, self.state, self.action, self.cloud, self.attn_target, self.attn_mask,
                  self.object_position):
            if a is not None:
                h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()[:16]

    def fit_normalizer(self, windows: np.ndarray | None = None, obs_index: int = 0
                       ) -> dict[str, dict[str, np.ndarray]]:
        """Normaliser statistics of state, action and the cloud's XYZ / force (masks excluded).

        With ``windows`` ((W, horizon) frame indices, ``window_indices``), the action statistics
        are those of the state-relative chunks a_{t+k} - s_t, t the window's frame ``obs_index``
        (``PolicyConfig.action_frame == "relative"``); otherwise of the absolute actions."""
        cloud = self.cloud.reshape(-1, self.cloud.shape[-1])
        action = self.action if windows is None else relative_chunks(self.action, self.state, windows, obs_index)
        arrays = {"agent_pos": self.state, "action": action.reshape(-1, self.action.shape[-1])}
        if self.cloud_key == "dp3_point_cloud":
            arrays["dp3_xyz"] = cloud[:, :3]
            arrays["point_xyz"] = cloud[:, :3]
            arrays["force"] = np.zeros((1, 1), np.float32)
        else:
            arrays["point_xyz"] = cloud[:, :3]
            arrays["dp3_xyz"] = cloud[:, :3]
            arrays["force"] = cloud[:, 3:4]
        return fit_stats(arrays)


def _read(group, key: str, name: str) -> np.ndarray:
    try:
        return np.asarray(group[key][...])
    except KeyError:
        raise ValueError(f"training set {name}: array '{key}': missing") from None


def load_training_set(path: str | Path, config: PolicyConfig) -> TrainingSet:
    """Read what ``config``'s policy needs from the training-set zarr; validate shapes."""
    path = Path(path)
    name = path.name
    try:
        root = zarr.open_group(str(path), mode="r")
    except Exception as exc:  # noqa: BLE001 - zarr raises several kinds
        raise ValueError(f"training set {name}: store {path}: expected a zarr group ({type(exc).__name__})") from None
    attrs = dict(root.attrs)
    verify_store(path, f"training set {name}", attrs)  # a lost chunk is an error, not zeros
    arms = int(attrs.get("arms", config.arms))
    n_camera = int(attrs.get("n_camera", config.n_camera))
    if arms != config.arms:
        raise ValueError(f"training set {name}: attribute 'arms': expected {config.arms}, got {arms}")
    if n_camera != config.n_camera:
        raise ValueError(f"training set {name}: attribute 'n_camera': expected {config.n_camera}, got {n_camera}")
    ends = _read(root, "meta/episode_ends", name).astype(np.int64)
    state = _read(root, "data/state", name).astype(np.float32)
    action = _read(root, "data/action", name).astype(np.float32)
    cloud = _read(root, f"data/{config.cloud_key}", name).astype(np.float32)
    T = state.shape[0]
    if ends.ndim != 1 or ends.size == 0 or np.any(np.diff(ends) <= 0) or ends[0] <= 0 or ends[-1] != T:
        raise ValueError(f"training set {name}: array 'meta/episode_ends': expected increasing ends finishing at T={T}")
    for key, arr, shape in (("data/state", state, (T, config.state_dim)),
                            ("data/action", action, (T, config.action_dim)),
                            (f"data/{config.cloud_key}", cloud, (T, config.n_points, config.point_channels))):
        if arr.shape != shape:
            raise ValueError(f"training set {name}: array '{key}': expected shape {shape}, got {arr.shape}")
    target = mask = None
    if config.use_attention:
        tkey, mkey = TARGET_KEYS[config.target_source]
        target = _read(root, f"data/{tkey}", name).astype(np.float32)
        mask = _read(root, f"data/{mkey}", name).astype(bool)
        if target.shape != (T, arms, n_camera):
            raise ValueError(f"training set {name}: array 'data/{tkey}': expected shape {(T, arms, n_camera)}, got "
                             f"{target.shape}")
        if mask.shape != (T, arms):
            raise ValueError(f"training set {name}: array 'data/{mkey}': expected shape {(T, arms)}, got {mask.shape}")
    obj = None
    if config.oracle_object:
        try:
            obj = np.asarray(root["data/object_position"][...], dtype=np.float32)
        except KeyError:
            raise ValueError(f"training set {name}: array 'data/object_position': missing (policy {config.name} "
                             f"needs the simulator's object truth; recorded data has none)") from None
        if obj.shape != (T, 3):
            raise ValueError(f"training set {name}: array 'data/object_position': expected shape {(T, 3)}, "
                             f"got {obj.shape}")
    return TrainingSet(str(path), arms, n_camera, ends, state, action, config.cloud_key, cloud, target, mask, attrs,
                       obj)


class BatchSampler:
    """Seeded minibatches over windows: epoch k is a permutation drawn from (seed, k)."""

    def __init__(self, data: TrainingSet, config: PolicyConfig, batch_size: int, seed: int):
        self.data = data
        self.config = config
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.windows = window_indices(data.episode_ends, config.horizon, config.n_obs_steps - 1,
                                      config.n_action_steps - 1)
        if len(self.windows) == 0:
            raise ValueError(f"training set {Path(data.path).name}: episodes: expected at least one of "
                             f">= {config.horizon - config.n_action_steps + 1} frames")
        self._perm_cache: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.windows)

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perm_cache:
            self._perm_cache = {epoch: np.random.default_rng([self.seed, epoch]).permutation(len(self.windows))}
        return self._perm_cache[epoch]

    def window_ids(self, step: int) -> np.ndarray:
        """Window ids of minibatch ``step`` (a pure function of seed and step)."""
        n = len(self.windows)
        pos = np.arange(step * self.batch_size, (step + 1) * self.batch_size)
        epochs, within = np.divmod(pos, n)
        return np.array([self._perm(int(e))[int(i)] for e, i in zip(epochs, within)], dtype=np.int64)

    def batch(self, step: int, device: torch.device | str = "cpu") -> dict:
        return self.collate(self.window_ids(step), device)

    def collate(self, ids: np.ndarray, device: torch.device | str = "cpu") -> dict:
        c = self.config
        win = self.windows[ids]  # (B, horizon)
        obs_frame = win[:, c.n_obs_steps - 1]  # the single observation step
        d = self.data
        as_t = lambda a, dt=torch.float32: torch.as_tensor(a, dtype=dt).to(device)  # noqa: E731
        batch = {
            "obs": {c.cloud_key: as_t(d.cloud[obs_frame]), "agent_pos": as_t(d.state[obs_frame])},
            "action": as_t(d.action[win]),
        }
        if d.attn_target is not None:
            batch["attn_target"] = as_t(d.attn_target[obs_frame])
            batch["attn_mask"] = as_t(d.attn_mask[obs_frame], torch.bool)
        if d.object_position is not None:
            batch["obs"]["object_position"] = as_t(d.object_position[obs_frame])
        return batch
