"""A LeRobot v3 copy of raw episodes.

LeRobot v3 (codebase_version ``"v3.0"``) is the layout robot-learning users share on the Hub:

- ``meta/info.json``: fps, totals, path templates and ``features`` ({key: dtype, shape, names});
- ``data/chunk-XXX/file-YYY.parquet``: one row per frame, many episodes per file (one row group
  each), the standard columns ``timestamp`` (float32, ``frame_index / fps``), ``frame_index``,
  ``episode_index``, ``index`` (global frame) and ``task_index`` beside the features;
- ``videos/<key>/chunk-XXX/file-YYY.mp4``: the camera, many episodes per file, one after another;
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode with its frame range
  ``dataset_from_index``/``dataset_to_index`` (exclusive), its data file, per video its file
  and ``from_timestamp``/``to_timestamp``, and its statistics ``stats/<feature>/<stat>``;
- ``meta/tasks.parquet`` (task string -> ``task_index``) and ``meta/stats.json``, the aggregate of
  the episodes' statistics.

The files are those LeRobot's own writer produces, so that its tools (``lerobot-edit-dataset``)
can edit them: N-D features carry Hugging Face ``datasets``' ArrayND extension type (Arrow field
metadata, ``array_extension``; ``datasets`` itself is not needed), and the statistics are
LeRobot's (``episode_stats``, ``aggregate_stats``: the same statistics, names and shapes).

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
# Hugging Face datasets' extension types of N-D features (Array2D ... Array5D), as Arrow field metadata
ARRAY_EXTENSION = "datasets.features.features.Array{ndim}DExtensionType"
MAX_ARRAY_DIMS = 5
EXTENSION_NAME_KEY = b"ARROW:extension:name"
EXTENSION_METADATA_KEY = b"ARROW:extension:metadata"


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
    # per-episode statistics, as LeRobot's compute_stats computes them (its defaults)
    quantiles: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
    quantile_bins: int = 5000  # histogram bins per column that the quantiles are read from
    histogram_pad: float = 1e-10  # each histogram spans [min - pad, max + pad]
    image_samples_min: int = 100  # frames per episode the video statistics sample: all up to this many, ...
    image_samples_power: float = 0.75  # ... else length ** power of them, evenly spaced, ...
    image_samples_max: int = 10_000  # ... and at most this many
    image_downsample_from: int = 300  # a sampled frame whose longer side reaches this many pixels is strided ...
    image_downsample_to: int = 150  # ... by int(longer side / this)
    stats_block_values: int = 1 << 22  # values read at once while the statistics accumulate (bounds memory)
    robot_type: str = "tacit_fr3_leap"  # info.json robot_type
    episode_task: dict[str, str] = field(default_factory=dict)  # raw task -> LeRobot task string (default: as is)


def joint_names(arms: int) -> list[str]:
    return [f"arm{a}_joint{j:02d}" for a in range(arms) for j in range(JOINTS_PER_ARM)]


def sensor_names(sensed: list[list[str]]) -> list[str]:
    return [f"arm{a}_{name}" for a, names in enumerate(sensed) for name in names]


def episode_features(ep: Episode, config: LeRobotExportConfig = LeRobotExportConfig()) -> dict[str, dict]:
    """The ``features`` of ``meta/info.json`` for episodes shaped like ``ep``, LeRobot's standard
    columns last (as its writer orders them, data columns in this order)."""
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
    return {**feats, **STANDARD_FEATURES}


def feature_role(key: str) -> str:
    return next(role for role, k in FEATURES.items() if k == key)


# ---------------------------------------------------------------- arrow columns


def storage_type(ft: dict) -> pa.DataType:
    """The Arrow type of one feature's column as Hugging Face ``datasets`` stores it: a scalar for
    shape (1,), a fixed-size list for 1-D shapes, and for N-D shapes lists of lists (variable-size,
    the storage of ``datasets``' ArrayND extension types)."""
    shape, typ = list(ft["shape"]), ARROW_TYPES[ft["dtype"]]
    if shape == [1]:
        return typ
    if len(shape) == 1:
        return pa.list_(typ, int(shape[0]))
    for _ in shape:
        typ = pa.list_(typ)
    return typ


def array_extension(ft: dict) -> dict[bytes, bytes] | None:
    """The Arrow field metadata that makes an N-D column the ``datasets`` extension type
    ``Array<N>DExtensionType`` (N = 2..5) its writer produces: the extension name, and as extension
    metadata ``datasets``' serialisation, the JSON ``[shape, dtype]``; None for scalar and 1-D features.
    pyarrow writes these keys into the parquet file's Arrow schema, so a reader that has the type
    registered (``import datasets``) reads the column as that type, one without it as the plain lists."""
    shape = [int(n) for n in ft["shape"]]
    if len(shape) < 2:
        return None
    return {EXTENSION_NAME_KEY: ARRAY_EXTENSION.format(ndim=len(shape)).encode(),
            EXTENSION_METADATA_KEY: json.dumps([shape, ft["dtype"]]).encode()}


def arrow_column(values: np.ndarray, shape: list[int], dtype: str) -> pa.Array:
    """(T, *shape) values as the storage array of their column (``storage_type``)."""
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
    """The Hugging Face ``datasets`` (4.x, which LeRobot 0.4 requires) feature of one LeRobot feature,
    as ``datasets`` writes it into the schema's ``huggingface`` metadata: ``Value``, ``List`` with a
    length for 1-D shapes, ``Array<N>D`` for N-D shapes."""
    shape, dtype = [int(n) for n in ft["shape"]], ft["dtype"]
    if shape == [1]:
        return {"dtype": dtype, "_type": "Value"}
    if len(shape) == 1:
        return {"feature": {"dtype": dtype, "_type": "Value"}, "length": shape[0], "_type": "List"}
    return {"shape": shape, "dtype": dtype, "_type": f"Array{len(shape)}D"}


def data_schema(features: dict[str, dict]) -> pa.Schema:
    """The schema of the data files: one field per non-video feature (``storage_type``, N-D fields
    with their ``array_extension`` metadata) and ``datasets``' ``huggingface`` schema metadata."""
    cols = {k: ft for k, ft in features.items() if ft["dtype"] != "video"}
    fields = [pa.field(key, storage_type(ft), metadata=array_extension(ft)) for key, ft in cols.items()]
    hf = {"info": {"features": {k: hf_feature(ft) for k, ft in cols.items()}}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(hf)})


def standard_columns(ep: Episode, episode_index: int, index_from: int, task_index: int) -> dict[str, np.ndarray]:
    """LeRobot's standard columns of one episode as its recorder holds them (``timestamp`` as the
    float64 ``frame_index / fps``; the data file stores it as float32)."""
    frame_index = np.arange(ep.n_frames, dtype=np.int64)
    return {
        "timestamp": frame_index / float(ep.fps),
        "frame_index": frame_index,
        "episode_index": np.full(ep.n_frames, episode_index, np.int64),
        "index": index_from + frame_index,
        "task_index": np.full(ep.n_frames, task_index, np.int64),
    }


def feature_values(ep: Episode, standard: dict[str, np.ndarray], key: str) -> np.ndarray:
    """The (T, ...) values of feature ``key`` of one episode."""
    return standard[key] if key in standard else getattr(ep, feature_role(key))


def episode_table(ep: Episode, standard: dict[str, np.ndarray], features: dict[str, dict]) -> pa.Table:
    """The data rows of one episode, columns in ``features`` order (videos excluded)."""
    schema = data_schema(features)
    cols = []
    for f in schema:
        ft = features[f.name]
        values = np.asarray(feature_values(ep, standard, f.name)).astype(ft["dtype"], copy=False)
        cols.append(arrow_column(values, ft["shape"], ft["dtype"]))
    return pa.Table.from_arrays(cols, schema=schema)


# ---------------------------------------------------------------- statistics


def quantile_name(q: float) -> str:
    """LeRobot's name of quantile ``q``: ``q01`` for 0.01 (``int(q * 100)``, zero-padded)."""
    return f"q{int(q * 100):02d}"


def image_sample_indices(frames: int, config: LeRobotExportConfig) -> np.ndarray:
    """The frames of an episode whose images the statistics read (LeRobot's ``sample_indices``):
    every frame up to ``image_samples_min`` frames, else ``frames ** image_samples_power`` of them
    (between ``image_samples_min`` and ``image_samples_max``), evenly spaced, first and last included."""
    low = min(config.image_samples_min, frames)
    n = max(low, min(int(frames**config.image_samples_power), config.image_samples_max))
    return np.round(np.linspace(0, frames - 1, n)).astype(int)


def image_stride(height: int, width: int, config: LeRobotExportConfig) -> int:
    """The pixel stride of a sampled image (LeRobot's ``auto_downsample_height_width``): 1 below
    ``image_downsample_from`` pixels on the longer side, else int(longer side / ``image_downsample_to``)."""
    if max(width, height) < config.image_downsample_from:
        return 1
    return int((width if width > height else height) / config.image_downsample_to)


def stat_rows(values: np.ndarray, ft: dict, config: LeRobotExportConfig) -> tuple[np.ndarray, int]:
    """(rows (N, D), count) of one episode's feature as LeRobot's ``compute_episode_stats`` reduces
    it: a video's sampled frames (``image_sample_indices``, strided by ``image_stride``) give one row
    per pixel and a column per channel, count the sampled frames; an array feature of shape
    (..., D) gives every element but its last axis as a row (D columns; scalars one), count the frames."""
    values = np.asarray(values)
    if ft["dtype"] in ("video", "image"):
        idx = image_sample_indices(len(values), config)
        k = image_stride(values.shape[1], values.shape[2], config)
        frames = values[idx][:, ::k, ::k]
        return frames.reshape(-1, frames.shape[-1]), len(idx)
    return values.reshape(-1, 1 if values.ndim == 1 else values.shape[-1]), int(values.shape[0])


def histogram_quantile(hist: np.ndarray, edges: np.ndarray, target: float) -> float:
    """The value below which ``target`` of the histogram's counts lie, linear within its bin
    (LeRobot's ``RunningQuantileStats._compute_single_quantile``)."""
    cumsum = np.cumsum(hist)
    idx = int(np.searchsorted(cumsum, target))
    if idx == 0:
        return float(edges[0])
    if idx >= len(cumsum):
        return float(edges[-1])
    before = cumsum[idx - 1]
    in_bin = cumsum[idx] - before
    if in_bin == 0:
        return float(edges[idx])
    return float(edges[idx] + (target - before) / in_bin * (edges[idx + 1] - edges[idx]))


def histogram_bins(edges: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The bin of each value among ``edges`` as np.histogram bins them (LeRobot's histograms): bin j
    holds edges[j] <= x < edges[j + 1], the last bin its right edge too; -1 outside."""
    bins = len(edges) - 1
    j = np.searchsorted(edges, values, side="right") - 1
    j = np.where(j == bins, np.where(values == edges[-1], bins - 1, -1), j)
    return j


def _integer_counts(rows: np.ndarray, blocks: list[slice], lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """Per column, how often each value lo..hi occurs (integer or bool rows)."""
    lo64, hi64 = lo.astype(np.int64), hi.astype(np.int64)
    counts = [np.zeros(int(h - lo) + 1, np.int64) for lo, h in zip(lo64, hi64)]
    for b in blocks:
        block = rows[b]
        for i, c in enumerate(counts):
            c += np.bincount(block[:, i].astype(np.int64) - lo64[i], minlength=len(c))
    return counts


def column_stats(rows: np.ndarray, count: int, config: LeRobotExportConfig) -> dict[str, np.ndarray]:
    """One feature's statistics over ``rows`` (N, D), per column, as LeRobot's ``get_feature_stats``
    on one batch: ``min`` and ``max`` (in the rows' dtype), ``mean`` and ``std`` (population),
    ``count`` (``[count]``), and each quantile read from a histogram of ``quantile_bins`` equal bins
    over [min - ``histogram_pad``, max + ``histogram_pad``] (``histogram_bins``, ``histogram_quantile``).
    Mean and std are float64 (LeRobot squares the rows in their own dtype, which overflows for uint8
    and uint16): integer and bool columns (of a range below a block) from the count of each of their
    values, exactly, other columns in two passes; blocks of ``stats_block_values`` values bound the memory."""
    n, d = rows.shape
    step = max(1, config.stats_block_values // max(d, 1))
    blocks = [slice(a, min(a + step, n)) for a in range(0, n, step)]
    lo, hi = rows.min(axis=0), rows.max(axis=0)
    bins = config.quantile_bins
    edges = [np.linspace(lo[i] - config.histogram_pad, hi[i] + config.histogram_pad, bins + 1) for i in range(d)]
    hist = np.zeros((d, bins))
    counted = rows.dtype.kind in "biu" and n and int((hi.astype(np.int64) - lo.astype(np.int64)).max()) < step
    if counted:
        mean, m2 = np.zeros(d), np.zeros(d)
        for i, c in enumerate(_integer_counts(rows, blocks, lo, hi)):
            values = np.arange(len(c), dtype=np.int64) + int(lo[i])
            mean[i] = (values * c).sum() / n
            m2[i] = (c * np.square(values - mean[i])).sum()
            present = c > 0
            hist[i] = np.bincount(histogram_bins(edges[i], values[present].astype(rows.dtype)), weights=c[present],
                                  minlength=bins)
    else:
        mean = sum(rows[b].sum(axis=0, dtype=np.float64) for b in blocks) / n
        m2 = sum(np.square(rows[b].astype(np.float64) - mean).sum(axis=0) for b in blocks)
        for b in blocks:
            block = rows[b]
            for i in range(d):
                j = histogram_bins(edges[i], block[:, i])
                hist[i] += np.bincount(j[j >= 0], minlength=bins)
    out = {"min": lo, "max": hi, "mean": mean, "std": np.sqrt(m2 / n), "count": np.array([count], np.int64)}
    for q in config.quantiles:
        out[quantile_name(q)] = np.array([histogram_quantile(hist[i], edges[i], q * n) for i in range(d)])
    return out


def feature_episode_stats(values: np.ndarray, ft: dict, config: LeRobotExportConfig) -> dict[str, np.ndarray]:
    """One feature's entry of an episode's statistics, shaped as LeRobot stores it: (D,) for an
    array feature of shape (..., D) ((1,) for scalars), (C, 1, 1) in [0, 1] for a video of C channels."""
    st = column_stats(*stat_rows(values, ft, config), config)
    if ft["dtype"] in ("video", "image"):
        st = {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in st.items()}
    return st


def episode_stats(ep: Episode, standard: dict[str, np.ndarray], features: dict[str, dict],
                  config: LeRobotExportConfig) -> dict[str, dict[str, np.ndarray]]:
    """The statistics of one episode, every feature (LeRobot's ``compute_episode_stats``; a video's
    from the raw frames, as LeRobot's from the frames it encodes)."""
    return {key: feature_episode_stats(feature_values(ep, standard, key), ft, config)
            for key, ft in features.items()}


def aggregate_stats(episodes: list[dict[str, dict[str, np.ndarray]]]) -> dict[str, dict[str, np.ndarray]]:
    """``meta/stats.json`` of per-episode statistics, LeRobot's ``aggregate_stats``: min of the mins,
    max of the maxes, the count-weighted mean, the std of the union (each episode's variance plus
    its squared distance to the mean, count-weighted), counts summed, each quantile the
    count-weighted mean of the episodes' quantiles."""
    out = {}
    for key in dict.fromkeys(k for ep in episodes for k in ep):
        sts = [ep[key] for ep in episodes if key in ep]
        means = np.stack([s["mean"] for s in sts])
        variances = np.stack([np.square(s["std"]) for s in sts])
        counts = np.stack([s["count"] for s in sts])
        total = counts.sum(axis=0)
        while counts.ndim < means.ndim:
            counts = counts[..., None]
        mean = (means * counts).sum(axis=0) / total
        variance = ((variances + np.square(means - mean)) * counts).sum(axis=0) / total
        agg = {"min": np.stack([s["min"] for s in sts]).min(axis=0),
               "max": np.stack([s["max"] for s in sts]).max(axis=0),
               "mean": mean, "std": np.sqrt(variance), "count": total}
        for q in (k for k in sts[0] if k[:1] == "q" and k[1:].isdigit()):
            if all(q in s for s in sts):
                agg[q] = (np.stack([s[q] for s in sts]) * counts).sum(axis=0) / total
        out[key] = agg
    return out


def stats_columns(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """An episode's statistics as the ``stats/<feature>/<stat>`` columns of ``meta/episodes``."""
    return {f"stats/{key}/{name}": value for key, st in stats.items() for name, value in st.items()}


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
    for key, ft in features.items():
        if len(ft["shape"]) > MAX_ARRAY_DIMS:
            raise LeRobotFormatError(fault(out, 0, f"field '{key}'", f"at most {MAX_ARRAY_DIMS} dimensions per frame "
                                           "(datasets' Array5D)", tuple(ft["shape"])))
    rgb_key = FEATURES[RGB]

    def _write(tmp: Path) -> None:
        tasks: dict[str, int] = {}
        stats: list[dict[str, dict[str, np.ndarray]]] = []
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
                if ep.n_frames < 2:
                    bad.append(f"frames: expected at least 2 (LeRobot's statistics need two), got {ep.n_frames}")
                if bad:
                    raise LeRobotFormatError(f"LeRobot dataset {out}: episode {i} ({ep.episode_id}): {bad[0]}")
                task = config.episode_task.get(ep.task, ep.task)
                task_index = tasks.setdefault(task, len(tasks))
                standard = standard_columns(ep, i, total, task_index)
                table = episode_table(ep, standard, features)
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
                stats.append(episode_stats(ep, standard, features, config))
                rows.append({
                    "episode_index": i, "tasks": [task], "length": ep.n_frames,
                    "data/chunk_index": data_cf[0], "data/file_index": data_cf[1],
                    "dataset_from_index": total, "dataset_to_index": total + ep.n_frames,
                    f"videos/{rgb_key}/chunk_index": video_cf[0], f"videos/{rgb_key}/file_index": video_cf[1],
                    f"videos/{rgb_key}/from_timestamp": ts_from, f"videos/{rgb_key}/to_timestamp": ts_to,
                    **stats_columns(stats[-1]),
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
    """``meta/episodes``; the ``stats/...`` columns typed as LeRobot's episode writer types them (pyarrow's
    inference from the statistics as Python lists: float64, int64 or bool lists, nested for videos)."""
    types = {"tasks": pa.list_(pa.string()), "tacit/object_names": pa.list_(pa.string()),
             "tacit/episode_id": pa.string(), "tacit/source": pa.string(), "tacit/attrs": pa.string()}
    cols = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        if key.startswith("stats/"):
            cols[key] = pa.array([v.tolist() for v in values])
            continue
        typ = types.get(key, pa.float64() if key.endswith("_timestamp") else pa.int64())
        cols[key] = pa.array(values, type=typ)
    return pa.table(cols)


def _write_meta(tmp: Path, features: dict, rows: list[dict], tasks: dict[str, int],
                stats: list[dict[str, dict[str, np.ndarray]]],
                calibrations: list[dict], fps: int, total: int, config: LeRobotExportConfig) -> None:
    meta = tmp / "meta"
    ep_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_episodes_table(rows), str(ep_path), compression=config.parquet_compression)
    # LeRobot reads the tasks with pandas, the task string as the index
    pd.DataFrame({"task_index": list(tasks.values())}, index=pd.Index(list(tasks), name="task")).to_parquet(
        meta / "tasks.parquet")
    aggregate = aggregate_stats(stats)
    (meta / "stats.json").write_text(json.dumps({k: {name: v.tolist() for name, v in st.items()}
                                                 for k, st in aggregate.items()}, indent=1))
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
