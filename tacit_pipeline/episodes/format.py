"""The raw demonstration format: one zarr v3 group per episode (docs/data-format.md).

``Episode`` is the in-memory form; ``write_episode`` and ``read_episode`` move it to and
from disk. The on-disk layout is readable with plain zarr and documented in
``docs/data-format.md``; this module is its single source of truth in code.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from tacit_pipeline.common.atomic import atomic_dir_write, ensure_dir_store  # noqa: F401  (re-exported: format.atomic_dir_write)
from tacit_pipeline.common.integrity import ARRAY_CONFIG, MANIFEST_ATTR, checksum_compressors, write_manifest

FORMAT = "tacit-episode"
FORMAT_VERSION = 2  # 2: checksummed chunks and the root attribute ``chunk_manifest``
READABLE_VERSIONS = (1, 2)  # 1: no chunk manifest (lost chunks cannot be detected)
FINGERTIPS = ("thumb", "index", "middle", "ring")
SENSED = ("thumb", "index", "middle")
TAXEL_GRID = (20, 15)
JOINTS_PER_ARM = 23
TIME_CHUNK = 50  # frames per chunk along time (zarr v3 is slow with many tiny chunks)

# array path -> Episode attribute
ARRAYS = {
    "time": "time",
    "camera/depth": "depth",
    "camera/rgb": "rgb",
    "camera/intrinsics": "intrinsics",
    "camera/extrinsic": "extrinsic",
    "tactile/depth": "tactile_depth",
    "tactile/force": "tactile_force",
    "tactile/valid": "tactile_valid",
    "tactile/taxel_positions": "taxel_positions",
    "tactile/sensor_to_fingertip": "sensor_to_fingertip",
    "robot/fingertip_poses": "fingertip_poses",
    "robot/palm_pose": "palm_pose",
    "robot/state": "state",
    "robot/action": "action",
    "truth/objects": "objects",
}
# arrays with a leading time axis (chunked along time)
TIME_ARRAYS = {
    "time", "camera/depth", "camera/rgb", "tactile/depth", "tactile/force", "tactile/valid",
    "robot/fingertip_poses", "robot/palm_pose", "robot/state", "robot/action", "truth/objects",
}
DTYPES = {
    "time": np.float64,
    "camera/depth": np.uint16,
    "camera/rgb": np.uint8,
    "camera/intrinsics": np.float64,
    "camera/extrinsic": np.float64,
    "tactile/depth": np.float32,
    "tactile/force": np.float32,
    "tactile/valid": np.bool_,
    "tactile/taxel_positions": np.float64,
    "tactile/sensor_to_fingertip": np.float64,
    "robot/fingertip_poses": np.float64,
    "robot/palm_pose": np.float64,
    "robot/state": np.float32,
    "robot/action": np.float32,
    "truth/objects": np.float64,
}


class FormatError(ValueError):
    """A malformed episode; the message is one line naming episode, field and expectation."""


@dataclass
class Episode:
    """One demonstration (or one closed-loop rollout) in memory, world = robot base frame.

    Shapes: T frames, H x W image, S = 3 * arms sensed fingertips, K objects.
    """

    episode_id: str
    task: str
    fps: float
    arms: int
    placement: int
    source: str  # "sim" or "robot"
    time: np.ndarray  # (T,) float64 s
    depth: np.ndarray  # (T, H, W) uint16, 0 = no return
    depth_scale: float  # metres per depth unit
    rgb: np.ndarray  # (T, H, W, 3) uint8
    intrinsics: np.ndarray  # (3, 3)
    extrinsic: np.ndarray  # (4, 4) camera-to-base, OpenCV axes
    tactile_depth: np.ndarray  # (T, S, 20, 15) float32 m
    tactile_force: np.ndarray  # (T, S, 20, 15) float32 N
    tactile_valid: np.ndarray  # (T, S) bool
    taxel_positions: np.ndarray  # (20, 15, 3) sensor frame
    sensor_to_fingertip: np.ndarray  # (S, 4, 4)
    fingertip_poses: np.ndarray  # (T, 4 * arms, 4, 4)
    palm_pose: np.ndarray  # (T, arms, 4, 4)
    state: np.ndarray  # (T, 23 * arms) float32
    action: np.ndarray  # (T, 23 * arms) float32
    objects: np.ndarray | None = None  # (T, K, 7) simulator truth; never read by labels
    object_names: list[str] = field(default_factory=list)
    fingertips: list[list[str]] | None = None
    sensed: list[list[str]] | None = None
    attrs: dict[str, Any] = field(default_factory=dict)  # extra root attributes (e.g. sim success)

    def __post_init__(self) -> None:
        if self.fingertips is None:
            self.fingertips = [list(FINGERTIPS) for _ in range(self.arms)]
        if self.sensed is None:
            self.sensed = [list(SENSED) for _ in range(self.arms)]

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    def sensed_fingertip_index(self) -> np.ndarray:
        """Index into ``fingertip_poses`` axis 1 of each sensed stream s (S,)."""
        idx = []
        for arm in range(self.arms):
            for name in self.sensed[arm]:
                idx.append(arm * len(self.fingertips[arm]) + self.fingertips[arm].index(name))
        return np.asarray(idx, dtype=np.int64)

    def sensor_arm(self) -> np.ndarray:
        """Arm (hand) index of each sensed stream s (S,)."""
        return np.concatenate([np.full(len(self.sensed[a]), a) for a in range(self.arms)]).astype(np.int64)

    def root_attrs(self) -> dict[str, Any]:
        attrs = dict(self.attrs)
        attrs.update(
            format=FORMAT,
            format_version=FORMAT_VERSION,
            episode_id=self.episode_id,
            task=self.task,
            fps=float(self.fps),
            arms=int(self.arms),
            fingertips=[list(f) for f in self.fingertips],
            sensed=[list(s) for s in self.sensed],
            placement=int(self.placement),
            source=self.source,
        )
        return attrs


_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def is_safe_episode_id(episode_id: object) -> bool:
    """An id that is one plain file name: no separator, no '..', not hidden, not empty."""
    return (isinstance(episode_id, str) and 0 < len(episode_id) <= 200 and set(episode_id) <= _ID_CHARS
            and not episode_id.startswith(".") and episode_id not in (".", ".."))


def episode_path(root: str | os.PathLike, episode_id: str) -> Path:
    return Path(root) / f"{episode_id}.zarr"


def _chunks(path: str, shape: tuple[int, ...]) -> tuple[int, ...]:
    if path in TIME_ARRAYS and len(shape) >= 1:
        return (max(1, min(TIME_CHUNK, shape[0])),) + tuple(shape[1:])
    return tuple(shape)


def write_episode(root: str | os.PathLike, ep: Episode) -> Path:
    """Write ``ep`` to ``<root>/<episode_id>.zarr`` atomically, every chunk checksummed and
    listed in the root attribute ``chunk_manifest`` (docs/data-format.md, Integrity)."""
    if not is_safe_episode_id(ep.episode_id):
        raise FormatError(f"episode {ep.episode_id!r}: attribute 'episode_id': expected a file name "
                          "(letters, digits, '.', '_', '-'; not starting with '.')")

    def _write(tmp: Path) -> None:
        group = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        group.attrs.update(ep.root_attrs())
        for path, attr in ARRAYS.items():
            value = getattr(ep, attr)
            if value is None:
                continue
            arr = np.ascontiguousarray(np.asarray(value, dtype=DTYPES[path]))
            z = group.create_array(path, shape=arr.shape, dtype=arr.dtype, chunks=_chunks(path, arr.shape),
                                   compressors=checksum_compressors(), config=ARRAY_CONFIG)
            z[...] = arr
            if path == "camera/depth":
                z.attrs["depth_scale"] = float(ep.depth_scale)
            if path == "truth/objects":
                z.attrs["names"] = list(ep.object_names)
        write_manifest(tmp, {p: 0 for p in TIME_ARRAYS if getattr(ep, ARRAYS[p]) is not None})

    return atomic_dir_write(episode_path(root, ep.episode_id), _write)


def read_episode(path: str | os.PathLike, arrays: set[str] | None = None) -> Episode:
    """Read one episode store. ``arrays`` restricts which array paths are loaded (others are
    empty placeholders of the right rank); calibrations and attributes are always read.

    Raises ``FormatError`` with a one-line message when the store is not a tacit episode.
    """
    path = ensure_dir_store(Path(path))
    name = path.name.removesuffix(".zarr")
    try:
        group = zarr.open_group(str(path), mode="r")
    except Exception as exc:  # noqa: BLE001 - zarr raises several kinds
        raise FormatError(f"episode {name}: store {path}: expected a zarr v3 group ({type(exc).__name__})") from None
    attrs = dict(group.attrs)
    if attrs.get("format") != FORMAT:
        raise FormatError(f"episode {name}: attribute 'format': expected {FORMAT!r}, got {attrs.get('format')!r}")
    if attrs.get("format_version") not in READABLE_VERSIONS:
        raise FormatError(f"episode {name}: attribute 'format_version': expected one of {READABLE_VERSIONS} "
                          f"(this package reads these), got {attrs.get('format_version')!r}")
    always = {"camera/intrinsics", "camera/extrinsic", "tactile/taxel_positions", "tactile/sensor_to_fingertip", "time"}
    values: dict[str, Any] = {}
    depth_scale = None
    names: list[str] = []
    for p, attr in ARRAYS.items():
        try:
            z = group[p]
        except KeyError:
            if p == "truth/objects":
                values[attr] = None
                continue
            raise FormatError(f"episode {name}: array '{p}': missing") from None
        if p == "camera/depth":
            depth_scale = z.attrs.get("depth_scale")
        if p == "truth/objects":
            names = list(z.attrs.get("names", []))
        if arrays is None or p in arrays or p in always:
            values[attr] = z[...]
        else:
            values[attr] = np.zeros((0,) * len(z.shape), dtype=z.dtype)
    known = {f.name for f in dataclasses.fields(Episode)}
    extra = {k: v for k, v in attrs.items() if k not in known and k not in ("format", "format_version", MANIFEST_ATTR)}
    try:
        return Episode(
            episode_id=str(attrs.get("episode_id", name)),
            task=str(attrs["task"]),
            fps=float(attrs["fps"]),
            arms=int(attrs["arms"]),
            placement=int(attrs["placement"]),
            source=str(attrs["source"]),
            depth_scale=float(depth_scale) if depth_scale is not None else float("nan"),
            object_names=names,
            fingertips=attrs.get("fingertips"),
            sensed=attrs.get("sensed"),
            attrs=extra,
            **values,
        )
    except KeyError as exc:
        raise FormatError(f"episode {name}: attribute '{exc.args[0]}': missing") from None


def list_episodes(root: str | os.PathLike) -> list[Path]:
    """Episode stores under ``root``, sorted by name (hidden temporaries excluded)."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p for p in root.glob("*.zarr") if not p.name.startswith("."))
