"""The calibration physics of an episode store (docs/data-format.md, Validation rules), part of
the validator's values phase: a pinhole camera matrix (``check_intrinsics``), proper rigid
transforms within reach for the camera extrinsic, the sensor mounts and the poses
(``rigid_faults``), and taxel centres in metres near their sensor (``check_taxel_positions``).
"""

from __future__ import annotations

import numpy as np

from tacit_pipeline.episodes.check_context import CheckContext, blocks
from tacit_pipeline.episodes.format import TIME_ARRAYS


def rigid_faults(ctx: CheckContext, p: str, max_translation: float) -> None:
    """The trailing (4, 4) matrices of ``p`` are proper rigid transforms (R^T R = I, det R = +1,
    bottom row 0 0 0 1, translation within ``max_translation``)."""
    cfg = ctx.cfg
    worst, frame, bottom_bad, far = 0.0, None, 0, 0
    for start, block in blocks(ctx, p):
        M = np.asarray(block, dtype=np.float64).reshape(-1, 4, 4)
        per = M.shape[0] // max(1, block.shape[0]) if p in TIME_ARRAYS else 1
        R = M[:, :3, :3]
        dev = np.maximum(
            np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2)), np.abs(np.linalg.det(R) - 1.0)
        )
        if len(dev) and dev.max() > worst:
            worst = float(dev.max())
            if worst > cfg.rotation_tol and frame is None and p in TIME_ARRAYS:
                frame = start + int(np.argmax(dev > cfg.rotation_tol)) // per
        bottom_bad += int((np.abs(M[:, 3, :] - [0.0, 0.0, 0.0, 1.0]) > cfg.rotation_tol).any(axis=1).sum())
        far += int((np.abs(M[:, :3, 3]) > max_translation).any(axis=1).sum())
    at = f", first at frame {frame}" if frame is not None else ""
    if bottom_bad:
        ctx.fault(
            f"array '{p}'", f"expected bottom row [0, 0, 0, 1] in every 4x4 transform, found {bottom_bad} that differ"
        )
    if worst > cfg.rotation_tol:
        ctx.fault(
            f"array '{p}'",
            f"expected proper rotations (R^T R = I, det R = +1), worst deviation {worst:.2e}{at} "
            "(a reflection or a non-rigid matrix)",
        )
    if far:
        ctx.fault(f"array '{p}'", f"expected translations within {max_translation} m, found {far} further")


def check_intrinsics(ctx: CheckContext) -> None:
    """``camera/intrinsics`` is a pinhole K: positive focal lengths, the principal point inside the
    image, no skew and last row [0, 0, 1]."""
    if "camera/intrinsics" in ctx.good:
        K = np.asarray(ctx.good["camera/intrinsics"][...])
        problems = []
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            problems.append(f"focal lengths fx={K[0, 0]:g}, fy={K[1, 1]:g} (expected > 0)")
        if not (0 < K[0, 2] < ctx.W and 0 < K[1, 2] < ctx.H):
            problems.append(f"principal point ({K[0, 2]:g}, {K[1, 2]:g}) outside the {ctx.W}x{ctx.H} image")
        if not (np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0):
            problems.append(
                f"skew K[0,1]={K[0, 1]:g}, K[1,0]={K[1, 0]:g} and last row {K[2].tolist()} "
                "(expected 0, 0 and [0, 0, 1])"
            )
        if problems:
            ctx.fault("array 'camera/intrinsics'", "expected a pinhole K, found " + "; ".join(problems))


def check_taxel_positions(ctx: CheckContext) -> None:
    """Taxel centres within ``ValidationConfig.max_mount_offset`` of the sensor origin (metres)."""
    cfg = ctx.cfg
    if "tactile/taxel_positions" in ctx.good:
        far = int((np.abs(np.asarray(ctx.good["tactile/taxel_positions"][...])) > cfg.max_mount_offset).any(-1).sum())
        if far:
            ctx.fault(
                "array 'tactile/taxel_positions'",
                f"expected taxel centres within {cfg.max_mount_offset} m of the "
                f"sensor origin (metres), found {far} further (millimetres?)",
            )


def check_calibration(ctx: CheckContext) -> None:
    """Every calibration check of the values phase, in its order: intrinsics, the rigid transforms
    (extrinsic, sensor mounts, fingertip and palm poses), taxel positions."""
    cfg = ctx.cfg
    check_intrinsics(ctx)
    for p, reach in (
        ("camera/extrinsic", cfg.max_translation),
        ("tactile/sensor_to_fingertip", cfg.max_mount_offset),
        ("robot/fingertip_poses", cfg.max_translation),
        ("robot/palm_pose", cfg.max_translation),
    ):
        if p in ctx.good:
            rigid_faults(ctx, p, reach)
    check_taxel_positions(ctx)
