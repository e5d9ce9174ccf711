"""Distances from world points to the movable objects' surfaces (the label-accuracy benchmark's truth).

Sphere for the ball and the fruits, box for the peg (peg, peg_grid) and the cubes, the jug's cylinder body and
handle box, each from the object's (7,) truth pose; dispatched on the task's scene family. Pure numpy.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.sim.families import scene
from tacit_pipeline.sim.rules import quat_to_mat
from tacit_pipeline.sim.task_config import TaskConfig


def _sphere_distance(pose7, p, radius) -> np.ndarray:
    return np.abs(np.linalg.norm(p - pose7[:3], axis=1) - radius)


def _box_distance(pose7, p, half) -> np.ndarray:
    local = (p - pose7[:3]) @ quat_to_mat(pose7[3:])
    q = np.abs(local) - np.asarray(half)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)


def _jug_distance(pose7, p, cfg: TaskConfig) -> np.ndarray:
    """Unsigned distance to the jug: the nearer of its cylinder body's and its handle box's surfaces (the thin
    bridge between them is left out)."""
    R = quat_to_mat(pose7[3:])
    local = (p - pose7[:3]) @ R
    radial = np.linalg.norm(local[:, :2], axis=1) - cfg.jug_radius
    axial = np.abs(local[:, 2]) - cfg.jug_half_height
    q = np.stack([radial, axial], axis=1)
    body = np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(np.max(q, axis=1), 0.0))
    hz = cfg.jug_handle_half[2]
    centre = pose7[:3] + R @ np.array([cfg.jug_handle_offset, 0.0, cfg.jug_half_height - hz])
    handle = _box_distance(np.concatenate([centre, pose7[3:]]), p, cfg.jug_handle_half)
    return np.minimum(body, handle)


def surface_distance(task: str, pose7: np.ndarray, points: np.ndarray, cfg: TaskConfig, obj: int = 0) -> np.ndarray:
    """Unsigned distance (N,) from world points (N,3) to the surface of movable object ``obj``
    (sphere for the ball and the fruits, box for the peg (peg, peg_grid) and the cubes), from its (7,) truth pose."""
    s = scene(task)
    p = np.atleast_2d(np.asarray(points, float))
    pose7 = np.asarray(pose7, float)
    if s == "ball":
        return _sphere_distance(pose7, p, cfg.ball_radius)
    if s == "fruit":
        return _sphere_distance(pose7, p, (cfg.orange_radius, cfg.lime_radius)[obj])
    if s == "cube":
        return _box_distance(pose7, p, (cfg.cube_half,) * 3)
    if s == "handover":
        return _jug_distance(pose7, p, cfg)
    return _box_distance(pose7, p, cfg.peg_half)


def nearest_surface_distance(task: str, poses: np.ndarray, points: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Distance (N,) from world points to the nearest movable object's surface; ``poses`` (K, 7)."""
    poses = np.atleast_2d(np.asarray(poses, float))
    return np.min([surface_distance(task, pose, points, cfg, k) for k, pose in enumerate(poses)], axis=0)
