"""LeRobot v3 datasets into raw episodes.

The mapping (``lerobot_mapping``) names the LeRobot feature of each raw array; without one the
names of our own export (``lerobot_format.FEATURES``) are used. The calibration of episode i comes
from the mapping, else from the dataset's sidecar ``meta/tacit_calibration.json``; an episode with
neither is refused.

Every fault is one line, ``LeRobot dataset <dir>: episode <i>: <field>: expected ..., got ...``.
``import_lerobot`` writes the episodes with ``write_episode`` into one directory, written aside and
swapped in whole (an earlier import stays until the new one is complete); the caller gates them
(``tacit-validate``) like recorded episodes. ``python -m tacit_pipeline.export.lerobot_import
DATASET --out DIR --task TASK [--mapping FILE]`` (``tacit-lerobot-import``) imports and validates.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from tacit_pipeline.common.atomic import atomic_dir_write
from tacit_pipeline.episodes.format import (
    FINGERTIPS,
    JOINTS_PER_ARM,
    SENSED,
    TAXEL_GRID,
    Episode,
    episode_path,
    is_safe_episode_id,
    write_episode,
)
from tacit_pipeline.episodes.validate import gate_episodes
from tacit_pipeline.export.lerobot_format import (
    CALIBRATION_FIELDS,
    FEATURES,
    INFO_PATH,
    OPTIONAL_ROLES,
    RGB,
    SIDECAR,
    LeRobotFormatError,
    fault,
)
from tacit_pipeline.export.lerobot_mapping import ROLES, Mapping, _calibration_lookup, load_mapping
from tacit_pipeline.export.lerobot_schema import column_array
from tacit_pipeline.export.lerobot_video import decode_video

MARKER = "lerobot_import.json"  # written into every import directory: what it was imported from
EPISODE_COLUMNS = ("episode_index", "length", "dataset_from_index", "dataset_to_index", "data/chunk_index",
                   "data/file_index")


@dataclass(frozen=True)
class LeRobotImportConfig:
    """Every value of the import that the mapping does not give."""

    timestamp_tolerance_s: float = 1e-4  # LeRobot's own tolerance when it matches video frames to timestamps
    source: str = "robot"  # an episode's source when neither meta/episodes nor the mapping names it
    placement: int = 0  # likewise its placement region
    episode_id: str = "{dataset}_{episode_index:06d}"  # id template when meta/episodes has no tacit/episode_id


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


# ---------------------------------------------------------------- reading


class _Reader:
    """One LeRobot v3 dataset and its mapping; ``episodes()`` yields raw Episodes."""

    def __init__(self, dataset: Path, mapping: Mapping, task: str, config: LeRobotImportConfig):
        self.dir, self.mapping, self.task, self.config = dataset, mapping, task, config
        self._file: tuple[Path, pa.Table] | None = None
        try:
            self.info = json.loads((dataset / INFO_PATH).read_text())
        except (OSError, ValueError) as exc:
            self.fail(None, INFO_PATH, "a LeRobot v3 info.json", f"unreadable ({type(exc).__name__})")
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3."):
            self.fail(None, f"{INFO_PATH} 'codebase_version'", "v3.x (LeRobot v3)", repr(version))
        self.features = self.info.get("features") or {}
        for key in ("data_path", "video_path"):
            if not isinstance(self.info.get(key), str):
                self.fail(None, f"{INFO_PATH} '{key}'", "a path template", repr(self.info.get(key)))
        self.fps = self.info.get("fps")
        if isinstance(self.fps, bool) or not isinstance(self.fps, (int, float)) or self.fps <= 0:
            self.fail(None, f"{INFO_PATH} 'fps'", "a positive frame rate", repr(self.fps))
        self.episode_rows = self._episode_rows()
        sidecar = dataset / SIDECAR
        side = None
        if sidecar.exists():
            try:
                side = json.loads(sidecar.read_text())
            except ValueError as exc:
                self.fail(None, SIDECAR, "a JSON calibration sidecar", f"unreadable ({type(exc).__name__})")
        self.sidecar = _calibration_lookup(side)
        self.mapped_calibration = _calibration_lookup(mapping.calibration)

    def fail(self, episode, what: str, expected: str, got) -> None:
        raise LeRobotFormatError(fault(self.dir, episode, what, expected, got))

    def _episode_rows(self) -> list[dict]:
        files = sorted((self.dir / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            self.fail(None, "meta/episodes", "chunk-*/file-*.parquet files", "none")
        rows = []
        for f in files:  # the per-episode statistics (stats/...) are not needed for the import
            rows += self._read_parquet(None, f, skip_prefix="stats/").to_pylist()
        for r in rows:
            for c in EPISODE_COLUMNS:
                if c not in r or r[c] is None:
                    self.fail(r.get("episode_index", "?"), f"meta/episodes '{c}'", "a value", "none")
        rows.sort(key=lambda r: r["episode_index"])
        return rows

    def _read_parquet(self, episode, path: Path, skip_prefix: str | None = None) -> pa.Table:
        try:
            if skip_prefix is None:
                return pq.read_table(str(path))
            names = pq.read_schema(str(path)).names
            return pq.read_table(str(path), columns=[c for c in names if not c.startswith(skip_prefix)])
        except (OSError, pa.ArrowException) as exc:
            self.fail(episode, str(path.relative_to(self.dir)), "a readable parquet file", _first_line(exc))

    def feature(self, role: str) -> str | None:
        """The LeRobot key of ``role``, or None for an optional role the dataset does not have."""
        key = self.mapping.features.get(role)
        if key is None or (role in OPTIONAL_ROLES and key not in self.features):
            return None
        return key

    def _data(self, i: int, row: dict, keys: list[str]) -> pa.Table:
        rel = self.info.get("data_path", "").format(chunk_index=row["data/chunk_index"],
                                                    file_index=row["data/file_index"])
        path = self.dir / rel
        if self._file is None or self._file[0] != path:
            if not path.exists():
                self.fail(i, "data file", f"{rel}", "none")
            self._file = (path, self._read_parquet(i, path))
        table = self._file[1]
        for key in keys:
            if key not in table.column_names:
                self.fail(i, f"feature '{key}'", f"a column of {rel} (meta/info.json declares it)", "none")
        lo, hi = int(row["dataset_from_index"]), int(row["dataset_to_index"])
        if "index" in table.column_names:
            idx = table.column("index")
            rows = table.filter(pc.and_(pc.greater_equal(idx, lo), pc.less(idx, hi)))
        else:
            ep = table.column("episode_index")
            rows = table.filter(pc.equal(ep, i))
        if rows.num_rows != int(row["length"]):
            self.fail(i, "length", f"{row['length']} rows (meta/episodes 'length') with index in [{lo}, {hi}) "
                      f"in {rel}", rows.num_rows)
        if "episode_index" in rows.column_names:
            found = set(rows.column("episode_index").to_pylist())
            if found != {i}:
                self.fail(i, "episode_index", f"{i} in rows [{lo}, {hi}) of {rel}", sorted(found)[:5])
        return rows

    def _array(self, i: int, rows: pa.Table, key: str, per_frame: tuple[int, ...] | None) -> np.ndarray:
        ft = self.features[key]
        if ft.get("dtype") in ("video", "image"):
            self.fail(i, f"feature '{key}'", "an array feature", f"a {ft['dtype']} feature")
        values, why = column_array(rows.column(key))
        if values is None:
            self.fail(i, f"feature '{key}'", "one array of the same shape per frame", why)
        if per_frame is not None and values.shape[1:] != per_frame:
            if math.prod(values.shape[1:]) != math.prod(per_frame):
                self.fail(i, f"feature '{key}'", f"per-frame shape {per_frame} ({math.prod(per_frame)} values)",
                          f"{values.shape[1:]}")
            values = values.reshape((values.shape[0], *per_frame))
        return values

    def calibration(self, i: int, S: int) -> dict:
        calib = None
        for lookup in (self.mapped_calibration, self.sidecar):
            calib = lookup.get(i, lookup.get("default"))
            if calib is not None:
                break
        if not isinstance(calib, dict):
            self.fail(i, "calibration", f"{', '.join(CALIBRATION_FIELDS)} from the mapping or {SIDECAR}", "none")
        shapes = {"intrinsics": (3, 3), "extrinsic": (4, 4), "taxel_positions": (*TAXEL_GRID, 3),
                  "sensor_to_fingertip": (S, 4, 4)}
        out = dict(calib)
        for name in CALIBRATION_FIELDS:
            if calib.get(name) is None:
                self.fail(i, f"calibration '{name}'", "a value", "none")
            if name in shapes:
                try:
                    value = np.asarray(calib[name], dtype=np.float64)
                except (TypeError, ValueError):
                    value = np.zeros(0)
                if value.shape != shapes[name]:
                    self.fail(i, f"calibration '{name}'", f"shape {shapes[name]}", f"{value.shape}")
                out[name] = value
        scale = calib["depth_scale"]
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
            self.fail(i, "calibration 'depth_scale'", "a positive number of metres per unit", repr(scale))
        return out

    def _rgb(self, i: int, row: dict, T: int) -> np.ndarray:
        key = self.mapping.features[RGB]
        ft = self.features[key]
        if ft.get("dtype") != "video":
            self.fail(i, f"feature '{key}'", "a video feature (RGB)", f"dtype {ft.get('dtype')!r}")
        cols = [f"videos/{key}/{c}" for c in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
        for c in cols:
            if row.get(c) is None:
                self.fail(i, f"meta/episodes '{c}'", "a value", "none")
        rel = self.info.get("video_path", "").format(video_key=key, chunk_index=row[cols[0]], file_index=row[cols[1]])
        path = self.dir / rel
        if not path.exists():
            self.fail(i, f"feature '{key}'", f"the video file {rel}", "none")
        try:
            frames = decode_video(path, float(row[cols[2]]), float(row[cols[3]]), self.config.timestamp_tolerance_s)
        except Exception as exc:  # noqa: BLE001 - PyAV raises its own error kinds for a damaged file
            self.fail(i, f"feature '{key}'", f"a decodable video {rel}", _first_line(exc))
        if len(frames) != T:
            self.fail(i, f"feature '{key}'", f"{T} frames (meta/episodes 'length') in [{row[cols[2]]}, "
                      f"{row[cols[3]]}) s of {rel}", len(frames))
        return frames

    def _depth(self, i: int, values: np.ndarray, scale: float, key: str) -> np.ndarray:
        """uint16 units as stored; float metres quantised to ``scale`` (non-finite, <= 0 or beyond uint16: 0)."""
        if values.dtype == np.uint16:
            return values
        if not np.issubdtype(values.dtype, np.floating):
            self.fail(i, f"feature '{key}'", "uint16 depth units or float metres", f"dtype {values.dtype}")
        units = np.where(np.isfinite(values) & (values > 0), np.round(values / scale), 0.0)
        return np.where(units <= np.iinfo(np.uint16).max, units, 0).astype(np.uint16)

    def episode(self, i: int, row: dict) -> Episode:
        T = int(row["length"])
        if int(row["dataset_to_index"]) - int(row["dataset_from_index"]) != T:
            self.fail(i, "length", f"dataset_to_index - dataset_from_index = "
                      f"{int(row['dataset_to_index']) - int(row['dataset_from_index'])}", T)
        keys = {r: self.feature(r) for r in ROLES}
        for role, key in keys.items():
            if key is not None and key not in self.features:
                self.fail(i, f"feature '{key}'", f"in meta/info.json features (mapping role '{role}')", "none")
        arrays = [k for r, k in keys.items() if k is not None and r != RGB]
        rows = self._data(i, row, arrays)
        state = self._array(i, rows, keys["state"], None).reshape(T, -1)
        arms = self.mapping.arms or (self.sidecar.get(i) or {}).get("arms") or max(1, state.shape[1] // JOINTS_PER_ARM)
        S, F = 3 * int(arms), 4 * int(arms)
        cal = self.calibration(i, S)
        depth_raw = self._array(i, rows, keys["depth"], None)
        if depth_raw.ndim != 3:
            self.fail(i, f"feature '{keys['depth']}'", "a (height, width) depth image per frame",
                      f"{depth_raw.shape[1:]}")
        tactile = (S, *TAXEL_GRID)
        if keys["time"]:
            time = self._array(i, rows, keys["time"], ())
        elif "timestamp" in rows.column_names:
            time = rows.column("timestamp").to_numpy().astype(np.float64)
        else:
            self.fail(i, "timestamp", f"a column, or a '{FEATURES['time']}'-like feature named by mapping role 'time'",
                      "none")
        valid = (self._array(i, rows, keys["tactile_valid"], (S,)).astype(bool) if keys["tactile_valid"]
                 else np.ones((T, S), bool))
        objects = self._array(i, rows, keys["objects"], None) if keys["objects"] else None
        attrs = json.loads(row.get("tacit/attrs") or "{}")
        attrs.update(lerobot_dataset=self.dir.name, lerobot_episode_index=i)
        eid = row.get("tacit/episode_id") or (self.mapping.episode_id or self.config.episode_id).format(
            dataset=self.dir.name, episode_index=i)
        if not is_safe_episode_id(eid):
            self.fail(i, "episode id", "a plain file name (letters, digits, '.', '_', '-')", repr(eid))
        placement = row.get("tacit/placement")
        return Episode(
            episode_id=eid, task=self.task, fps=float(self.fps), arms=int(arms),
            placement=int(placement if placement is not None else (self.mapping.placement or self.config.placement)),
            source=str(row.get("tacit/source") or self.mapping.source or self.config.source),
            time=np.asarray(time, np.float64).reshape(T),
            depth=self._depth(i, depth_raw, float(cal["depth_scale"]), keys["depth"]),
            depth_scale=float(cal["depth_scale"]),
            rgb=self._rgb(i, row, T),
            intrinsics=cal["intrinsics"], extrinsic=cal["extrinsic"],
            tactile_depth=self._array(i, rows, keys["tactile_depth"], tactile),
            tactile_force=self._array(i, rows, keys["tactile_force"], tactile),
            tactile_valid=valid,
            taxel_positions=cal["taxel_positions"], sensor_to_fingertip=cal["sensor_to_fingertip"],
            fingertip_poses=self._array(i, rows, keys["fingertip_poses"], (F, 4, 4)),
            palm_pose=self._array(i, rows, keys["palm_pose"], (int(arms), 4, 4)),
            state=state, action=self._array(i, rows, keys["action"], None).reshape(T, -1),
            objects=objects, object_names=list(row.get("tacit/object_names") or []),
            fingertips=cal.get("fingertips") or [list(FINGERTIPS) for _ in range(int(arms))],
            sensed=cal.get("sensed") or [list(SENSED) for _ in range(int(arms))],
            attrs=attrs,
        )

    def episodes(self) -> Iterator[Episode]:
        for i, row in enumerate(self.episode_rows):
            if int(row["episode_index"]) != i:
                self.fail(row["episode_index"], "meta/episodes 'episode_index'", f"0..{len(self.episode_rows) - 1} "
                          "without gaps", f"{row['episode_index']} at row {i}")
            yield self.episode(i, row)


def read_lerobot(dataset: str | os.PathLike, task: str, mapping: str | os.PathLike | dict | None = None,
                 config: LeRobotImportConfig = LeRobotImportConfig()) -> Iterator[Episode]:
    """The raw Episodes of a LeRobot v3 dataset, one at a time (``LeRobotFormatError`` on a bad one)."""
    dataset = Path(dataset)
    return _Reader(dataset, load_mapping(mapping, dataset), task, config).episodes()


def import_lerobot(dataset: str | os.PathLike, out: str | os.PathLike, task: str,
                   mapping: str | os.PathLike | dict | None = None,
                   config: LeRobotImportConfig = LeRobotImportConfig()) -> list[Path]:
    """Write every episode of ``dataset`` as a raw store under ``out`` (replaced whole and atomically;
    ``out`` must be new, empty or an earlier import); returns the store paths in episode order."""
    dataset, out = Path(dataset), Path(out)
    if out.exists() and not (out / MARKER).exists() and any(out.iterdir()):
        raise LeRobotFormatError(fault(dataset, None, f"output {out}", f"a new directory or an earlier import "
                                       f"(with {MARKER})", "a directory with other files"))
    ids: list[str] = []

    def _write(tmp: Path) -> None:
        for i, ep in enumerate(read_lerobot(dataset, task, mapping, config)):
            if ep.episode_id in ids:
                raise LeRobotFormatError(fault(dataset, i, "episode id", "unique ids",
                                               f"{ep.episode_id!r} repeats episode {ids.index(ep.episode_id)}"))
            write_episode(tmp, ep)
            ids.append(ep.episode_id)
        (tmp / MARKER).write_text(json.dumps({"dataset": str(dataset.resolve()), "task": task,
                                              "mapping": str(mapping) if mapping is not None else None,
                                              "episodes": ids}, indent=1))

    atomic_dir_write(out, _write)
    return [episode_path(out, e) for e in ids]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Import a LeRobot v3 dataset into raw TACIT episodes and validate them.")
    ap.add_argument("dataset", help="the LeRobot v3 dataset directory (meta/info.json inside)")
    ap.add_argument("--out", required=True, help="directory of the raw episodes (new, or an earlier import)")
    ap.add_argument("--task", required=True, help="the task the episodes are imported for (e.g. ball)")
    ap.add_argument("--mapping", default=None, help="mapping JSON (default: the names of our export)")
    args = ap.parse_args(argv)
    try:
        paths = import_lerobot(args.dataset, args.out, args.task, args.mapping)
    except LeRobotFormatError as exc:
        print(exc, file=sys.stderr)
        return 1
    gate = gate_episodes(paths, args.task)
    for line in gate.fault_lines() + [f"warning: {w}" for w in gate.warnings]:
        print(line)
    print(f"imported {len(paths)} episodes into {args.out}: {len(gate.passed)} valid, {len(gate.rejected)} invalid")
    return 1 if gate.rejected else 0


if __name__ == "__main__":
    sys.exit(main())
