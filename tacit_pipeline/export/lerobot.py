"""A LeRobot v3 copy of raw episodes: the writer and its CLI.

``export_lerobot`` writes the layout of ``lerobot_format`` (what we store: ``FEATURES``) as LeRobot's
own writer does: data files typed as ``lerobot_schema`` types them, the camera as video
(``lerobot_video``), LeRobot's statistics (``lerobot_stats``) in ``meta/episodes`` and
``meta/stats.json``, every episode's calibration in the sidecar ``meta/tacit_calibration.json``.

``python -m tacit_pipeline.export.lerobot RAW_DIR_OR_EPISODES... --out OUT`` runs it
(``tacit-lerobot-export``); ``tacit_pipeline.export.lerobot_import`` reads it back.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from tacit_pipeline.common.atomic import atomic_dir_write
from tacit_pipeline.episodes.format import FORMAT_VERSION, Episode, list_episodes, read_episode
from tacit_pipeline.episodes.validate import gate_episodes
from tacit_pipeline.export.lerobot_format import (
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    FEATURES,
    INFO_PATH,
    RGB,
    SIDECAR,
    SIDECAR_FORMAT,
    SIDECAR_VERSION,
    STANDARD_FEATURES,
    VIDEO_PATH,
    LeRobotExportConfig,
    LeRobotFormatError,
    episode_features,
    fault,
    feature_role,
    feature_values,
    standard_columns,
)
from tacit_pipeline.export.lerobot_schema import MAX_ARRAY_DIMS, arrow_column, data_schema
from tacit_pipeline.export.lerobot_stats import aggregate_stats, episode_stats, stats_columns
from tacit_pipeline.export.lerobot_video import VideoFile


def episode_table(ep: Episode, standard: dict[str, np.ndarray], features: dict[str, dict]) -> pa.Table:
    """The data rows of one episode, columns in ``features`` order (videos excluded)."""
    schema = data_schema(features)
    cols = []
    for f in schema:
        ft = features[f.name]
        values = np.asarray(feature_values(ep, standard, f.name)).astype(ft["dtype"], copy=False)
        cols.append(arrow_column(values, ft["shape"], ft["dtype"]))
    return pa.Table.from_arrays(cols, schema=schema)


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
