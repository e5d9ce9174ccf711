"""A LeRobot v3 copy of raw episodes (issue 10, item 1).

LeRobot v3 (codebase_version ``"v3.0"``) is the layout robot-learning users share on the Hub:

- ``meta/info.json``: fps, totals, path templates and ``features`` ({key: dtype, shape, names});
- ``data/chunk-XXX/file-YYY.parquet``: one row per frame, many episodes per file (one row group
  each), the standard columns ``timestamp`` (float32, ``frame_index / fps``), ``frame_index``,
  ``episode_index``, ``index`` (global frame) and ``task_index`` beside the features;
- ``videos/<key>/chunk-XXX/file-YYY.mp4``: the camera, many episodes per file, one after another;
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode with its frame range
  ``dataset_from_index``/``dataset_to_index`` (exclusive), its data file and, per video, its file
  and ``from_timestamp``/``to_timestamp``;
- ``meta/tasks.parquet`` (task string -> ``task_index``) and ``meta/stats.json``.

What we store (``FEATURES``; docs/data-format.md "LeRobot v3"): state and action, RGB as video
(lossy, ``LeRobotExportConfig``'s codec), and everything the label chain reads losslessly as array
features: depth as uint16 (H, W) in the raw format's units (lossless rather than lerobot PR #3644's
12-bit quantised depth video, because the label targets are computed from depth clouds and must
not change in a round trip), tactile gel depth and force (S, 20, 15) float32, stream validity
(S,) bool, fingertip and palm poses float64, our float64 clock ``tacit.time`` (the standard
``timestamp`` column is float32) and, in simulator episodes, the object truth. LeRobot has no field
for calibrations: intrinsics, extrinsic, depth scale, sensor-to-fingertip and taxel positions of
every episode go to the sidecar ``meta/tacit_calibration.json`` (``SIDECAR``), and the episode's id,
placement, source and other attributes to ``tacit/*`` columns of ``meta/episodes``.

``python -m tacit_pipeline.export.lerobot RAW_DIR_OR_EPISODES... --out OUT`` runs it
(``tacit-lerobot-export``); ``tacit_pipeline.export.lerobot_import`` reads it back.
"""
from __future__ import annotations

import argparse
import fractions
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from tacit_pipeline.common.atomic import atomic_dir_write
from tacit_pipeline.episodes.format import FORMAT_VERSION, JOINTS_PER_ARM, Episode, list_episodes, read_episode

CODEBASE_VERSION = "v3.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
SIDECAR = "meta/tacit_calibration.json"
SIDECAR_FORMAT = "tacit-lerobot-calibration"
SIDECAR_VERSION = 1

# the columns every LeRobot v3 data file has, in LeRobot's dtypes
STANDARD_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
RGB = "rgb"
# mapping role (an Episode attribute) -> LeRobot feature key of our export; the importer's default mapping
FEATURES = {
    RGB: "observation.images.rgb",
    "depth": "observation.depth",
    "tactile_depth": "observation.tactile.depth",
    "tactile_force": "observation.tactile.force",
    "tactile_valid": "observation.tactile.valid",
    "fingertip_poses": "observation.fingertip_poses",
    "palm_pose": "observation.palm_pose",
    "state": "observation.state",
    "action": "action",
    "time": "tacit.time",
    "objects": "tacit.truth.objects",
}
OPTIONAL_ROLES = ("time", "objects", "tactile_valid")  # an import without them: see lerobot_import
CALIBRATION_FIELDS = ("intrinsics", "extrinsic", "depth_scale", "taxel_positions", "sensor_to_fingertip")
# per-episode columns of meta/episodes beyond LeRobot's
TACIT_COLUMNS = ("tacit/episode_id", "tacit/placement", "tacit/source", "tacit/object_names", "tacit/attrs")
ARROW_TYPES = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "uint16": pa.uint16(),
               "uint8": pa.uint8(), "bool": pa.bool_()}


class LeRobotFormatError(ValueError):
    """A LeRobot dataset we cannot export or import; one line naming the dataset, the episode and the field."""


def fault(dataset: str | os.PathLike, episode: int | str | None, what: str, expected: str, got: object) -> str:
    """The one-line message of a bad LeRobot dataset: ``LeRobot dataset <dir>: episode <i>: <field>:
    expected ..., got ...`` (the episode part left out for a dataset-wide field)."""
    where = f"episode {episode}: " if episode is not None else ""
    return f"LeRobot dataset {dataset}: {where}{what}: expected {expected}, got {got}"


@dataclass(frozen=True)
class LeRobotExportConfig:
    """Every value of the export. Defaults follow LeRobot's own writer (file sizes, files per chunk,
    the AV1 RGB encoder with a keyframe every 2 frames for random access); fps comes from the episodes."""

    chunks_size: int = 1000  # files per chunk-XXX directory
    data_files_size_in_mb: float = 100  # a data file takes episodes while their uncompressed bytes stay below this
    video_files_size_in_mb: float = 200  # a video file takes episodes until its encoded bytes reach this
    parquet_compression: str = "zstd"  # depth as uint16 compresses ~3x better than with LeRobot's snappy
    video_codec: str = "libsvtav1"
    pix_fmt: str = "yuv420p"
    crf: int = 30
    gop: int = 2  # frames between keyframes
    stats_sample_rows: int = 10_000  # rows per episode and feature kept for the stats' quantiles
    image_stats_frames: int = 50  # frames per episode the RGB and depth statistics sample (LeRobot samples images)
    image_stats_size: int = 150  # ... at a pixel stride that brings the longer side to at most this (LeRobot's 150)
    quantiles: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
    robot_type: str = "tacit_fr3_leap"  # info.json robot_type
    episode_task: dict[str, str] = field(default_factory=dict)  # raw task -> LeRobot task string (default: as is)


def joint_names(arms: int) -> list[str]:
    return [f"arm{a}_joint{j:02d}" for a in range(arms) for j in range(JOINTS_PER_ARM)]


def sensor_names(sensed: list[list[str]]) -> list[str]:
    return [f"arm{a}_{name}" for a, names in enumerate(sensed) for name in names]


def episode_features(ep: Episode, config: LeRobotExportConfig = LeRobotExportConfig()) -> dict[str, dict]:
    """The ``features`` of ``meta/info.json`` for episodes shaped like ``ep`` (standard columns first)."""
    T, H, W = ep.depth.shape
    S, F = ep.tactile_depth.shape[1], ep.fingertip_poses.shape[1]
    feats = {
        FEATURES[RGB]: {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"]},
        FEATURES["depth"]: {"dtype": "uint16", "shape": [H, W], "names": ["height", "width"],
                            "info": {"unit": f"depth_scale metres per unit, per episode in {SIDECAR}",
                                     "no_return": 0, "is_depth_map": False}},
        FEATURES["tactile_depth"]: {"dtype": "float32", "shape": [S, *ep.tactile_depth.shape[2:]],
                                    "names": ["sensor", "row", "column"], "info": {"unit": "m"}},
        FEATURES["tactile_force"]: {"dtype": "float32", "shape": [S, *ep.tactile_force.shape[2:]],
                                    "names": ["sensor", "row", "column"], "info": {"unit": "N"}},
        FEATURES["tactile_valid"]: {"dtype": "bool", "shape": [S], "names": sensor_names(ep.sensed)},
        FEATURES["fingertip_poses"]: {"dtype": "float64", "shape": [F, 4, 4], "names": ["fingertip", "row", "column"],
                                      "info": {"frame": "robot base", "order": "fingertips, arm-major"}},
        FEATURES["palm_pose"]: {"dtype": "float64", "shape": [ep.arms, 4, 4], "names": ["arm", "row", "column"],
                                "info": {"frame": "robot base"}},
        FEATURES["state"]: {"dtype": "float32", "shape": [JOINTS_PER_ARM * ep.arms], "names": joint_names(ep.arms)},
        FEATURES["action"]: {"dtype": "float32", "shape": [JOINTS_PER_ARM * ep.arms], "names": joint_names(ep.arms)},
        FEATURES["time"]: {"dtype": "float64", "shape": [1], "names": None, "info": {"unit": "s"}},
    }
    if ep.objects is not None:
        feats[FEATURES["objects"]] = {"dtype": "float64", "shape": list(ep.objects.shape[1:]),
                                      "names": ["object", "position_quaternion_wxyz"]}
    return {**STANDARD_FEATURES, **feats}


def feature_role(key: str) -> str:
    return next(role for role, k in FEATURES.items() if k == key)


# ---------------------------------------------------------------- arrow columns


def arrow_column(values: np.ndarray, shape: list[int], dtype: str) -> pa.Array:
    """(T, *shape) values as the Arrow column LeRobot's writer produces (Hugging Face ``datasets``
    storage): a scalar for shape (1,), a fixed-size list for 1-D shapes, nested lists for more."""
    values = np.ascontiguousarray(np.asarray(values))
    arr = pa.array(values.reshape(-1), type=ARROW_TYPES[dtype])
    if list(shape) == [1]:
        return arr
    if len(shape) == 1:
        return pa.FixedSizeListArray.from_arrays(arr, int(shape[0]))
    for n in reversed(shape):
        count = len(arr) // n
        arr = pa.ListArray.from_arrays(pa.array(np.arange(0, count * n + 1, n, dtype=np.int32)), arr)
    return arr


def hf_feature(ft: dict) -> dict:
    """The Hugging Face ``datasets`` feature of one LeRobot feature (schema metadata, so that
    ``datasets`` reads the columns with the types LeRobot's own files carry)."""
    shape, dtype = list(ft["shape"]), ft["dtype"]
    if shape == [1]:
        return {"dtype": dtype, "_type": "Value"}
    if len(shape) == 1:
        return {"feature": {"dtype": dtype, "_type": "Value"}, "length": shape[0], "_type": "Sequence"}
    return {"shape": shape, "dtype": dtype, "_type": f"Array{len(shape)}D"}


def data_schema(features: dict[str, dict]) -> pa.Schema:
    cols = {k: ft for k, ft in features.items() if ft["dtype"] != "video"}
    fields = []
    for key, ft in cols.items():
        shape, typ = list(ft["shape"]), ARROW_TYPES[ft["dtype"]]
        if len(shape) == 1 and shape != [1]:
            typ = pa.list_(typ, shape[0])
        elif len(shape) > 1:
            for _ in shape:
                typ = pa.list_(typ)
        fields.append(pa.field(key, typ))
    hf = {"info": {"features": {k: hf_feature(ft) for k, ft in cols.items()}}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(hf)})


def episode_table(ep: Episode, episode_index: int, index_from: int, task_index: int,
                  features: dict[str, dict]) -> pa.Table:
    """The data rows of one episode, columns in ``features`` order (videos excluded)."""
    T = ep.n_frames
    frame_index = np.arange(T, dtype=np.int64)
    standard = {
        "timestamp": (frame_index / float(ep.fps)).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.full(T, episode_index, np.int64),
        "index": index_from + frame_index,
        "task_index": np.full(T, task_index, np.int64),
    }
    schema = data_schema(features)
    cols = []
    for f in schema:
        ft = features[f.name]
        values = standard[f.name] if f.name in standard else getattr(ep, feature_role(f.name))
        cols.append(arrow_column(values, ft["shape"], ft["dtype"]))
    return pa.Table.from_arrays(cols, schema=schema)


# ---------------------------------------------------------------- statistics


class RunningStats:
    """LeRobot's ``meta/stats.json`` entry of one feature: min, max, mean, std over every frame,
    quantiles over a deterministic sample of rows, count = frames. ``rows`` turns an episode's
    (T, ...) values into (N, D) rows; ``shape`` is the shape of the stored statistics."""

    def __init__(self, rows, shape: list[int], config: LeRobotExportConfig, scale: float = 1.0):
        self.rows, self.shape, self.config, self.scale = rows, shape, config, scale
        self.frames, self.n = 0, 0
        self.sum = self.sumsq = self.min = self.max = None
        self.sample: list[np.ndarray] = []

    def update(self, values: np.ndarray) -> None:
        r = np.asarray(self.rows(np.asarray(values)), dtype=np.float64) / self.scale
        self.frames += int(values.shape[0])
        self.n += r.shape[0]
        s, sq, lo, hi = r.sum(0), (r * r).sum(0), r.min(0), r.max(0)
        if self.sum is None:
            self.sum, self.sumsq, self.min, self.max = s, sq, lo, hi
        else:
            self.sum, self.sumsq = self.sum + s, self.sumsq + sq
            self.min, self.max = np.minimum(self.min, lo), np.maximum(self.max, hi)
        keep = np.unique(np.linspace(0, r.shape[0] - 1, min(r.shape[0], self.config.stats_sample_rows)).astype(int))
        self.sample.append(r[keep])

    def result(self) -> dict[str, list]:
        mean = self.sum / self.n
        std = np.sqrt(np.maximum(self.sumsq / self.n - mean * mean, 0.0))
        out = {"min": self.min, "max": self.max, "mean": mean, "std": std}
        q = np.quantile(np.concatenate(self.sample), self.config.quantiles, axis=0)
        out.update({f"q{round(p * 100):02d}": q[i] for i, p in enumerate(self.config.quantiles)})
        res = {k: np.asarray(v).reshape(self.shape).tolist() for k, v in out.items()}
        res["count"] = [self.frames]
        return res


def image_rows(config: LeRobotExportConfig, channels: int):
    """(N, channels) pixel rows of a sample of an episode's (T, H, W[, C]) images: at most
    ``image_stats_frames`` evenly spaced frames, every k-th row and column (longer side <= ``image_stats_size``)."""
    def rows(v: np.ndarray) -> np.ndarray:
        T, H, W = v.shape[:3]
        frames = np.unique(np.linspace(0, T - 1, min(T, config.image_stats_frames)).astype(int))
        step = max(1, -(-max(H, W) // config.image_stats_size))
        return v[frames, ::step, ::step].reshape(-1, channels)

    return rows


def feature_stats(features: dict[str, dict], config: LeRobotExportConfig) -> dict[str, RunningStats]:
    """One accumulator per feature, reduced as LeRobot reduces it: per element over every frame for
    arrays; per channel over sampled frames and pixels for the video (scaled to [0, 1]); the depth
    image over sampled pixels too, as one channel (shape (1,)): LeRobot's per-element reduction of an
    array feature would store 10 statistics of every pixel."""
    out = {}
    for key, ft in features.items():
        shape = list(ft["shape"])
        if ft["dtype"] == "video":
            out[key] = RunningStats(image_rows(config, shape[-1]), [shape[-1], 1, 1], config, 255.0)
        elif key == FEATURES["depth"]:
            out[key] = RunningStats(image_rows(config, 1), [1], config)
        else:
            out[key] = RunningStats(lambda v: v.reshape(v.shape[0], -1), shape, config)
    return out


# ---------------------------------------------------------------- video


class VideoFile:
    """One mp4 of a camera feature: episodes appended one after another, frame k at pts k / fps."""

    def __init__(self, path: Path, fps: int, width: int, height: int, config: LeRobotExportConfig):
        import av  # PyAV: ffmpeg's encoders and the mp4 muxer

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its banner on stderr unless told errors only
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.fps, self.frames, self.bytes = path, fps, 0, 0
        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream(config.video_codec, rate=fps)
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, config.pix_fmt
        self.stream.time_base = fractions.Fraction(1, fps)
        self.stream.options = {"crf": str(config.crf), "g": str(config.gop)}
        self._av = av

    def _mux(self, packets) -> None:
        for p in packets:
            self.bytes += p.size
            self.container.mux(p)

    def add(self, rgb: np.ndarray) -> tuple[float, float]:
        """Append (T, H, W, 3) uint8 frames; returns the episode's (from_timestamp, to_timestamp)."""
        start = self.frames
        for frame in rgb:
            vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            vf.pts = self.frames
            self.frames += 1
            self._mux(self.stream.encode(vf))
        return start / self.fps, self.frames / self.fps

    def close(self) -> dict:
        """Flush and close; returns the ``video.*`` info of the stream as written."""
        self._mux(self.stream.encode())
        self.container.close()
        with self._av.open(str(self.path)) as c:
            s = c.streams.video[0]
            return {"video.height": s.height, "video.width": s.width,
                    "video.codec": s.codec_context.codec.canonical_name, "video.pix_fmt": s.pix_fmt,
                    "video.fps": self.fps, "video.channels": 3}


# ---------------------------------------------------------------- export


def next_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    """LeRobot's file numbering: files 0..chunks_size-1 in a chunk, then the next chunk."""
    file += 1
    return (chunk + 1, 0) if file >= chunks_size else (chunk, file)


def calibration_record(ep: Episode, episode_index: int) -> dict:
    """The sidecar entry of one episode: every calibration of docs/data-format.md, as JSON numbers
    (Python writes the shortest repr that reads back to the same float64)."""
    return {
        "episode_index": episode_index,
        "episode_id": ep.episode_id,
        "arms": int(ep.arms),
        "fingertips": [list(f) for f in ep.fingertips],
        "sensed": [list(s) for s in ep.sensed],
        "intrinsics": np.asarray(ep.intrinsics, np.float64).tolist(),
        "extrinsic": np.asarray(ep.extrinsic, np.float64).tolist(),
        "depth_scale": float(ep.depth_scale),
        "taxel_positions": np.asarray(ep.taxel_positions, np.float64).tolist(),
        "sensor_to_fingertip": np.asarray(ep.sensor_to_fingertip, np.float64).tolist(),
    }


def _shape_faults(ep: Episode, features: dict[str, dict]) -> list[str]:
    out = []
    for key, ft in features.items():
        if key in STANDARD_FEATURES:
            continue
        role = feature_role(key)
        value = getattr(ep, role)
        if value is None:
            out.append(f"field '{key}': expected an array like the first episode's, got none")
            continue
        want = list(ft["shape"]) if ft["shape"] != [1] else []
        if list(value.shape[1:]) != want or value.shape[0] != ep.n_frames:
            out.append(f"field '{key}': expected shape ({ep.n_frames}, {', '.join(map(str, want))}) as the "
                       f"first episode's, got {tuple(value.shape)}")
    if ep.objects is not None and FEATURES["objects"] not in features:
        out.append(f"field '{FEATURES['objects']}': expected none (the first episode has no object truth), got "
                   f"{tuple(ep.objects.shape)}")
    return out


def export_lerobot(episodes: list[str | os.PathLike], out: str | os.PathLike,
                   config: LeRobotExportConfig = LeRobotExportConfig()) -> Path:
    """Write the LeRobot v3 dataset of raw ``episodes`` (store paths, in order) at ``out``,
    atomically (an earlier dataset at ``out`` is replaced only once the new one is complete)."""
    paths = [Path(p) for p in episodes]
    out = Path(out)
    if not paths:
        raise LeRobotFormatError(fault(out, None, "episodes", "at least one raw episode", "none"))
    first = read_episode(paths[0])
    fps = float(first.fps)
    if not fps.is_integer():
        raise LeRobotFormatError(fault(out, 0, "fps", "an integer frame rate (info.json fps is an int)", fps))
    fps_i = int(fps)
    features = episode_features(first, config)
    _, H, W = first.depth.shape
    if H % 2 or W % 2:
        raise LeRobotFormatError(fault(out, 0, f"field '{FEATURES[RGB]}'", f"an even image size for {config.pix_fmt}",
                                       f"{W}x{H}"))
    rgb_key = FEATURES[RGB]

    def _write(tmp: Path) -> None:
        tasks: dict[str, int] = {}
        stats = feature_stats(features, config)
        rows: list[dict] = []
        calibrations: list[dict] = []
        schema = data_schema(features)
        data_cf, data_bytes, writer = (0, 0), 0, None
        video_cf, video, video_info = (0, 0), None, None
        total = 0
        try:
            for i, p in enumerate(paths):
                ep = first if i == 0 else read_episode(p)
                bad = _shape_faults(ep, features)
                if float(ep.fps) != fps:
                    bad.append(f"fps: expected {fps:g} as the first episode's, got {ep.fps:g}")
                if bad:
                    raise LeRobotFormatError(f"LeRobot dataset {out}: episode {i} ({ep.episode_id}): {bad[0]}")
                task = config.episode_task.get(ep.task, ep.task)
                task_index = tasks.setdefault(task, len(tasks))
                table = episode_table(ep, i, total, task_index, features)
                if writer is not None and data_bytes + table.nbytes > config.data_files_size_in_mb * 2**20:
                    writer.close()
                    writer, data_cf, data_bytes = None, next_file(*data_cf, config.chunks_size), 0
                if writer is None:
                    path = tmp / DATA_PATH.format(chunk_index=data_cf[0], file_index=data_cf[1])
                    path.parent.mkdir(parents=True, exist_ok=True)
                    writer = pq.ParquetWriter(str(path), schema, compression=config.parquet_compression)
                writer.write_table(table)  # one row group per episode
                data_bytes += table.nbytes
                if video is not None and video.bytes >= config.video_files_size_in_mb * 2**20:
                    video_info = video.close()
                    video, video_cf = None, next_file(*video_cf, config.chunks_size)
                if video is None:
                    path = tmp / VIDEO_PATH.format(video_key=rgb_key, chunk_index=video_cf[0], file_index=video_cf[1])
                    video = VideoFile(path, fps_i, W, H, config)
                ts_from, ts_to = video.add(ep.rgb)
                for key, acc in stats.items():
                    if key in STANDARD_FEATURES:
                        col = table.column(key).to_numpy()
                        acc.update(col)
                    else:
                        acc.update(getattr(ep, feature_role(key)))
                rows.append({
                    "episode_index": i, "tasks": [task], "length": ep.n_frames,
                    "data/chunk_index": data_cf[0], "data/file_index": data_cf[1],
                    "dataset_from_index": total, "dataset_to_index": total + ep.n_frames,
                    f"videos/{rgb_key}/chunk_index": video_cf[0], f"videos/{rgb_key}/file_index": video_cf[1],
                    f"videos/{rgb_key}/from_timestamp": ts_from, f"videos/{rgb_key}/to_timestamp": ts_to,
                    "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                    "tacit/episode_id": ep.episode_id, "tacit/placement": int(ep.placement),
                    "tacit/source": ep.source, "tacit/object_names": list(ep.object_names),
                    "tacit/attrs": json.dumps(dict(ep.attrs), sort_keys=True),
                })
                calibrations.append(calibration_record(ep, i))
                total += ep.n_frames
        except BaseException:
            if video is not None:
                video.close()  # flushed and closed: the temporary directory goes, the handle with it
            raise
        finally:
            if writer is not None:
                writer.close()
        video_info = video.close() if video is not None else video_info
        feats = json.loads(json.dumps(features))
        feats[rgb_key]["info"] = {**video_info, "video.g": config.gop, "video.crf": config.crf,
                                  "has_audio": False, "is_depth_map": False}
        _write_meta(tmp, feats, rows, tasks, stats, calibrations, fps_i, total, config)

    return atomic_dir_write(out, _write)


def _episodes_table(rows: list[dict]) -> pa.Table:
    types = {"tasks": pa.list_(pa.string()), "tacit/object_names": pa.list_(pa.string()),
             "tacit/episode_id": pa.string(), "tacit/source": pa.string(), "tacit/attrs": pa.string()}
    cols = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        typ = types.get(key, pa.float64() if key.endswith("_timestamp") else pa.int64())
        cols[key] = pa.array(values, type=typ)
    return pa.table(cols)


def _write_meta(tmp: Path, features: dict, rows: list[dict], tasks: dict[str, int], stats: dict[str, RunningStats],
                calibrations: list[dict], fps: int, total: int, config: LeRobotExportConfig) -> None:
    meta = tmp / "meta"
    ep_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_episodes_table(rows), str(ep_path), compression=config.parquet_compression)
    # LeRobot reads the tasks with pandas, the task string as the index
    pd.DataFrame({"task_index": list(tasks.values())}, index=pd.Index(list(tasks), name="task")).to_parquet(
        meta / "tasks.parquet")
    (meta / "stats.json").write_text(json.dumps({k: s.result() for k, s in stats.items()}, indent=1))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": config.robot_type, "fps": fps,
        "total_episodes": len(rows), "total_frames": total, "total_tasks": len(tasks),
        "chunks_size": config.chunks_size, "data_files_size_in_mb": config.data_files_size_in_mb,
        "video_files_size_in_mb": config.video_files_size_in_mb,
        "data_path": DATA_PATH, "video_path": VIDEO_PATH, "splits": {"train": f"0:{len(rows)}"},
        "features": features,
    }
    (meta / "info.json").write_text(json.dumps(info, indent=1))
    sidecar = {
        "format": SIDECAR_FORMAT, "version": SIDECAR_VERSION, "raw_format_version": FORMAT_VERSION,
        "features": dict(FEATURES), "episodes": calibrations,
    }
    (tmp / SIDECAR).write_text(json.dumps(sidecar, indent=1))


def features_markdown(features: dict[str, dict]) -> str:
    """The ``features`` of info.json as a markdown table (key, dtype, shape)."""
    lines = ["| feature | dtype | shape |", "|---|---|---|"]
    lines += [f"| `{k}` | {ft['dtype']} | {tuple(ft['shape'])} |" for k, ft in features.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from tacit_pipeline.episodes.validate import gate_episodes

    ap = argparse.ArgumentParser(description="Write a LeRobot v3 dataset of raw TACIT episodes.")
    ap.add_argument("paths", nargs="+", help="raw dataset roots or <episode>.zarr stores")
    ap.add_argument("--out", required=True, help="the LeRobot dataset directory to write")
    args = ap.parse_args(argv)
    stores = [p for root in map(Path, args.paths) for p in ([root] if root.name.endswith(".zarr")
                                                              else list_episodes(root))]
    gate = gate_episodes(stores)
    for line in gate.fault_lines():
        print(line)
    if gate.rejected or not stores:
        print(f"refused: {len(gate.rejected)} of {len(stores)} episodes invalid" if stores else "no episodes found")
        return 1
    out = export_lerobot(gate.passed, args.out)
    info = json.loads((out / INFO_PATH).read_text())
    print(f"LeRobot {CODEBASE_VERSION} dataset: {out} ({info['total_episodes']} episodes, "
          f"{info['total_frames']} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
