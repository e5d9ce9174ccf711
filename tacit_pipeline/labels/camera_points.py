"""Calibrated world-frame camera points (paper §III-A "Contact centroids and camera points").

The RGB-D depth image is unprojected with the camera intrinsics (pinhole: pixel (u, v) with depth
z maps to z * K^-1 [u, v, 1]) and transformed with the calibrated camera extrinsic
(camera-to-base, OpenCV axes), then cropped to the workspace box. ``unproject_depth``,
``transform_points`` and ``crop_box`` are the steps; ``cropped_world_points`` fuses them for one
frame (per-pixel world rays cached per calibration) and ``episode_world_points`` does the same for
a block of frames at once, pixels preselected with a per-calibration depth window of the crop box;
frame t of the block gives exactly ``cropped_world_points`` of frame t.
"""
from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=16)
def _pixel_rays_cached(k_bytes: bytes, height: int, width: int) -> np.ndarray:
    K = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    v, u = np.mgrid[0:height, 0:width]
    pix = np.stack([u.ravel(), v.ravel(), np.ones(height * width)], axis=0).astype(np.float64)
    rays = (np.linalg.inv(K) @ pix).T  # (H*W, 3), z component 1 for a pinhole K
    rays.setflags(write=False)
    return rays


def check_camera(depth, depth_scale, K) -> tuple[np.ndarray, np.ndarray]:
    """One depth image (H, W) and its intrinsics as arrays, or a one-line ValueError naming the field."""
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
    depth, K = check_camera(depth, depth_scale, K)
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
    depth, K = check_camera(depth, depth_scale, K)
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


def episode_world_points(depth: np.ndarray, depth_scale: float, K: np.ndarray, E: np.ndarray, box_min,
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
