"""Calibrated world-frame camera clouds (paper §III-A "Contact centroids and camera points").

The RGB-D depth image is unprojected with the camera intrinsics and transformed with the
calibrated camera extrinsic (camera-to-base, OpenCV axes). The cropped cloud is voxelised
into the label-generation cloud Q_t (denser than the policy cloud, SPEC §3); the policy's
camera points (600, A2/TACIT) and DP3 points (1500, A1) are farthest-point samples drawn
from Q_t, so every policy point is also a point of Q_t.

Speed: ``episode_clouds`` runs unprojection, crop and voxelisation over chunks of frames at
once (pixels are preselected with a per-calibration depth window of the crop box, voxel keys
are radix-sorted) and FPS per frame; every frame's result is identical to the per-frame
composition ``cropped_world_points`` -> ``voxel_filter`` -> ``farthest_point_sample``, and
``frame_clouds`` (the live path) is ``episode_clouds`` of one frame.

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

import dataclasses
import functools
from dataclasses import dataclass

import fpsample
import numpy as np

# Crop of an episode that names no workspace box: the whole room around the robot base (keeps everything).
ROOM_MIN = (-1.0, -1.0, -0.1)
ROOM_MAX = (1.5, 1.0, 1.5)


@dataclass(frozen=True)
class CloudConfig:
    """Camera-cloud parameters (SPEC §2-4)."""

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


def cropped_world_points(depth: np.ndarray, depth_scale: float, K: np.ndarray, extrinsic: np.ndarray, box_min,
                         box_max) -> np.ndarray:
    """``crop_box(transform_points(extrinsic, unproject_depth(depth, depth_scale, K)), ...)``
    fused in one pass (per-pixel world rays are cached per calibration); equal to that
    composition up to floating-point rounding. Points (N, 3) in row-major pixel order."""
    depth, K = _check_camera(depth, depth_scale, K)
    E = np.asarray(extrinsic, dtype=np.float64)
    if E.shape != (4, 4) or not np.all(np.isfinite(E)):
        raise ValueError(f"field 'camera/extrinsic': expected a finite (4, 4) matrix, got shape {E.shape}")
    wr = _world_rays_cached(np.ascontiguousarray(K).tobytes(), np.ascontiguousarray(E).tobytes(), depth.shape[0],
                            depth.shape[1])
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


@functools.lru_cache(maxsize=16)
def _depth_windows_cached(k_bytes: bytes, e_bytes: bytes, height: int, width: int, scale: float,
                          box: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel depth-unit window [lo, hi] (uint16, each (H*W,)) outside which the pixel's
    world point cannot lie in the crop box. The ray-box interval is widened (1e-9 m over the
    ray slope, then one depth unit), so it is a superset: the exact box test still decides."""
    E = np.frombuffer(e_bytes, dtype=np.float64).reshape(4, 4)
    wr = _world_rays_cached(k_bytes, e_bytes, height, width)  # (3, H*W)
    lo = np.zeros(height * width)
    hi = np.full(height * width, np.inf)
    box_min, box_max = box
    with np.errstate(divide="ignore", invalid="ignore"):
        for d in range(3):
            r, t = wr[d], E[d, 3]
            flat = np.abs(r) < 1e-12  # ray (nearly) parallel to the slab: inside for all z or none
            a = (box_min[d] - t) / r
            b = (box_max[d] - t) / r
            near = np.where(r > 0, a, b) - 1e-9 / np.abs(r)
            far = np.where(r > 0, b, a) + 1e-9 / np.abs(r)
            inside = (t >= box_min[d] - 1e-9) & (t <= box_max[d] + 1e-9)
            near = np.where(flat, np.where(inside, 0.0, np.inf), near)
            far = np.where(flat, np.where(inside, np.inf, -np.inf), far)
            lo = np.maximum(lo, near)
            hi = np.minimum(hi, far)
    d_lo = np.floor(np.clip(lo / scale, 0.0, 70000.0)) - 1.0
    d_hi = np.ceil(np.clip(hi / scale, -1.0, 70000.0)) + 1.0
    d_lo = np.clip(d_lo, 1.0, 65535.0)  # depth 0 is no return
    d_hi = np.clip(d_hi, 0.0, 65535.0)
    empty = d_lo > d_hi  # no depth can land in the box: lo > hi never matches
    d_lo[empty], d_hi[empty] = 65535.0, 0.0
    out_lo, out_hi = d_lo.astype(np.uint16), d_hi.astype(np.uint16)
    out_lo.setflags(write=False)
    out_hi.setflags(write=False)
    return out_lo, out_hi


def _episode_world_points(depth: np.ndarray, depth_scale: float, K: np.ndarray, E: np.ndarray, box_min,
                          box_max) -> tuple[np.ndarray, np.ndarray]:
    """World points inside the crop box of every frame of ``depth`` (T, H, W) as rows x, y, z
    (3, N), frame-major and row-major pixel order within a frame, and the frame of each
    point (N,). Every coordinate is computed with the same floating-point operations as in
    ``cropped_world_points``, so frame t's points equal ``cropped_world_points(depth[t], ...)``;
    pixels are preselected with the cached per-pixel depth window of the crop box."""
    T, H, W = depth.shape
    HW = H * W
    k_bytes, e_bytes = np.ascontiguousarray(K).tobytes(), np.ascontiguousarray(E).tobytes()
    wr = _world_rays_cached(k_bytes, e_bytes, H, W)
    flat = np.ascontiguousarray(depth).reshape(T * HW)
    if flat.dtype == np.uint16:  # the window is in uint16 depth units; other dtypes: every return
        box = (tuple(float(v) for v in box_min), tuple(float(v) for v in box_max))
        d_lo, d_hi = _depth_windows_cached(k_bytes, e_bytes, H, W, float(depth_scale), box)
        frames = flat.reshape(T, HW)
        idx = np.flatnonzero((frames >= d_lo) & (frames <= d_hi))
    else:
        idx = np.flatnonzero(flat)
    frame, pix = np.divmod(idx, HW)
    z = flat[idx].astype(np.float64) * float(depth_scale)
    x = wr[0][pix] * z + E[0, 3]
    y = wr[1][pix] * z + E[1, 3]
    w = wr[2][pix] * z + E[2, 3]
    keep = _box_mask(x, y, w, box_min, box_max)
    n = int(np.count_nonzero(keep))
    out = np.empty((3, n), dtype=np.float64)
    for d, c in enumerate((x, y, w)):
        np.compress(keep, c, out=out[d])
    return out, np.compress(keep, frame)


def _sorted_order(key: np.ndarray) -> np.ndarray:
    """A permutation sorting the non-negative int64 ``key`` ascending: LSD radix sort in
    16-bit digits, each pass numpy's stable (radix) argsort of uint16."""
    bits = max(int(key.max()).bit_length(), 1) if key.size else 1
    order = None
    for shift in range(0, bits, 16):
        digit = ((key if order is None else key[order]) >> shift).astype(np.uint16)  # keeps the low 16 bits
        step = np.argsort(digit, kind="stable")
        order = step if order is None else order[step]
    return order


def _voxel_means_by_frame(xyz: np.ndarray, frame: np.ndarray, n_frames: int, voxel: float) -> tuple[np.ndarray,
                                                                                                    np.ndarray] | None:
    """``voxel_filter`` of every frame's points (rows x, y, z (3, N), frame of each (N,)) at
    once: voxels (M, 3) frame-major, each frame's voxels in lexicographic index order, and
    voxels per frame (n_frames,). Each voxel mean is the same float64 sum (in point order)
    over the same count as in ``voxel_filter``, so the result is identical to it. None when
    the joint key would overflow int64."""
    if xyz.shape[1] == 0:
        return np.zeros((0, 3)), np.zeros(n_frames, dtype=np.int64)
    key = frame.astype(np.int64)
    top = int(key.max()) + 1
    for d in range(3):
        c = np.floor(xyz[d] * (1.0 / voxel)).astype(np.int64)
        lo = int(c.min())
        ext = int(c.max()) - lo + 1
        top *= ext
        if top >= 2**62:
            return None
        c -= lo
        key *= ext
        key += c
    order = _sorted_order(key)
    sk = key[order]
    first = np.empty(sk.shape[0], dtype=bool)
    first[0] = True
    np.not_equal(sk[1:], sk[:-1], out=first[1:])
    inverse = np.empty(sk.shape[0], dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    cells = int(np.count_nonzero(first))
    n = np.bincount(inverse, minlength=cells)
    out = np.empty((cells, 3), dtype=np.float64)
    for d in range(3):
        out[:, d] = np.bincount(inverse, weights=xyz[d], minlength=cells) / n
    return out, np.bincount(frame[order[first]], minlength=n_frames).astype(np.int64)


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
    _, K = _check_camera(depth[0] if depth.shape[0] else np.zeros(depth.shape[1:]), depth_scale, K)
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
            xyz, frame = _episode_world_points(block, depth_scale, K, E, config.crop_min, config.crop_max)
            per_frame = np.bincount(frame, minlength=block.shape[0])
            if np.any(per_frame == 0):
                raise _empty_cloud_error(config, episode_id, names[f0 + int(np.argmin(per_frame > 0))])
            joint = _voxel_means_by_frame(xyz, frame, block.shape[0], config.voxel_size)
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
