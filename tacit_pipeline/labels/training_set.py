"""Training set (DP3 / diffusion_policy replay-buffer layout) and the per-episode label store.

Training set (docs/INTERFACES.md), one zarr v3 group:
``data/<key>`` concatenated over time, ``meta/episode_ends`` (E,) int64, root attributes
``n_camera``, ``arms``, ``task``, ``fps``, ``episode_ids``, ``observation`` (the
``observation.observation_record`` the labels were built with) plus the caller's ``meta``.
Label store: one subgroup per episode holding every array of ``EpisodeLabels``; root
attribute ``observation`` as in the training set. ``read_observation_record`` reads it from
either store (the policy side reads the training set with ``policies.dataset``).

Both are written atomically (``format.atomic_dir_write``), chunked along time, and are
byte-for-byte identical for identical inputs. Every chunk is checksummed (zstd content
checksum + CRC-32C codec) and listed in the root attribute ``chunk_manifest``; the readers
refuse a store with a missing or truncated chunk, naming the array and the frames.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from tacit_pipeline.common.atomic import ensure_dir_store
from tacit_pipeline.common.integrity import ARRAY_CONFIG, checksum_compressors, verify_store, write_manifest
from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.contact import ContactEvent
from tacit_pipeline.labels.observation import EpisodeLabels

TRAINING_SET_FORMAT = "tacit-training-set"
LABELS_FORMAT = "tacit-labels"
CHUNK_FRAMES = 100  # frames per chunk along time (>= 50: zarr v3 is slow with tiny chunks)

DATA_KEYS = (
    "point_cloud", "dp3_point_cloud", "state", "action",
    "tacit_target", "tacit_mask", "contact_target", "contact_mask",
)
# Simulator truth, written only when every episode carries it (source "sim"); read by nothing but the
# oracle-conditioning diagnostic (policy tacit_oracle). Labels never use it (docs/data-format.md).
TRUTH_KEY = "object_position"
# EpisodeLabels array fields kept in the label store (events are stored per hand)
_LABEL_ARRAYS = tuple(
    f.name for f in dataclasses.fields(EpisodeLabels)
    if f.name not in ("episode_id", "task", "fps", "arms", "n_frames", "events", "onset_centroids")
)
_PER_HAND_TIME = {"valid", "counts", "area", "selected", "centroids", "index", "lead", "kappa", "tacit_mask",
                  "tacit_target", "aligned_peak", "contact_mask", "contact_target", "contact_index"}


def _time_axis(name: str) -> int | None:
    """Frame axis of a label-store array (per-hand arrays are (arms, T, ...))."""
    return 1 if name in _PER_HAND_TIME else (None if name == "low_peak_count" else 0)


def _put(group, name: str, value: np.ndarray, time_axis: int | None, chunk_frames: int) -> None:
    value = np.ascontiguousarray(value)
    chunks = [max(1, s) for s in value.shape]
    if time_axis is not None and value.ndim:
        chunks[time_axis] = max(1, min(chunk_frames, value.shape[time_axis]))
    z = group.create_array(name, shape=value.shape, dtype=value.dtype, chunks=tuple(chunks),
                           compressors=checksum_compressors(), config=ARRAY_CONFIG)
    if value.size:
        z[...] = value


def _episode_arrays(lb: EpisodeLabels, ep: fmt.Episode | None) -> dict[str, np.ndarray]:
    state = lb.agent_pos if ep is None else np.asarray(ep.state, dtype=np.float32)
    action = lb.action if ep is None else np.asarray(ep.action, dtype=np.float32)
    if state.shape[0] != lb.n_frames or action.shape[0] != lb.n_frames:
        raise ValueError(
            f"episode {lb.episode_id}: fields 'robot/state'/'robot/action': expected {lb.n_frames} frames, "
            f"got {state.shape[0]} and {action.shape[0]}"
        )
    return {
        "point_cloud": lb.point_cloud.astype(np.float32),
        "dp3_point_cloud": lb.dp3_points.astype(np.float32),
        "state": state.astype(np.float32),
        "action": action.astype(np.float32),
        "tacit_target": np.moveaxis(lb.tacit_target, 0, 1).astype(np.float32),
        "tacit_mask": np.moveaxis(lb.tacit_mask, 0, 1).astype(bool),
        "contact_target": np.moveaxis(lb.contact_target, 0, 1).astype(np.float32),
        "contact_mask": np.moveaxis(lb.contact_mask, 0, 1).astype(bool),
    }


def write_training_set(
    path: str | os.PathLike,
    labels: list[EpisodeLabels],
    episodes: list[fmt.Episode] | None = None,
    meta: dict[str, Any] | None = None,
    chunk_frames: int = CHUNK_FRAMES,
    observation: dict | None = None,
    object_positions: list[np.ndarray] | None = None,
) -> Path:
    """Write the replay-buffer training set (docs/INTERFACES.md) atomically; returns the path.

    ``episodes`` (same order as ``labels``) supply state and action when given (otherwise the
    copies in ``labels``). Apply ``observation.balance_contact_budget`` first for the
    TACIT-contact budget. ``meta`` adds JSON root attributes; ``observation`` is the
    ``observation_record`` of the labels (stored as attribute ``observation``). ``object_positions``
    (one (T, 3) array per episode, simulator truth) adds ``data/object_position`` for the oracle
    diagnostic; by default it comes from ``episodes`` when every one carries ``truth/objects``.
    """
    if object_positions is None and episodes is not None and all(
            e.objects is not None and len(e.objects) for e in episodes):
        object_positions = [np.asarray(e.objects[:, 0, :3], dtype=np.float32) for e in episodes]
    if object_positions is not None:
        if len(object_positions) != len(labels) or any(
                np.shape(o) != (lb.n_frames, 3) for o, lb in zip(object_positions, labels)):
            raise ValueError("training set: field 'object_positions': expected one (T, 3) array per episode")
    if not labels:
        raise ValueError("training set: expected at least one episode's labels, got none")
    if episodes is not None and [e.episode_id for e in episodes] != [lb.episode_id for lb in labels]:
        raise ValueError("training set: field 'episodes': expected the episodes of 'labels' in the same order")
    first = labels[0]
    for lb in labels:
        if lb.arms != first.arms or lb.camera_points.shape[1] != first.camera_points.shape[1]:
            raise ValueError(f"episode {lb.episode_id}: expected arms {first.arms} and n_camera "
                             f"{first.camera_points.shape[1]}")
    ends = np.cumsum([lb.n_frames for lb in labels]).astype(np.int64)
    sample = _episode_arrays(first, None if episodes is None else episodes[0])
    attrs = {
        "format": TRAINING_SET_FORMAT,
        "n_camera": int(first.camera_points.shape[1]),
        "arms": int(first.arms),
        "task": str(first.task),
        "fps": float(first.fps),
        "episode_ids": [lb.episode_id for lb in labels],
    }
    if observation is not None:
        attrs["observation"] = observation
    attrs.update(meta or {})

    def _write(tmp: Path) -> None:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        root.attrs.update(attrs)
        data = root.create_group("data")
        total = int(ends[-1])
        arrays = {}
        for key in DATA_KEYS:  # preallocated, filled one episode at a time (bounded memory)
            shape = (total,) + sample[key].shape[1:]
            chunks = (max(1, min(chunk_frames, total)),) + tuple(max(1, n) for n in shape[1:])
            arrays[key] = data.create_array(key, shape=shape, dtype=sample[key].dtype, chunks=chunks,
                                            compressors=checksum_compressors(), config=ARRAY_CONFIG)
        start = 0
        for i, lb in enumerate(labels):
            values = _episode_arrays(lb, None if episodes is None else episodes[i])
            for key in DATA_KEYS:
                if values[key].shape[1:] != arrays[key].shape[1:]:
                    raise ValueError(
                        f"episode {lb.episode_id}: field 'data/{key}': expected per-frame shape "
                        f"{arrays[key].shape[1:]}, got {values[key].shape[1:]}"
                    )
                arrays[key][start : start + lb.n_frames] = values[key]
            start += lb.n_frames
        if object_positions is not None:
            truth = np.concatenate([np.asarray(o, dtype=np.float32) for o in object_positions])
            _put(data, TRUTH_KEY, truth, 0, chunk_frames)
        _put(root.create_group("meta"), "episode_ends", ends, None, chunk_frames)
        keys = DATA_KEYS + ((TRUTH_KEY,) if object_positions is not None else ())
        write_manifest(tmp, {f"data/{key}": 0 for key in keys})

    return fmt.atomic_dir_write(Path(path), _write)


def read_object_truth(episode_paths: list, episode_ids: list[str]) -> list[np.ndarray] | None:
    """Row 0 of ``truth/objects`` (T, 3) of each episode in ``episode_ids`` order, read from the
    raw episode stores (simulator truth, never a label input); None when any episode lacks it."""
    by_id = {Path(p).name.removesuffix(".zarr"): Path(p) for p in episode_paths}
    out = []
    for eid in episode_ids:
        if eid not in by_id:
            return None
        ep = fmt.read_episode(by_id[eid], arrays={"truth/objects"})
        if ep.objects is None or not len(ep.objects):
            return None
        out.append(np.asarray(ep.objects[:, 0, :3], dtype=np.float32))
    return out


def read_observation_record(path: str | os.PathLike) -> dict | None:
    """The ``observation`` attribute (an ``observation_record``) of a label store or a
    training set; None for stores written before it was recorded."""
    root = zarr.open_group(str(ensure_dir_store(path)), mode="r")
    fmt_name = root.attrs.get("format")
    if fmt_name not in (TRAINING_SET_FORMAT, LABELS_FORMAT):
        raise ValueError(f"store {path}: attribute 'format': expected {TRAINING_SET_FORMAT!r} or {LABELS_FORMAT!r}, "
                         f"got {fmt_name!r}")
    record = root.attrs.get("observation")
    return dict(record) if record is not None else None


def write_labels_store(path: str | os.PathLike, labels: list[EpisodeLabels], chunk_frames: int = CHUNK_FRAMES,
                       observation: dict | None = None, attrs: dict | None = None) -> Path:
    """Per-episode label arrays (for notebooks) in one zarr v3 group, atomically; one
    subgroup per episode id with every ``EpisodeLabels`` array, events as ``events_h<k>``
    (E, 2) int64 [start, stop) and ``onset_centroids_h<k>`` (E, 3); ``observation`` (the
    ``observation_record`` the labels were built with) as root attribute ``observation``; ``attrs``
    (JSON-ready) are further root attributes (e.g. the raw stores the labels were built from)."""
    ids = [lb.episode_id for lb in labels]
    if len(set(ids)) != len(ids):
        raise ValueError("label store: field 'episode_id': expected unique ids, got duplicates")

    def _write(tmp: Path) -> None:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        root.attrs.update({**(attrs or {}), "format": LABELS_FORMAT, "episode_ids": ids})
        if observation is not None:
            root.attrs["observation"] = observation
        for lb in labels:
            g = root.create_group(lb.episode_id)
            g.attrs.update({"episode_id": lb.episode_id, "task": lb.task, "fps": float(lb.fps), "arms": int(lb.arms),
                            "n_frames": int(lb.n_frames)})
            for name in _LABEL_ARRAYS:
                _put(g, name, np.asarray(getattr(lb, name)), _time_axis(name), chunk_frames)
            for arm in range(lb.arms):
                ev = np.asarray([[e.start, e.stop] for e in lb.events[arm]], dtype=np.int64).reshape(-1, 2)
                _put(g, f"events_h{arm}", ev, None, chunk_frames)
                _put(g, f"onset_centroids_h{arm}", np.asarray(lb.onset_centroids[arm], dtype=np.float64).reshape(-1, 3),
                     None, chunk_frames)
        write_manifest(tmp, {f"{lb.episode_id}/{name}": _time_axis(name) for lb in labels for name in _LABEL_ARRAYS
                             if _time_axis(name) is not None})

    return fmt.atomic_dir_write(Path(path), _write)


def read_labels_attrs(path: str | os.PathLike) -> dict:
    """The root attributes of a label store (``episode_ids``, ``observation``, the writer's ``attrs``)."""
    root = zarr.open_group(str(ensure_dir_store(path)), mode="r")
    attrs = dict(root.attrs)
    if attrs.get("format") != LABELS_FORMAT:
        raise ValueError(f"label store {path}: attribute 'format': expected {LABELS_FORMAT!r}, got "
                         f"{attrs.get('format')!r}")
    return attrs


def read_labels_store(path: str | os.PathLike) -> list[EpisodeLabels]:
    """The ``EpisodeLabels`` of a label store, in written order."""
    attrs = read_labels_attrs(path)
    root = zarr.open_group(str(ensure_dir_store(path)), mode="r")
    verify_store(path, f"label store {path}", attrs)
    out = []
    for eid in attrs["episode_ids"]:
        g = root[eid]
        a = dict(g.attrs)
        arrays = {name: g[name][...] for name in _LABEL_ARRAYS}
        events = [[ContactEvent(int(s), int(e)) for s, e in g[f"events_h{arm}"][...]] for arm in range(int(a["arms"]))]
        onsets = [g[f"onset_centroids_h{arm}"][...] for arm in range(int(a["arms"]))]
        out.append(EpisodeLabels(episode_id=str(a["episode_id"]), task=str(a["task"]), fps=float(a["fps"]),
                                 arms=int(a["arms"]), n_frames=int(a["n_frames"]), events=events,
                                 onset_centroids=onsets, **arrays))
    return out
