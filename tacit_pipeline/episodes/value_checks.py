"""The values phase of the validator (docs/data-format.md, Validation rules): finite values,
plausible units for the declared dtype and scale (``check_values``, over blocks of frames with
``scan``), and the calibration physics (``calibration_checks``) in between.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from tacit_pipeline.episodes.calibration_checks import check_calibration
from tacit_pipeline.episodes.check_context import CheckContext, blocks, first_line
from tacit_pipeline.episodes.format import TIME_ARRAYS


def scan(ctx: CheckContext, p: str, bad: Callable[[np.ndarray], np.ndarray], expected: str, found: str) -> bool:
    """Fault ``p`` if ``bad(block)`` (bool, same leading axis) is true anywhere; names the count
    and the first frame. Returns False (and a fault) if a chunk cannot be decoded."""
    n, first = 0, None
    try:
        for start, block in blocks(ctx, p):
            mask = np.asarray(bad(block), dtype=bool)
            k = int(mask.sum())
            if k and first is None and mask.ndim:
                first = start + int(np.argmax(mask.reshape(mask.shape[0], -1).any(axis=1)))
            n += k
    except Exception as exc:  # noqa: BLE001 - zarr/codec errors of a damaged chunk
        ctx.fault(f"array '{p}'", f"expected decodable chunks, a chunk failed to decode ({first_line(exc)})")
        ctx.good.pop(p, None)
        return False
    if n:
        where = f", first at frame {first}" if p in TIME_ARRAYS else ""
        ctx.fault(f"array '{p}'", f"expected {expected}, found {n} {found}{where}")
        ctx.good.pop(p, None)
    return True


def check_values(ctx: CheckContext) -> None:
    """Finite values, plausible units for the declared dtype and scale, physical calibrations."""
    cfg = ctx.cfg
    for p in (
        "time",
        "camera/intrinsics",
        "camera/extrinsic",
        "tactile/taxel_positions",
        "tactile/sensor_to_fingertip",
        "robot/fingertip_poses",
        "robot/palm_pose",
        "robot/state",
        "robot/action",
        "tactile/depth",
        "tactile/force",
        "truth/objects",
    ):
        if p in ctx.good:
            scan(ctx, p, lambda b: ~np.isfinite(b), "finite values", "NaN or inf")
    for p in ("camera/depth", "camera/rgb", "tactile/valid"):  # decode the integer and boolean arrays too
        if p in ctx.good:
            scan(ctx, p, lambda b: np.zeros(b.shape[:1], bool), "", "")
    if "time" in ctx.good:
        t = np.asarray(ctx.good["time"][...], dtype=np.float64)
        if not (np.diff(t) > 0).all():
            ctx.fault(
                "array 'time'",
                f"expected strictly increasing seconds, first step back at frame {int(np.argmax(np.diff(t) <= 0)) + 1}",
            )
    if "camera/depth" in ctx.good:
        lo, hi = cfg.depth_range_m
        scale = float(ctx.good["camera/depth"].attrs["depth_scale"])
        scan(
            ctx,
            "camera/depth",
            lambda b: (b > 0) & ((b * scale < lo) | (b * scale > hi)),
            f"returns in [{lo}, {hi}] m at depth_scale {scale} (0 = no return)",
            "values outside (wrong unit or scale?)",
        )
    check_calibration(ctx)  # intrinsics, rigid transforms, taxel positions
    if "tactile/depth" in ctx.good:
        lo, hi = cfg.gel_depth_range_m
        scan(
            ctx,
            "tactile/depth",
            lambda b: (b < lo) | (b > hi),
            f"non-negative gel depth in metres within the gel's range [{lo}, {hi}] m",
            "values outside (negative, sign-flipped or not metres)",
        )
    if "tactile/force" in ctx.good:
        scan(ctx, "tactile/force", lambda b: b < 0, "non-negative normal force in newtons", "negative values")
    if "truth/objects" in ctx.good:
        scan(
            ctx,
            "truth/objects",
            lambda b: np.abs(np.linalg.norm(b[..., 3:], axis=-1) - 1) > 1e-3,
            "unit quaternions in columns 3:7",
            "other quaternions",
        )

