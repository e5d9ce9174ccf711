"""A DP3-readable copy of a training set.

DP3 (3D-Diffusion-Policy) and diffusion_policy pin zarr 2.12, which cannot open our zarr v3
training set. This writes the same data as a zarr *format 2* replay buffer, the layout their
``ReplayBuffer.copy_from_path`` reads and their ``gen_demonstration`` scripts write:

- ``data/point_cloud`` (T, N, 3) float32: A1's camera-only DP3 cloud (our ``dp3_point_cloud``);
- ``data/state`` (T, D) and ``data/action`` (T, D) float32: joint state and targets;
- ``meta/episode_ends`` (E,) int64: exclusive cumulative ends (the last equals T);
- chunks of ``chunk_frames`` frames along time with whole frames inside, Blosc zstd at
  level 3 with byte shuffle, C order.

Every other array of the training set stays beside DP3's under a name DP3 does not read
(``data/tacit_point_cloud`` for our 6-channel camera + tactile cloud, the label targets and
masks, the simulator truth when present), and the root attributes (task, fps, episode ids,
observation config) are copied, so one store trains A1 in a DP3 checkout and records what
shaped its inputs. ``python -m tacit_pipeline.export.dp3 TRAINING_SET OUT`` runs it.
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr
from numcodecs import Blosc

from tacit_pipeline.common.atomic import atomic_dir_write

# DP3 name -> our training-set key (data/<key>)
DP3_ARRAYS = {"point_cloud": "dp3_point_cloud", "state": "state", "action": "action"}
# our keys that DP3 would misread under their own names, renamed beside DP3's
RENAMED = {"point_cloud": "tacit_point_cloud"}


@dataclass(frozen=True)
class DP3ExportConfig:
    """DP3's replay-buffer storage (its gen_demonstration scripts' choices)."""

    chunk_frames: int = 100
    cname: str = "zstd"
    clevel: int = 3
    shuffle: int = Blosc.SHUFFLE


def dp3_name(key: str) -> str:
    """Where training-set array ``data/<key>`` goes in the DP3 copy."""
    for dp3, ours in DP3_ARRAYS.items():
        if ours == key:
            return dp3
    return RENAMED.get(key, key)


def export_dp3(training_set: str | os.PathLike, out: str | os.PathLike,
               config: DP3ExportConfig = DP3ExportConfig()) -> Path:
    """Write the zarr-format-2 DP3 replay buffer of ``training_set`` at ``out`` (atomically)."""
    src_path = Path(training_set)
    try:
        src = zarr.open_group(str(src_path), mode="r")
        data, ends = src["data"], np.asarray(src["meta/episode_ends"][...], dtype=np.int64)
    except Exception as exc:  # noqa: BLE001 - a missing or foreign store
        raise ValueError(f"training set {src_path.name}: expected a training-set zarr with data/ and "
                         f"meta/episode_ends ({type(exc).__name__})") from None
    missing = [k for k in DP3_ARRAYS.values() if k not in data]
    if missing:
        raise ValueError(f"training set {src_path.name}: arrays {['data/' + k for k in missing]}: missing")
    total = int(data["state"].shape[0])
    if ends.ndim != 1 or len(ends) == 0 or int(ends[-1]) != total or np.any(np.diff(ends) <= 0):
        raise ValueError(f"training set {src_path.name}: field 'meta/episode_ends': expected increasing exclusive "
                         f"ends ending at {total} frames, got {ends.tolist()[:5]}...")
    compressor = Blosc(cname=config.cname, clevel=config.clevel, shuffle=config.shuffle)

    def _put(group, name: str, value: np.ndarray, time_axis: bool) -> None:
        chunks = ((max(1, min(config.chunk_frames, value.shape[0])),) + value.shape[1:]) if time_axis else value.shape
        arr = group.create_array(name, shape=value.shape, dtype=value.dtype, chunks=chunks, compressors=compressor,
                                 order="C")
        arr[...] = value

    def _write(tmp: Path) -> None:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=2)
        root.attrs.update({**dict(src.attrs), "source_training_set": src_path.name,
                           "dp3_arrays": {k: f"data/{v}" for k, v in DP3_ARRAYS.items()}})
        out_data = root.create_group("data")
        for key in sorted(data.array_keys()):
            value = np.asarray(data[key][...])
            if key in DP3_ARRAYS.values():
                value = value.astype(np.float32)
            _put(out_data, dp3_name(key), value, time_axis=True)
        _put(root.create_group("meta"), "episode_ends", ends, time_axis=False)

    return atomic_dir_write(Path(out), _write)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write a DP3-readable (zarr format 2) copy of a training set.")
    ap.add_argument("training_set")
    ap.add_argument("out")
    args = ap.parse_args(argv)
    path = export_dp3(args.training_set, args.out)
    print(f"DP3 replay buffer (zarr format 2): {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
