"""Validator for raw demonstration episodes (docs/data-format.md, Validation rules).

``check_episode(path, task=...)`` returns an ``EpisodeReport``: faults (one line each, naming
the episode, the array or attribute, what was expected and what was found) and warnings;
``validate_episode`` returns the faults only (empty: valid). ``gate_episodes`` is the one
gate every consumer of raw episodes passes (the raw asset, the label asset): it splits a
list of stores into those that passed and the named faults of the others.
``python -m tacit_pipeline.episodes.validate ROOT_OR_EPISODE...`` prints them and exits 1 on any.

The checks run in phases (``PHASES``): attributes, structure (arrays, shapes, dtypes),
integrity (the chunk manifest), values (finite, units, calibration physics) and semantics
(id, task, timestamps against fps). A phase that meets something it cannot even read reports
it as a fault line; the validator itself never raises on a malformed store.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import zarr

from tacit_pipeline.common.atomic import ensure_dir_store
from tacit_pipeline.common.integrity import MANIFEST_ATTR, chunk_faults
from tacit_pipeline.common.tasks import control_rates
from tacit_pipeline.episodes.format import (
    DTYPES,
    FINGERTIPS,
    FORMAT,
    FORMAT_VERSION,
    JOINTS_PER_ARM,
    READABLE_VERSIONS,
    SENSED,
    TAXEL_GRID,
    TIME_ARRAYS,
    is_safe_episode_id,
    list_episodes,
)


@dataclass(frozen=True)
class ValidationConfig:
    """Tolerances of the physical checks (docs/data-format.md, Validation rules)."""

    rotation_tol: float = 1e-4  # |R^T R - I| and |det R - 1|
    max_translation: float = 10.0  # metres: a pose further than this from the base is not plausible
    max_mount_offset: float = 0.1  # metres: a sensor mount or taxel further than this from its fingertip/sensor
    max_depth_scale: float = 0.01  # metres per unit
    depth_range_m: tuple[float, float] = (0.05, 20.0)  # camera returns closer/further than any depth camera gives
    gel_depth_range_m: tuple[float, float] = (0.0, 0.02)  # gel depth (the simulated gel rests at 9.0 mm)
    fps_tolerance: float = 0.1  # |median(dt) * fps - 1| above this: timestamps disagree with fps
    expected_fps: tuple[float, ...] = field(default_factory=control_rates)  # the registered tasks' rates (Hz)
    sources: tuple[str, ...] = ("sim", "robot")
    time_block: int = 50  # frames read at once by the value checks (bounded memory)


@dataclass
class EpisodeReport:
    """What the validator found in one store."""

    episode: str
    path: Path
    faults: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.faults


@dataclass
class _Ctx:
    """State shared by the phases of one episode."""

    name: str
    path: Path
    cfg: ValidationConfig
    task: str | None
    report: EpisodeReport
    group: Any = None
    attrs: dict = field(default_factory=dict)
    arms: int = 1
    arrays: dict = field(default_factory=dict)  # every array present
    good: dict = field(default_factory=dict)  # right shape, dtype and chunks: the value checks read these
    T: int = -1
    H: int = -1
    W: int = -1

    def fault(self, what: str, text: str) -> None:
        self.report.faults.append(f"episode {self.name}: {what}: {text}")

    def warn(self, what: str, text: str) -> None:
        self.report.warnings.append(f"episode {self.name}: {what}: {text}")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def expected_shapes(T: int, H: int, W: int, arms: int, K: int | None) -> dict[str, tuple[int, ...]]:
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


def check_attributes(ctx: _Ctx) -> None:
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


def check_structure(ctx: _Ctx) -> None:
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


def check_integrity(ctx: _Ctx) -> None:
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


# ---------------------------------------------------------------- phase 4: values


def _blocks(ctx: _Ctx, p: str):
    """(start, values) blocks of array ``p`` along time (whole array when it has no time axis)."""
    z = ctx.good[p]
    if p not in TIME_ARRAYS:
        yield 0, z[...]
        return
    for start in range(0, z.shape[0], ctx.cfg.time_block):
        yield start, z[start : start + ctx.cfg.time_block]


def _scan(ctx: _Ctx, p: str, bad: Callable[[np.ndarray], np.ndarray], expected: str, found: str) -> bool:
    """Fault ``p`` if ``bad(block)`` (bool, same leading axis) is true anywhere; names the count
    and the first frame. Returns False (and a fault) if a chunk cannot be decoded."""
    n, first = 0, None
    try:
        for start, block in _blocks(ctx, p):
            mask = np.asarray(bad(block), dtype=bool)
            k = int(mask.sum())
            if k and first is None and mask.ndim:
                first = start + int(np.argmax(mask.reshape(mask.shape[0], -1).any(axis=1)))
            n += k
    except Exception as exc:  # noqa: BLE001 - zarr/codec errors of a damaged chunk
        ctx.fault(f"array '{p}'", f"expected decodable chunks, a chunk failed to decode ({_first_line(exc)})")
        ctx.good.pop(p, None)
        return False
    if n:
        where = f", first at frame {first}" if p in TIME_ARRAYS else ""
        ctx.fault(f"array '{p}'", f"expected {expected}, found {n} {found}{where}")
        ctx.good.pop(p, None)
    return True


def _rigid_faults(ctx: _Ctx, p: str, max_translation: float) -> None:
    """The trailing (4, 4) matrices of ``p`` are proper rigid transforms (R^T R = I, det R = +1,
    bottom row 0 0 0 1, translation within ``max_translation``)."""
    cfg = ctx.cfg
    worst, frame, bottom_bad, far = 0.0, None, 0, 0
    for start, block in _blocks(ctx, p):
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


def check_values(ctx: _Ctx) -> None:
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
            _scan(ctx, p, lambda b: ~np.isfinite(b), "finite values", "NaN or inf")
    for p in ("camera/depth", "camera/rgb", "tactile/valid"):  # decode the integer and boolean arrays too
        if p in ctx.good:
            _scan(ctx, p, lambda b: np.zeros(b.shape[:1], bool), "", "")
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
        _scan(
            ctx,
            "camera/depth",
            lambda b: (b > 0) & ((b * scale < lo) | (b * scale > hi)),
            f"returns in [{lo}, {hi}] m at depth_scale {scale} (0 = no return)",
            "values outside (wrong unit or scale?)",
        )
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
    for p, reach in (
        ("camera/extrinsic", cfg.max_translation),
        ("tactile/sensor_to_fingertip", cfg.max_mount_offset),
        ("robot/fingertip_poses", cfg.max_translation),
        ("robot/palm_pose", cfg.max_translation),
    ):
        if p in ctx.good:
            _rigid_faults(ctx, p, reach)
    if "tactile/taxel_positions" in ctx.good:
        far = int((np.abs(np.asarray(ctx.good["tactile/taxel_positions"][...])) > cfg.max_mount_offset).any(-1).sum())
        if far:
            ctx.fault(
                "array 'tactile/taxel_positions'",
                f"expected taxel centres within {cfg.max_mount_offset} m of the "
                f"sensor origin (metres), found {far} further (millimetres?)",
            )
    if "tactile/depth" in ctx.good:
        lo, hi = cfg.gel_depth_range_m
        _scan(
            ctx,
            "tactile/depth",
            lambda b: (b < lo) | (b > hi),
            f"non-negative gel depth in metres within the gel's range [{lo}, {hi}] m",
            "values outside (negative, sign-flipped or not metres)",
        )
    if "tactile/force" in ctx.good:
        _scan(ctx, "tactile/force", lambda b: b < 0, "non-negative normal force in newtons", "negative values")
    if "truth/objects" in ctx.good:
        _scan(
            ctx,
            "truth/objects",
            lambda b: np.abs(np.linalg.norm(b[..., 3:], axis=-1) - 1) > 1e-3,
            "unit quaternions in columns 3:7",
            "other quaternions",
        )


# ---------------------------------------------------------------- phase 5: semantics


def check_semantics(ctx: _Ctx) -> None:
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


PHASES: tuple[tuple[str, Callable[[_Ctx], None]], ...] = (
    ("attributes", check_attributes),
    ("structure", check_structure),
    ("integrity", check_integrity),
    ("values", check_values),
    ("semantics", check_semantics),
)


def check_episode(path: str | Path, config: ValidationConfig | None = None, task: str | None = None) -> EpisodeReport:
    """Faults and warnings of one episode store; ``task``: the task it is read for (if any)."""
    path = Path(path)
    name = path.name.removesuffix(".zarr")
    ctx = _Ctx(name=name, path=path, cfg=config or ValidationConfig(), task=task, report=EpisodeReport(name, path))
    try:
        ensure_dir_store(path)
        ctx.group = zarr.open_group(str(path), mode="r")
        ctx.attrs = dict(ctx.group.attrs)
    except Exception as exc:  # noqa: BLE001 - zarr raises several kinds
        ctx.fault("store", f"expected a zarr v3 group at {path} ({_first_line(exc)})")
        return ctx.report
    for phase, run in PHASES:
        try:
            run(ctx)
        except Exception as exc:  # noqa: BLE001 - never crash on a malformed store: name it
            ctx.fault(
                f"validator phase '{phase}'", f"expected a checkable store, could not check it ({_first_line(exc)})"
            )
        if phase == "structure" and ctx.T < 2 and ctx.report.faults:
            break  # no time axis: nothing further can be checked
    return ctx.report


def validate_episode(path: str | Path, config: ValidationConfig | None = None, task: str | None = None) -> list[str]:
    """All faults of one episode store, one line each (empty: valid)."""
    return check_episode(path, config, task).faults


@dataclass
class GateResult:
    """Outcome of ``gate_episodes``: stores that passed, the faults of the others, warnings."""

    passed: list[Path]
    rejected: dict[str, list[str]]
    warnings: list[str]

    def fault_lines(self) -> list[str]:
        return [f for faults in self.rejected.values() for f in faults]


def gate_episodes(
    paths: list[str | Path], task: str | None = None, config: ValidationConfig | None = None
) -> GateResult:
    """The one validation gate of raw episodes: every store is checked (for ``task``), ids must
    be unique; returns those that passed, in order, and the named faults of all others."""
    passed, rejected, warnings = [], {}, []
    seen: dict[str, str] = {}
    for p in map(Path, paths):
        rep = check_episode(p, config, task)
        key = rep.episode
        if key in seen:
            rep.faults.append(f"episode {key}: attribute 'episode_id': expected unique ids, {p} repeats {seen[key]}")
        seen.setdefault(key, str(p))
        warnings += rep.warnings
        if rep.ok:
            passed.append(p)
        else:
            rejected[key if key not in rejected else str(p)] = rep.faults
    return GateResult(passed, rejected, warnings)


def validate_root(
    root: str | Path, config: ValidationConfig | None = None, task: str | None = None
) -> dict[str, list[str]]:
    """Faults of every episode under ``root`` (or of one episode store)."""
    root = Path(root)
    paths = [root] if root.name.endswith(".zarr") else list_episodes(root)
    return {p.name.removesuffix(".zarr"): validate_episode(p, config, task) for p in paths}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Validate TACIT raw demonstration episodes.")
    ap.add_argument("paths", nargs="+", help="dataset roots or <episode>.zarr stores")
    ap.add_argument("--task", default=None, help="the task the episodes are read for (checks attribute 'task')")
    args = ap.parse_args(argv)
    n_bad = n = 0
    for root in args.paths:
        root = Path(root)
        paths = [root] if root.name.endswith(".zarr") else list_episodes(root)
        if not paths:
            print(f"{root}: no episodes found")
            n_bad += 1
        res = gate_episodes(paths, args.task)
        n += len(paths)
        n_bad += len(res.rejected)
        for line in res.fault_lines() + [f"warning: {w}" for w in res.warnings]:
            print(line)
    print(f"{max(n - n_bad, 0)} valid, {n_bad} invalid")
    return 1 if n_bad else 0


if __name__ == "__main__":
    sys.exit(main())
