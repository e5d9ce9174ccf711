"""Calibrated world-frame camera clouds (paper §III-A "Contact centroids and camera points").

The RGB-D depth image is unprojected with the camera intrinsics and transformed with the
calibrated camera extrinsic (camera-to-base, OpenCV axes). The cropped cloud is voxelised
into the label-generation cloud Q_t (denser than the policy cloud, SPEC §3); the policy's
camera points (600, A2/TACIT) and DP3 points (1500, A1) are farthest-point samples drawn
from Q_t, so every policy point is also a point of Q_t.

Determinism: the voxel grid is anchored at the world origin, voxels are emitted in sorted
key order, and farthest-point sampling starts at a fixed index. Padding rule (N <= n points
in Q_t): all N points are ordered by farthest-point sampling and that order is repeated
cyclically until n indices exist. FPS is exact (QuickFPS), so a sample of k points is the
prefix of a sample of n >= k points from the same start; ``frame_clouds`` samples once
(max(n_camera, n_dp3)) and takes both clouds as prefixes. The fixed start index seeds
fpsample's bucket FPS; fpsample (1.0.x) does not necessarily return the seed itself.
Optional open3d statistical outlier removal (off by default) runs on the cropped cloud
before voxelisation.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import fpsample
import numpy as np


@dataclass(frozen=True)
class CloudConfig:
    """Camera-cloud parameters (SPEC §2-4)."""

    crop_min: tuple[float, float, float] = (-1.0, -1.0, -0.1)  # workspace box, world (m)
    crop_max: tuple[float, float, float] = (1.5, 1.0, 1.5)
    voxel_size: float = 0.005  # label cloud Q_t voxel edge (m)
    n_camera: int = 600  # A2 / TACIT camera points
    n_dp3: int = 1500  # A1 DP3 points (handover: 2400)
    fps_start_idx: int = 0  # fixed start index of farthest-point sampling
    fps_height: int = 6  # fpsample bucket-FPS KD-tree height h (bucket size 2**h); 6-7 fastest on ~40k-point sim clouds
    outlier_removal: bool = False  # optional open3d statistical outlier removal
    outlier_neighbors: int = 20
    outlier_std_ratio: float = 2.0


def _where(episode_id: str | None, frame: int | None) -> str:
    parts = []
    if episode_id is not None:
        parts.append(f"episode {episode_id}")
    if frame is not None:
        parts.append(f"frame {frame}")
    return (", ".join(parts) + ": ") if parts else ""


@functools.lru_cache(maxsize=16)
def _pixel_rays_cached(k_bytes: bytes, height: int, width: int) -> np.ndarray:
    K = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    v, u = np.mgrid[0:height, 0:width]
    pix = np.stack([u.ravel(), v.ravel(), np.ones(height * width)], axis=0).astype(np.float64)
    rays = (np.linalg.inv(K) @ pix).T  # (H*W, 3), z component 1 for a pinhole K
    rays.setflags(write=False)
    return rays


def _check_camera(depth, depth_scale, K) -> tuple[np.ndarray, np.ndarray]:
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"field 'camera/depth': expected an (H, W) image, got shape {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"field 'camera/intrinsics': expected a finite (3, 3) matrix, got shape {K.shape}")
    if not np.isfinite(depth_scale) or depth_scale <= 0:
        raise ValueError(f"field 'depth_scale': expected a positive number of metres per unit, got {depth_scale}")
    return depth, K


def unproject_depth(depth: np.ndarray, depth_scale: float, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) of the valid returns of one depth image (0 = no return).

    Pinhole model (paper §III-A): pixel (u, v) with depth z maps to z * K^-1 [u, v, 1].
    Points are returned in row-major pixel order.
    """
    depth, K = _check_camera(depth, depth_scale, K)
    rays = _pixel_rays_cached(np.ascontiguousarray(K).tobytes(), depth.shape[0], depth.shape[1])
    flat = depth.ravel()
    idx = np.flatnonzero(flat)
    z = flat[idx].astype(np.float64) * float(depth_scale)
    return rays[idx] * z[:, None]


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply the homogeneous transform ``T`` (4, 4) to points (..., 3)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"transform: expected a (4, 4) matrix, got shape {T.shape}")
    pts = np.asarray(pts, dtype=np.float64)
    return pts @ T[:3, :3].T + T[:3, 3]


def _box_mask(x: np.ndarray, y: np.ndarray, z: np.ndarray, lo, hi) -> np.ndarray:
    keep = (x >= lo[0]) & (x <= hi[0])
    keep &= (y >= lo[1]) & (y <= hi[1])
    keep &= (z >= lo[2]) & (z <= hi[2])
    return keep


def crop_box(points: np.ndarray, box_min, box_max) -> np.ndarray:
    """Points inside the closed axis-aligned box [box_min, box_max]."""
    points = np.asarray(points, dtype=np.float64)
    return points[_box_mask(points[:, 0], points[:, 1], points[:, 2], box_min, box_max)]


@functools.lru_cache(maxsize=16)
def _world_rays_cached(k_bytes: bytes, e_bytes: bytes, height: int, width: int) -> np.ndarray:
    E = np.frombuffer(e_bytes, dtype=np.float64).reshape(4, 4)
    rays = np.ascontiguousarray((_pixel_rays_cached(k_bytes, height, width) @ E[:3, :3].T).T)  # (3, H*W)
    rays.setflags(write=False)
    return rays


def cropped_world_points(depth: np.ndarray, depth_scale: float, K: np.ndarray, extrinsic: np.ndarray, box_min, box_max) -> np.ndarray:
    """``crop_box(transform_points(extrinsic, unproject_depth(depth, depth_scale, K)), ...)``
    fused in one pass (per-pixel world rays are cached per calibration); equal to that
    composition up to floating-point rounding. Points (N, 3) in row-major pixel order."""
    depth, K = _check_camera(depth, depth_scale, K)
    E = np.asarray(extrinsic, dtype=np.float64)
    if E.shape != (4, 4) or not np.all(np.isfinite(E)):
        raise ValueError(f"field 'camera/extrinsic': expected a finite (4, 4) matrix, got shape {E.shape}")
    wr = _world_rays_cached(np.ascontiguousarray(K).tobytes(), np.ascontiguousarray(E).tobytes(), depth.shape[0], depth.shape[1])
    flat = depth.ravel()
    idx = np.flatnonzero(flat)
    z = flat[idx].astype(np.float64) * float(depth_scale)
    x = wr[0][idx] * z + E[0, 3]
    y = wr[1][idx] * z + E[1, 3]
    w = wr[2][idx] * z + E[2, 3]
    keep = _box_mask(x, y, w, box_min, box_max)
    return np.stack([x[keep], y[keep], w[keep]], axis=1)


def voxel_filter(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel: the mean of the points in it.

    The grid is anchored at the world origin (voxel index floor(p / voxel)); voxels are
    returned in lexicographic (x, y, z) index order, so the result is deterministic.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] == 0:
        return points.reshape(0, 3)
    if not voxel > 0:
        raise ValueError(f"field 'voxel_size': expected a positive size in metres, got {voxel}")
    cols = [np.floor(points[:, d] * (1.0 / voxel)).astype(np.int64) for d in range(3)]
    ext = []
    for c in cols:
        lo = c.min()
        c -= lo
        ext.append(int(c.max()) + 1)
    flat = (cols[0] * ext[1] + cols[1]) * ext[2] + cols[2]
    cells = ext[0] * ext[1] * ext[2]
    if cells <= max(8 * points.shape[0], 1 << 20):  # dense grid: bincount in key order
        counts = np.bincount(flat, minlength=cells)
        occupied = np.flatnonzero(counts)
        inverse, n = flat, counts[occupied]
        pick = occupied
    else:  # sparse: sort the keys
        _, inverse, n = np.unique(flat, return_inverse=True, return_counts=True)
        pick = None
        cells = n.shape[0]
    out = np.empty((n.shape[0], 3), dtype=np.float64)
    for d in range(3):
        sums = np.bincount(inverse, weights=points[:, d], minlength=cells)
        out[:, d] = (sums if pick is None else sums[pick]) / n
    return out


def farthest_point_sample(points: np.ndarray, n: int, start_idx: int = 0, height: int = 6) -> np.ndarray:
    """Indices (n,) of a farthest-point sample of ``points`` (fpsample bucket FPS, "QuickFPS").

    Deterministic for a fixed ``start_idx``. The KD-tree height is clamped so that the
    bucket size 2**h never exceeds the number of points. With N <= n points, the FPS order
    of all N points is repeated cyclically to length n (see module docstring).
    """
    points = np.asarray(points)
    N = int(points.shape[0])
    if N == 0:
        raise ValueError("farthest_point_sample: expected at least one point, got an empty cloud")
    if n < 1:
        raise ValueError(f"farthest_point_sample: expected n >= 1, got {n}")
    if N == 1:
        return np.zeros(n, dtype=np.int64)
    h = int(max(1, min(height, int(np.floor(np.log2(N))))))
    start = int(start_idx) % N
    k = min(n, N)
    idx = fpsample.bucket_fps_kdline_sampling(np.ascontiguousarray(points, dtype=np.float32), k, h, start_idx=start)
    idx = np.asarray(idx, dtype=np.int64)
    return idx if k == n else np.resize(idx, n)


def _outlier_filter(points: np.ndarray, config: CloudConfig) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, kept = pcd.remove_statistical_outlier(nb_neighbors=config.outlier_neighbors, std_ratio=config.outlier_std_ratio)
    return points[np.sort(np.asarray(kept, dtype=np.int64))]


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

    Raises ValueError naming the episode and frame when nothing is left after cropping.
    """
    world = cropped_world_points(depth, depth_scale, K, extrinsic, config.crop_min, config.crop_max)
    if config.outlier_removal and world.shape[0] > config.outlier_neighbors:
        world = _outlier_filter(world, config)
    if world.shape[0] == 0:
        raise ValueError(
            f"{_where(episode_id, frame)}field 'camera/depth': expected points inside the crop box "
            f"{tuple(config.crop_min)}..{tuple(config.crop_max)}, got an empty cloud"
        )
    label_cloud = voxel_filter(world, config.voxel_size)
    idx = farthest_point_sample(label_cloud, max(config.n_camera, config.n_dp3), config.fps_start_idx, config.fps_height)
    return label_cloud, label_cloud[idx[: config.n_camera]], label_cloud[idx[: config.n_dp3]]
