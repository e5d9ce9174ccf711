"""The checks of an episode store's layout and metadata (docs/data-format.md, Validation rules):
phase 1 attributes (``check_attributes``), phase 2 structure: arrays, shapes, dtypes
(``check_structure``, ``expected_shapes``), phase 3 integrity: the chunk manifest
(``check_integrity``), and phase 5 semantics: id, task, timestamps against fps
(``check_semantics``). Each records its faults in the ``CheckContext``; ``validate`` runs them.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import zarr

from tacit_pipeline.common.integrity import MANIFEST_ATTR, chunk_faults
from tacit_pipeline.episodes.check_context import CheckContext
from tacit_pipeline.episodes.format import (
    DTYPES,
    FINGERTIPS,
    FORMAT,
    FORMAT_VERSION,
    JOINTS_PER_ARM,
    READABLE_VERSIONS,
    SENSED,
    TAXEL_GRID,
    is_safe_episode_id,
)


def expected_shapes(T: int, H: int, W: int, arms: int, K: int | None) -> dict[str, tuple[int, ...]]:
    """The documented shape of every array of an episode of T frames, H x W images, ``arms`` arms and
    K objects (None: no ``truth/objects``)."""
    S = len(SENSED) * arms
    F = len(FINGERTIPS) * arms
    D = JOINTS_PER_ARM * arms
    shapes = {
        "time": (T,),
        "camera/depth": (T, H, W),
        "camera/rgb": (T, H, W, 3),
        "camera/intrinsics": (3, 3),
        "camera/extrinsic": (4, 4),
        "tactile/depth": (T, S) + TAXEL_GRID,
        "tactile/force": (T, S) + TAXEL_GRID,
        "tactile/valid": (T, S),
        "tactile/taxel_positions": TAXEL_GRID + (3,),
        "tactile/sensor_to_fingertip": (S, 4, 4),
        "robot/fingertip_poses": (T, F, 4, 4),
        "robot/palm_pose": (T, arms, 4, 4),
        "robot/state": (T, D),
        "robot/action": (T, D),
    }
    if K is not None:
        shapes["truth/objects"] = (T, K, 7)
    return shapes


# ---------------------------------------------------------------- phase 1: attributes


def check_attributes(ctx: CheckContext) -> None:
    """Root attributes present with the documented values (data-format.md, Root attributes)."""
    a, cfg = ctx.attrs, ctx.cfg

    def need(key: str, ok: Callable[[Any], bool], expected: str) -> bool:
        if key not in a:
            ctx.fault(f"attribute '{key}'", f"missing, expected {expected}")
            return False
        try:
            good = bool(ok(a[key]))
        except Exception:  # noqa: BLE001 - a value of the wrong kind is simply not ok
            good = False
        if not good:
            ctx.fault(f"attribute '{key}'", f"expected {expected}, got {a[key]!r}")
        return good

    need("format", lambda v: v == FORMAT, repr(FORMAT))
    if (
        need("format_version", lambda v: v in READABLE_VERSIONS, f"one of {READABLE_VERSIONS}")
        and a["format_version"] < FORMAT_VERSION
    ):
        ctx.warn(
            "attribute 'format_version'",
            f"{a['format_version']}: written without a chunk manifest, so a lost "
            f"chunk reads as zeros undetected; rewrite it with write_episode (version {FORMAT_VERSION})",
        )
    need("episode_id", is_safe_episode_id, "a plain file name (letters, digits, '.', '_', '-')")
    need("task", lambda v: isinstance(v, str) and v != "", "a non-empty task name")
    need(
        "fps",
        lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and float(v) in cfg.expected_fps,
        f"one of {cfg.expected_fps}",
    )
    if need("arms", lambda v: v in (1, 2) and not isinstance(v, bool), "1 or 2"):
        ctx.arms = int(a["arms"])
    need("fingertips", lambda v: v == [list(FINGERTIPS)] * ctx.arms, f"{[list(FINGERTIPS)] * ctx.arms}")
    need("sensed", lambda v: v == [list(SENSED)] * ctx.arms, f"{[list(SENSED)] * ctx.arms}")
    need(
        "placement",
        lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
        "a non-negative integer region id",
    )
    need("source", lambda v: v in cfg.sources, f"one of {cfg.sources}")


# ---------------------------------------------------------------- phase 2: structure


def check_structure(ctx: CheckContext) -> None:
    """Every array present with its documented shape and dtype, and the arrays' attributes."""
    for p in DTYPES:
        try:
            node = ctx.group[p]
        except KeyError:
            if p != "truth/objects":
                ctx.fault(f"array '{p}'", f"missing, expected a {np.dtype(DTYPES[p])} array (docs/data-format.md)")
            continue
        if not isinstance(node, zarr.Array):
            ctx.fault(f"array '{p}'", f"expected an array, found a {type(node).__name__}")
            continue
        ctx.arrays[p] = node
    if "time" not in ctx.arrays or "camera/depth" not in ctx.arrays:
        return
    t_shape, d_shape = ctx.arrays["time"].shape, ctx.arrays["camera/depth"].shape
    ctx.T = t_shape[0] if len(t_shape) == 1 else -1
    ctx.H, ctx.W = (d_shape[1], d_shape[2]) if len(d_shape) == 3 else (-1, -1)
    obj = ctx.arrays.get("truth/objects")
    K = obj.shape[1] if obj is not None and obj.ndim == 3 else None
    if ctx.T < 2:
        ctx.fault("array 'time'", f"expected shape (T,) with T >= 2, got {t_shape}")
        return
    shapes = expected_shapes(ctx.T, ctx.H, ctx.W, ctx.arms, K)
    for p, z in ctx.arrays.items():
        if p == "truth/objects" and K is None:
            ctx.fault(f"array '{p}'", f"expected shape (T, K, 7), got {tuple(z.shape)}")
            continue
        if tuple(z.shape) != shapes[p]:
            ctx.fault(f"array '{p}'", f"expected shape {shapes[p]}, got {tuple(z.shape)}")
            continue
        if np.dtype(z.dtype) != np.dtype(DTYPES[p]):
            ctx.fault(f"array '{p}'", f"expected dtype {np.dtype(DTYPES[p])}, got {np.dtype(z.dtype)}")
            continue
        ctx.good[p] = z
    if "camera/depth" in ctx.good:
        ds = ctx.good["camera/depth"].attrs.get("depth_scale")
        if isinstance(ds, bool) or not isinstance(ds, (int, float)) or not (0 < float(ds) <= ctx.cfg.max_depth_scale):
            ctx.fault(
                "array 'camera/depth' attribute 'depth_scale'",
                f"expected metres per unit in (0, {ctx.cfg.max_depth_scale}], got {ds!r}",
            )
            ctx.good.pop("camera/depth")
    if "truth/objects" in ctx.good:
        names = ctx.good["truth/objects"].attrs.get("names")
        if not isinstance(names, list) or len(names) != K:
            ctx.fault("array 'truth/objects' attribute 'names'", f"expected {K} object names, got {names!r}")
    if ctx.attrs.get("source") == "robot" and "truth/objects" in ctx.arrays:
        ctx.fault("array 'truth/objects'", "expected only in simulator episodes (source 'sim')")


# ---------------------------------------------------------------- phase 3: integrity


def check_integrity(ctx: CheckContext) -> None:
    """Every chunk the writer recorded is on disk with its size and CRC-32 (data-format.md,
    Integrity); an array with a lost chunk is left out of the value checks."""
    if ctx.attrs.get("format_version") == 1:
        return  # version 1 has no manifest (warned in phase 1)
    if MANIFEST_ATTR not in ctx.attrs:
        ctx.fault(
            f"attribute '{MANIFEST_ATTR}'",
            f"missing, expected the writer's list of chunks (format_version {FORMAT_VERSION})",
        )
        return
    manifest = ctx.attrs[MANIFEST_ATTR]
    if not (
        isinstance(manifest, dict)
        and isinstance(manifest.get("arrays"), dict)
        and all(isinstance(c, dict) for c in manifest["arrays"].values())
    ):
        ctx.fault(
            f"attribute '{MANIFEST_ATTR}'",
            f"expected {{'version', 'arrays': {{array: {{chunk: [bytes, crc32]}}}}}}, got a {type(manifest).__name__}",
        )
        ctx.good.clear()  # nothing can be trusted to be whole
        return
    for f in chunk_faults(ctx.path, manifest):
        ctx.report.faults.append(f.line(f"episode {ctx.name}"))
        ctx.good.pop(f.array, None)
    recorded = manifest["arrays"]
    for p in list(ctx.good):
        if p not in recorded:
            ctx.fault(f"array '{p}'", f"expected in attribute '{MANIFEST_ATTR}' (its chunks are unrecorded)")
            ctx.good.pop(p)


# ---------------------------------------------------------------- phase 5: semantics


def check_semantics(ctx: CheckContext) -> None:
    """The store's name, the task it is read for and the timestamps agree with the attributes."""
    a = ctx.attrs
    eid = a.get("episode_id")
    if isinstance(eid, str) and eid != ctx.name:
        ctx.fault("attribute 'episode_id'", f"expected the store name {ctx.name!r}, got {eid!r}")
    if ctx.task is not None and isinstance(a.get("task"), str) and a["task"] != ctx.task:
        ctx.fault("attribute 'task'", f"expected {ctx.task!r} (the task this directory is read for), got {a['task']!r}")
    fps = a.get("fps")
    if "time" in ctx.good and isinstance(fps, (int, float)) and not isinstance(fps, bool) and float(fps) > 0:
        dt = np.diff(np.asarray(ctx.good["time"][...], dtype=np.float64))
        if len(dt) and dt.min() > 0:
            median = float(np.median(dt))
            if abs(median * float(fps) - 1.0) > ctx.cfg.fps_tolerance:
                ctx.fault(
                    "attribute 'fps'",
                    f"expected timestamps {1.0 / float(fps):.4f} s apart (fps {float(fps):g}), "
                    f"found a median step of {median:.4f} s ({1.0 / median:.3g} Hz)",
                )
