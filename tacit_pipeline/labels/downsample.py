"""Downsampling of the camera cloud (paper §III-A; docs/method.md): the voxel filter that makes the label
cloud Q_t and the farthest-point sample of the policy points drawn from it.

Determinism: the voxel grid is anchored at the world origin, voxels are emitted in sorted key
order (``voxel_filter`` per frame; ``voxel_means_by_frame`` for many frames at once, radix-sorted
keys, identical to it), and farthest-point sampling starts at a fixed index. Padding rule (N <= n
points in Q_t): all N points are ordered by farthest-point sampling and that order is repeated
cyclically until n indices exist. FPS is exact (QuickFPS), so a sample of k points is the prefix of
a sample of n >= k points from the same start. The fixed start index seeds fpsample's bucket FPS;
fpsample (1.0.x) does not necessarily return the seed itself.
"""
from __future__ import annotations

import fpsample
import numpy as np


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


def voxel_means_by_frame(xyz: np.ndarray, frame: np.ndarray, n_frames: int, voxel: float) -> tuple[np.ndarray,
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
