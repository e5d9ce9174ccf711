"""Calibrated world-frame camera clouds (paper §III-A "Contact centroids and camera points").

The RGB-D depth image is unprojected with the camera intrinsics and transformed with the
calibrated camera extrinsic (camera-to-base, OpenCV axes; ``camera_points``). The cropped cloud is
voxelised into the label-generation cloud Q_t (denser than the policy cloud, docs/method.md); the policy's
camera points (600, A2/TACIT) and DP3 points (1500, A1) are farthest-point samples drawn from Q_t
(``downsample``), so every policy point is also a point of Q_t.

Speed: ``episode_clouds`` runs unprojection, crop and voxelisation over chunks of frames at
once (pixels are preselected with a per-calibration depth window of the crop box, voxel keys
are radix-sorted) and FPS per frame; every frame's result is identical to the per-frame
composition ``cropped_world_points`` -> ``voxel_filter`` -> ``farthest_point_sample``, and
``frame_clouds`` (the live path) is ``episode_clouds`` of one frame. FPS samples once
(max(n_camera, n_dp3)) and takes both clouds as prefixes (``downsample``: determinism and
padding). Optional open3d statistical outlier removal (off by default) runs on the cropped cloud
before voxelisation.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tacit_pipeline.labels.camera_points import check_camera, cropped_world_points, episode_world_points
from tacit_pipeline.labels.downsample import farthest_point_sample, voxel_filter, voxel_means_by_frame

# Crop of an episode that names no workspace box: the whole room around the robot base (keeps everything).
ROOM_MIN = (-1.0, -1.0, -0.1)
ROOM_MAX = (1.5, 1.0, 1.5)


@dataclass(frozen=True)
class CloudConfig:
    """Camera-cloud parameters (docs/data-format.md, docs/method.md)."""

    # workspace box, world (m); None: the episode's own (attributes workspace_min / workspace_max, which the
    # simulator's task writes), else ROOM_MIN / ROOM_MAX. Resolved by ``with_workspace`` before any cloud is built.
    crop_min: tuple[float, float, float] | None = None
    crop_max: tuple[float, float, float] | None = None
    voxel_size: float = 0.005  # label cloud Q_t voxel edge (m)
    n_camera: int = 600  # A2 / TACIT camera points
    n_dp3: int = 1500  # A1 DP3 points (handover: 2400)
    fps_start_idx: int = 0  # fixed start index of farthest-point sampling
    fps_height: int = 6  # fpsample bucket-FPS KD-tree height h (bucket size 2**h); 6-7 fastest on ~40k-point sim clouds
    outlier_removal: bool = False  # optional open3d statistical outlier removal
    outlier_neighbors: int = 20
    outlier_std_ratio: float = 2.0
    batch_pixels: int = 1 << 18  # depth pixels unprojected and voxelised together (speed / memory only)


def with_workspace(config: CloudConfig, workspace_min=None, workspace_max=None) -> CloudConfig:
    """``config`` with a concrete crop box: its own where set, else the episode's workspace
    box (both corners or neither), else the room box."""
    if (workspace_min is None) != (workspace_max is None):
        raise ValueError("attributes 'workspace_min'/'workspace_max': expected both corners of the workspace box or "
                         "neither")
    lo, hi = (ROOM_MIN, ROOM_MAX) if workspace_min is None else (workspace_min, workspace_max)
    lo = config.crop_min if config.crop_min is not None else lo
    hi = config.crop_max if config.crop_max is not None else hi
    box = np.asarray([lo, hi], dtype=np.float64)
    if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[0] > box[1]):
        raise ValueError(f"field 'crop_min'/'crop_max': expected a finite box with min <= max, got {lo}..{hi}")
    return dataclasses.replace(config, crop_min=tuple(map(float, lo)), crop_max=tuple(map(float, hi)))


def _where(episode_id: str | None, frame: int | None) -> str:
    parts = []
    if episode_id is not None:
        parts.append(f"episode {episode_id}")
    if frame is not None:
        parts.append(f"frame {frame}")
    return (", ".join(parts) + ": ") if parts else ""


def _outlier_filter(points: np.ndarray, config: CloudConfig) -> np.ndarray:
    """open3d's statistical outlier removal of one cropped cloud (``CloudConfig.outlier_removal``)."""
    # imported here: open3d is slow to import and used only with outlier removal on (off by default)
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, kept = pcd.remove_statistical_outlier(nb_neighbors=config.outlier_neighbors, std_ratio=config.outlier_std_ratio)
    return points[np.sort(np.asarray(kept, dtype=np.int64))]


@dataclass
class EpisodeClouds:
    """The clouds of T depth frames: label clouds Q_t concatenated frame-major
    (``label_points`` (sum M_t, 3), ``label_sizes`` (T,) M_t), camera (T, n_camera, 3) and
    dp3 (T, n_dp3, 3) policy points (float64, points of Q_t)."""

    label_points: np.ndarray
    label_sizes: np.ndarray
    camera: np.ndarray
    dp3: np.ndarray

    def label_clouds(self) -> list[np.ndarray]:
        """Q_t of every frame, as views into ``label_points``."""
        return np.split(self.label_points, np.cumsum(self.label_sizes)[:-1]) if self.label_sizes.size else []


def _empty_cloud_error(config: CloudConfig, episode_id, frame) -> ValueError:
    return ValueError(
        f"{_where(episode_id, frame)}field 'camera/depth': expected points inside the crop box "
        f"{tuple(config.crop_min)}..{tuple(config.crop_max)}, got an empty cloud"
    )


def episode_clouds(
    depth: np.ndarray,
    depth_scale: float,
    K: np.ndarray,
    extrinsic: np.ndarray,
    config: CloudConfig = CloudConfig(),
    episode_id: str | None = None,
    frames: list | None = None,
) -> EpisodeClouds:
    """World-frame clouds of T depth frames (T, H, W) (paper §III-A: unproject with the
    intrinsics, transform with the extrinsic, crop, voxelise into Q_t, farthest-point sample
    the policy points). Frame t's clouds are exactly those the per-frame composition
    ``voxel_filter(cropped_world_points(depth[t], ...))`` + ``farthest_point_sample`` gives;
    unprojection, crop and voxelisation run over all frames at once, FPS per frame.
    ``frames`` names the frames in error messages (default 0..T-1; None: unnamed).

    Raises ValueError naming the episode and the first frame with nothing left after cropping.
    """
    depth = np.asarray(depth)
    if depth.ndim != 3:
        raise ValueError(f"{_where(episode_id, None)}field 'camera/depth': expected (T, H, W) images, got shape "
                         f"{depth.shape}")
    _, K = check_camera(depth[0] if depth.shape[0] else np.zeros(depth.shape[1:]), depth_scale, K)
    E = np.asarray(extrinsic, dtype=np.float64)
    if E.shape != (4, 4) or not np.all(np.isfinite(E)):
        raise ValueError(f"field 'camera/extrinsic': expected a finite (4, 4) matrix, got shape {E.shape}")
    T = depth.shape[0]
    names = list(range(T)) if frames is None else list(frames)
    config = with_workspace(config)
    if config.outlier_removal:  # open3d per frame
        worlds = [cropped_world_points(depth[t], depth_scale, K, E, config.crop_min, config.crop_max) for t in range(T)]
        worlds = [_outlier_filter(w, config) if w.shape[0] > config.outlier_neighbors else w for w in worlds]
        for t, w in enumerate(worlds):
            if w.shape[0] == 0:
                raise _empty_cloud_error(config, episode_id, names[t])
        clouds = [voxel_filter(w, config.voxel_size) for w in worlds]
        label_points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
        sizes = np.asarray([c.shape[0] for c in clouds], dtype=np.int64)
    else:
        if not config.voxel_size > 0:
            raise ValueError(f"field 'voxel_size': expected a positive size in metres, got {config.voxel_size}")
        step = max(1, config.batch_pixels // max(depth.shape[1] * depth.shape[2], 1))
        clouds, size_parts = [], []
        for f0 in range(0, T, step):  # frame chunks bound the memory of the joint arrays
            block = depth[f0 : f0 + step]
            xyz, frame = episode_world_points(block, depth_scale, K, E, config.crop_min, config.crop_max)
            per_frame = np.bincount(frame, minlength=block.shape[0])
            if np.any(per_frame == 0):
                raise _empty_cloud_error(config, episode_id, names[f0 + int(np.argmin(per_frame > 0))])
            joint = voxel_means_by_frame(xyz, frame, block.shape[0], config.voxel_size)
            if joint is None:  # keys too wide for one int64: voxelise frame by frame
                bounds = np.concatenate([[0], np.cumsum(per_frame)])
                parts = [voxel_filter(xyz[:, bounds[t] : bounds[t + 1]].T,
                                      config.voxel_size) for t in range(block.shape[0])]
                joint = (np.concatenate(parts), np.asarray([q.shape[0] for q in parts], dtype=np.int64))
            clouds.append(joint[0])
            size_parts.append(joint[1])
        label_points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
        sizes = np.concatenate(size_parts) if size_parts else np.zeros(0, dtype=np.int64)
    n = max(config.n_camera, config.n_dp3)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    as32 = np.ascontiguousarray(label_points, dtype=np.float32)
    picks = np.empty((T, n), dtype=np.int64)
    for t in range(T):  # fpsample holds the GIL: threads would not help
        picks[t] = farthest_point_sample(as32[offsets[t] : offsets[t + 1]], n, config.fps_start_idx, config.fps_height)
    picks += offsets[:T, None]
    return EpisodeClouds(
        label_points=label_points, label_sizes=sizes,
        camera=np.take(label_points, picks[:, : config.n_camera], axis=0),
        dp3=np.take(label_points, picks[:, : config.n_dp3], axis=0),
    )


def frame_clouds(
    depth: np.ndarray,
    depth_scale: float,
    K: np.ndarray,
    extrinsic: np.ndarray,
    config: CloudConfig = CloudConfig(),
    episode_id: str | None = None,
    frame: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame clouds of one depth frame: (label cloud Q_t (M, 3), camera (n_camera, 3),
    dp3 (n_dp3, 3)). Paper §III-A: unproject with intrinsics, transform with the extrinsic.
    ``episode_clouds`` of this one frame (the live path and the recorded path share it).

    Raises ValueError naming the episode and frame when nothing is left after cropping.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"field 'camera/depth': expected an (H, W) image, got shape {depth.shape}")
    c = episode_clouds(depth[None], depth_scale, K, extrinsic, config, episode_id, [frame])
    return c.label_points, c.camera[0], c.dp3[0]
