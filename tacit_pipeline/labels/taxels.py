"""Tactile taxels in the world frame and the six-channel visuotactile cloud.

Paper §III-A: the calibrated 20 x 15 sensor grid is transformed by the fixed
sensor-to-fingertip calibration and the recorded fingertip pose. Paper §IV-C / docs/method.md:
six channels x, y, z, force, visual_mask, tactile_mask (camera points first).
"""
from __future__ import annotations

import numpy as np

CHANNELS = ("x", "y", "z", "force", "visual_mask", "tactile_mask")


def tactile_world_points(
    fingertip_poses: np.ndarray,
    sensor_to_fingertip: np.ndarray,
    taxel_positions: np.ndarray,
    fingertip_index: np.ndarray,
) -> np.ndarray:
    """World taxel positions (T, S, 300, 3) (paper §III-A):
    ``fingertip_poses[t, fingertip_index[s]] @ sensor_to_fingertip[s] @ [taxel, 1]``.

    Shapes: fingertip_poses (T, F, 4, 4), sensor_to_fingertip (S, 4, 4),
    taxel_positions (20, 15, 3) in the sensor frame, fingertip_index (S,).
    """
    poses = np.asarray(fingertip_poses, dtype=np.float64)
    s2f = np.asarray(sensor_to_fingertip, dtype=np.float64)
    taxels = np.asarray(taxel_positions, dtype=np.float64)
    fidx = np.asarray(fingertip_index, dtype=np.int64)
    if poses.ndim != 4 or poses.shape[-2:] != (4, 4):
        raise ValueError(f"field 'robot/fingertip_poses': expected (T, F, 4, 4), got shape {poses.shape}")
    if s2f.ndim != 3 or s2f.shape[-2:] != (4, 4) or s2f.shape[0] != fidx.shape[0]:
        raise ValueError(
            f"field 'tactile/sensor_to_fingertip': expected ({fidx.shape[0]}, 4, 4), got shape {s2f.shape}"
        )
    if taxels.shape[-1] != 3:
        raise ValueError(f"field 'tactile/taxel_positions': expected (20, 15, 3), got shape {taxels.shape}")
    M = poses[:, fidx] @ s2f  # (T, S, 4, 4) sensor-to-world
    flat = taxels.reshape(-1, 3)
    return np.einsum("tsij,nj->tsni", M[..., :3, :3], flat) + M[:, :, None, :3, 3]


def six_channel_cloud(camera_xyz: np.ndarray, tactile_xyz: np.ndarray, tactile_force: np.ndarray) -> np.ndarray:
    """Six-channel cloud (..., Nc + Nt, 6) float32: camera points first (force 0, visual
    mask 1), then tactile points (their force, tactile mask 1). docs/method.md channel order.

    Shapes: camera_xyz (..., Nc, 3), tactile_xyz (..., Nt, 3), tactile_force (..., Nt); the
    leading (batch / time) axes must agree.
    """
    camera_xyz = np.asarray(camera_xyz, dtype=np.float32)
    tactile_xyz = np.asarray(tactile_xyz, dtype=np.float32)
    force = np.asarray(tactile_force, dtype=np.float32)
    if camera_xyz.shape[-1] != 3 or tactile_xyz.shape[-1] != 3:
        raise ValueError(
            f"six_channel_cloud: expected xyz arrays (..., N, 3), got {camera_xyz.shape} and {tactile_xyz.shape}"
        )
    if force.shape != tactile_xyz.shape[:-1]:
        raise ValueError(
            f"field 'tactile/force': expected shape {tactile_xyz.shape[:-1]} (one value per taxel), got {force.shape}"
        )
    lead = camera_xyz.shape[:-2]
    if tactile_xyz.shape[:-2] != lead:
        raise ValueError(f"six_channel_cloud: leading axes differ: {lead} vs {tactile_xyz.shape[:-2]}")
    nc, nt = camera_xyz.shape[-2], tactile_xyz.shape[-2]
    out = np.zeros(lead + (nc + nt, 6), dtype=np.float32)
    out[..., :nc, :3] = camera_xyz
    out[..., :nc, 4] = 1.0
    out[..., nc:, :3] = tactile_xyz
    out[..., nc:, 3] = force
    out[..., nc:, 5] = 1.0
    return out
