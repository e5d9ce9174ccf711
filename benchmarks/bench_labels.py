"""Label-chain speed on the same episodes, in one run.

Figures, in seconds over all given episodes:
  read     - ``read_episode`` of the arrays the chain needs (depth, tactile, robot);
  read_all - ``read_episode`` of every array (RGB included), for reference;
  chain    - ``episode_labels`` on the loaded episodes (clouds, taxels, events, labels);
  open3d   - a DP3-style recipe per frame: open3d unprojection of the depth image
             (``PointCloud.create_from_depth_image``), crop, and open3d
             ``farthest_point_down_sample`` to n_dp3 and n_camera points.
Goals: chain <= 4 x read, open3d >= 10 x chain.

Usage: python -m benchmarks.bench_labels [--crop X0,Y0,Z0,X1,Y1,Z1] [--open3d-frames N] EPISODE.zarr|EPISODE_DIR ...
(``--crop`` sets the workspace box; default each episode's own, as the assets use it;
``--open3d-frames`` times the open3d recipe on N frames per episode and extrapolates.)
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.observation import (
    ObservationConfig,
    episode_calibration,
    episode_labels,
    with_calibration_workspace,
)

CHAIN_ARRAYS = {
    "camera/depth", "tactile/depth", "tactile/force", "tactile/valid", "robot/fingertip_poses", "robot/state",
    "robot/action",
}


def open3d_recipe(ep: fmt.Episode, config: ObservationConfig, max_frames: int | None = None) -> tuple[float, int]:
    """Seconds for the open3d recipe on the first ``max_frames`` frames (all when None), and
    the number of frames timed."""
    import open3d as o3d

    T = ep.n_frames if max_frames is None else min(ep.n_frames, max_frames)
    H, W = ep.depth.shape[1:]
    K = ep.intrinsics
    intr = o3d.camera.PinholeCameraIntrinsic(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    world_to_camera = np.linalg.inv(ep.extrinsic)
    cloud = with_calibration_workspace(config, episode_calibration(ep), ep.episode_id).cloud
    box = o3d.geometry.AxisAlignedBoundingBox(np.asarray(cloud.crop_min, float), np.asarray(cloud.crop_max, float))
    start = time.perf_counter()
    for t in range(T):
        img = o3d.geometry.Image(ep.depth[t].astype(np.uint16))  # native byte order for open3d
        pcd = o3d.geometry.PointCloud.create_from_depth_image(
            img, intr, world_to_camera, depth_scale=1.0 / ep.depth_scale, depth_trunc=1e6
        )
        pcd = pcd.crop(box)
        n = len(pcd.points)  # a frame can hold fewer points than asked for (open3d then refuses)
        pcd.farthest_point_down_sample(min(config.cloud.n_dp3, n))
        pcd.farthest_point_down_sample(min(config.cloud.n_camera, n))
    return time.perf_counter() - start, T


def run(episode_paths, config: ObservationConfig | None = None, open3d_max_frames: int | None = None) -> dict:
    """Measure read / chain / open3d seconds on the same episodes; print figures and ratios.

    ``open3d_max_frames`` times the open3d recipe on that many frames per episode and scales
    its time to all frames (``open3d_extrapolated`` is then True)."""
    config = ObservationConfig() if config is None else config
    paths = [Path(p) for p in episode_paths]
    if not paths:
        raise ValueError("bench_labels: expected at least one episode path, got none")
    t0 = time.perf_counter()
    for p in paths:
        fmt.read_episode(p)
    t_read_all = time.perf_counter() - t0
    t0 = time.perf_counter()
    episodes = [fmt.read_episode(p, arrays=CHAIN_ARRAYS) for p in paths]
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    labels = [episode_labels(ep, config) for ep in episodes]
    t_chain = time.perf_counter() - t0
    t_o3d = 0.0
    for ep in episodes:
        seconds, timed = open3d_recipe(ep, config, open3d_max_frames)
        t_o3d += seconds * (ep.n_frames / max(timed, 1))
    frames = int(sum(ep.n_frames for ep in episodes))
    result = {
        "episodes": len(episodes),
        "frames": frames,
        "image": list(episodes[0].depth.shape[1:]),
        "read_s": t_read,
        "read_all_s": t_read_all,
        "chain_s": t_chain,
        "open3d_s": t_o3d,
        "chain_over_read": t_chain / t_read if t_read > 0 else float("inf"),
        "open3d_over_chain": t_o3d / t_chain if t_chain > 0 else float("inf"),
        "chain_ms_per_frame": 1e3 * t_chain / max(frames, 1),
        "open3d_extrapolated": open3d_max_frames is not None,
        "events": int(sum(lb.n_events for lb in labels)),
    }
    print(
        f"{result['episodes']} episodes, {frames} frames, image {result['image']}: "
        f"read {t_read:.3f} s (all arrays {t_read_all:.3f} s), chain {t_chain:.3f} s "
        f"({result['chain_ms_per_frame']:.2f} ms/frame), "
        f"open3d {t_o3d:.3f} s{' (extrapolated)' if result['open3d_extrapolated'] else ''}; "
        f"chain/read {result['chain_over_read']:.2f} (goal <= 4), "
        f"open3d/chain {result['open3d_over_chain']:.1f} (goal >= 10)"
    )
    return result


def _expand(args: list[str]) -> list[Path]:
    out: list[Path] = []
    for a in args:
        p = Path(a)
        out.extend(fmt.list_episodes(p) if p.is_dir() and not p.name.endswith(".zarr") else [p])
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="Label-chain speed vs raw read and the open3d recipe.")
    parser.add_argument("episodes", nargs="+")
    parser.add_argument("--crop", default=None, help="workspace box X0,Y0,Z0,X1,Y1,Z1 (m)")
    parser.add_argument("--open3d-frames", type=int, default=None)
    args = parser.parse_args(argv)
    config = ObservationConfig()
    if args.crop is not None:
        box = [float(v) for v in args.crop.split(",")]
        if len(box) != 6:
            raise ValueError(f"--crop: expected six comma-separated numbers, got {args.crop!r}")
        config = replace(config, cloud=replace(config.cloud, crop_min=tuple(box[:3]), crop_max=tuple(box[3:])))
    return run(_expand(args.episodes), config, args.open3d_frames)


if __name__ == "__main__":
    main()
