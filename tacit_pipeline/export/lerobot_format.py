"""The LeRobot v3 layout and the features of our export.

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

Here: the paths and names of the layout, ``FEATURES``, the export's config, the one-line fault of a
bad dataset, and the features and standard columns of an episode; ``lerobot_schema`` types the
columns, ``lerobot_stats`` computes the statistics, ``lerobot_video`` writes and reads the camera,
``lerobot`` writes a dataset and ``lerobot_import`` reads one back.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from tacit_pipeline.episodes.format import JOINTS_PER_ARM, Episode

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

