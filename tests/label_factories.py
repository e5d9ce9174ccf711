"""Synthetic episodes with known geometry and known contacts, for the label-chain tests.

Camera: pinhole K (fx = fy = 60, cx = 32, cy = 24) on a 64 x 48 image, 0.6 m above the
world origin looking straight down (camera-to-base R = diag(1, -1, -1)). Scene: the table
plane z = 0 and a sphere. Depth is rendered by exact ray casting through pixel centres at
integer (u, v), in millimetres (depth_scale 0.001).

Tactile: taxel grid with 1 mm pitch in the sensor frame, sensor 10 mm above the fingertip
origin along z, fingertip poses are pure translations. ``counts[t, s]`` taxels (the first
ones in raster order) of sensed stream s are pressed to 8.0 mm (rest 9.0 mm).
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.episodes.format import Episode

K = np.array([[60.0, 0.0, 32.0], [0.0, 60.0, 24.0], [0.0, 0.0, 1.0]])
HEIGHT, WIDTH = 48, 64
CAMERA_HEIGHT = 0.6
EXTRINSIC = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, CAMERA_HEIGHT], [0.0, 0.0, 0.0, 1.0]]
)
DEPTH_SCALE = 0.001
SPHERE_CENTRE = np.array([0.05, 0.0, 0.03])
SPHERE_RADIUS = 0.03
REST_DEPTH = 0.009
PRESSED_DEPTH = 0.008
SENSOR_OFFSET = np.array([0.0, 0.0, 0.01])


def taxel_grid() -> np.ndarray:
    i, j = np.meshgrid(np.arange(20), np.arange(15), indexing="ij")
    return np.stack([(i - 9.5) * 0.001, (j - 7.0) * 0.001, np.zeros_like(i, dtype=float)], axis=-1)


def intrinsics(scale: int = 1) -> np.ndarray:
    """K of the image upsampled ``scale`` times (same field of view)."""
    k = K.copy()
    k[:2] *= scale
    return k


def render_depth(centre=SPHERE_CENTRE, radius=SPHERE_RADIUS, plane_z: float = 0.0, scale: int = 1) -> np.ndarray:
    """uint16 depth (H * scale, W * scale) of the plane z = plane_z and one sphere."""
    v, u = np.mgrid[0 : HEIGHT * scale, 0 : WIDTH * scale]
    rays = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 0)
    r_cam = (np.linalg.inv(intrinsics(scale)) @ rays).T  # z component 1: the ray parameter is the depth
    d = r_cam @ EXTRINSIC[:3, :3].T
    o = EXTRINSIC[:3, 3]
    s = (plane_z - o[2]) / d[:, 2]
    oc = o - np.asarray(centre)
    a = np.sum(d * d, axis=1)
    b = 2.0 * d @ oc
    c = oc @ oc - radius**2
    disc = b * b - 4 * a * c
    hit = disc >= 0
    s_sphere = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0.0))) / (2 * a), np.inf)
    s = np.where(hit & (s_sphere > 0), np.minimum(s, s_sphere), s)
    return np.round(s / DEPTH_SCALE).astype(np.uint16).reshape(HEIGHT * scale, WIDTH * scale)


def default_fingertips(arms: int) -> np.ndarray:
    """Fingertip positions (4 * arms, 3): arm 0's thumb on top of the sphere."""
    top = SPHERE_CENTRE + np.array([0.0, 0.0, SPHERE_RADIUS]) - SENSOR_OFFSET
    pos = []
    for a in range(arms):
        for f in range(4):
            pos.append(top + np.array([0.03 * f, 0.12 * a, 0.0]))
    return np.asarray(pos)


def pressed_centroid(position: np.ndarray, k: int) -> np.ndarray:
    """World centroid of the first k raster-order taxels of a finger at ``position``."""
    return np.asarray(position) + SENSOR_OFFSET + taxel_grid().reshape(-1, 3)[:k].mean(axis=0)


def make_episode(
    counts: np.ndarray,
    valid: np.ndarray | None = None,
    arms: int = 1,
    fingertip_positions: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    episode_id: str = "synthetic-0",
    task: str = "ball",
    fps: float = 20.0,
    scale: int = 1,
) -> Episode:
    """An Episode with T = len(counts) frames; counts (T, 3 * arms) active taxels per stream;
    ``scale`` upsamples the image (same field of view)."""
    counts = np.asarray(counts, dtype=np.int64)
    T, S = counts.shape
    if S != 3 * arms:
        raise ValueError(f"make_episode: counts must have {3 * arms} streams, got {S}")
    valid = np.ones((T, S), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    pos = default_fingertips(arms) if fingertip_positions is None else np.asarray(fingertip_positions, dtype=float)
    poses = np.tile(np.eye(4), (T, 4 * arms, 1, 1))
    poses[:, :, :3, 3] = pos[None]
    tactile_depth = np.full((T, S, 20 * 15), REST_DEPTH, dtype=np.float32)
    force = np.zeros((T, S, 20 * 15), dtype=np.float32)
    cells = np.arange(300)
    pressed = cells[None, None, :] < counts[:, :, None]
    tactile_depth[pressed] = PRESSED_DEPTH
    force[pressed] = 0.5
    s2f = np.tile(np.eye(4), (S, 1, 1))
    s2f[:, :3, 3] = SENSOR_OFFSET
    img = render_depth(scale=scale) if depth is None else depth
    depth_stack = np.broadcast_to(img, (T,) + img.shape).copy()
    state = np.tile(np.linspace(0, 1, 23 * arms, dtype=np.float32), (T, 1)) + np.arange(T, dtype=np.float32)[:, None]
    return Episode(
        episode_id=episode_id,
        task=task,
        fps=fps,
        arms=arms,
        placement=0,
        source="sim",
        time=np.arange(T) / fps,
        depth=depth_stack,
        depth_scale=DEPTH_SCALE,
        rgb=np.zeros((T,) + img.shape + (3,), dtype=np.uint8),
        intrinsics=intrinsics(scale),
        extrinsic=EXTRINSIC.copy(),
        tactile_depth=tactile_depth.reshape(T, S, 20, 15),
        tactile_force=force.reshape(T, S, 20, 15),
        tactile_valid=valid,
        taxel_positions=taxel_grid(),
        sensor_to_fingertip=s2f,
        fingertip_poses=poses,
        palm_pose=np.tile(np.eye(4), (T, arms, 1, 1)),
        state=state,
        action=state + 0.5,
    )


def schedule(n_frames: int, streams: int, runs: list[tuple[int, int, int, int]]) -> np.ndarray:
    """counts (T, streams) with ``cells`` active on ``stream`` over frames [start, stop)
    for each (start, stop, stream, cells) in ``runs``."""
    counts = np.zeros((n_frames, streams), dtype=np.int64)
    for start, stop, stream, cells in runs:
        counts[start:stop, stream] = cells
    return counts
