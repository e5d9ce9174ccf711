"""Validator for raw demonstration episodes (docs/data-format.md).

``validate_episode(path)`` returns a list of one-line faults, each naming the episode, the
array or attribute, and what was expected; an empty list means the episode is valid.
``python -m tacit_pipeline.episodes.validate ROOT_OR_EPISODE...`` prints them and exits 1 on any.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr

from tacit_pipeline.episodes.format import (
    DTYPES,
    FINGERTIPS,
    FORMAT,
    FORMAT_VERSION,
    JOINTS_PER_ARM,
    SENSED,
    TAXEL_GRID,
    list_episodes,
)


@dataclass(frozen=True)
class ValidationConfig:
    """Tolerances of the physical checks."""

    rotation_tol: float = 1e-4  # |R^T R - I| and |det R - 1|
    max_translation: float = 10.0  # metres: a pose further than this from the base is not plausible
    max_depth_scale: float = 0.01  # metres per unit
    expected_fps: tuple[float, ...] = (20.0, 30.0)
    sources: tuple[str, ...] = ("sim", "robot")


def _rigid_faults(name: str, path: str, T: np.ndarray, cfg: ValidationConfig) -> list[str]:
    """Check that the trailing (4, 4) matrices of ``T`` are proper rigid transforms."""
    if T.shape[-2:] != (4, 4):
        return []
    M = T.reshape(-1, 4, 4)
    R = M[:, :3, :3]
    bottom = M[:, 3, :]
    faults = []
    if not np.allclose(bottom, [0.0, 0.0, 0.0, 1.0], atol=cfg.rotation_tol):
        faults.append(f"episode {name}: array '{path}': expected bottom row [0, 0, 0, 1] in every 4x4 transform")
    ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(initial=0.0)
    det = np.abs(np.linalg.det(R) - 1.0).max(initial=0.0) if len(R) else 0.0
    if ortho > cfg.rotation_tol or det > cfg.rotation_tol:
        faults.append(
            f"episode {name}: array '{path}': expected proper rotations (R^T R = I, det R = 1), "
            f"worst deviation {max(ortho, det):.2e}"
        )
    if len(M) and np.abs(M[:, :3, 3]).max() > cfg.max_translation:
        faults.append(f"episode {name}: array '{path}': expected translations within {cfg.max_translation} m of the "
                      "base")
    return faults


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


def validate_episode(path: str | Path, config: ValidationConfig | None = None) -> list[str]:
    """All faults of one episode store, one line each (empty: valid)."""
    cfg = config or ValidationConfig()
    path = Path(path)
    name = path.name.removesuffix(".zarr")
    try:
        group = zarr.open_group(str(path), mode="r")
    except Exception as exc:  # noqa: BLE001
        return [f"episode {name}: store: expected a zarr v3 group at {path} ({type(exc).__name__})"]
    faults: list[str] = []
    a = dict(group.attrs)

    def need(key, ok, expected):
        if key not in a:
            faults.append(f"episode {name}: attribute '{key}': missing, expected {expected}")
            return False
        if not ok(a[key]):
            faults.append(f"episode {name}: attribute '{key}': expected {expected}, got {a[key]!r}")
            return False
        return True

    need("format", lambda v: v == FORMAT, repr(FORMAT))
    need("format_version", lambda v: v == FORMAT_VERSION, FORMAT_VERSION)
    need("task", lambda v: isinstance(v, str) and v != "", "a non-empty task name")
    need("fps", lambda v: isinstance(v, (int, float)) and float(v) in cfg.expected_fps, f"one of {cfg.expected_fps}")
    arms_ok = need("arms", lambda v: v in (1, 2), "1 or 2")
    arms = int(a["arms"]) if arms_ok else 1
    need("fingertips", lambda v: v == [list(FINGERTIPS)] * arms, f"{[list(FINGERTIPS)] * arms}")
    need("sensed", lambda v: v == [list(SENSED)] * arms, f"{[list(SENSED)] * arms}")
    need("placement", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
         "a non-negative integer region id")
    need("source", lambda v: v in cfg.sources, f"one of {cfg.sources}")

    arrays = {}
    for p in DTYPES:
        try:
            arrays[p] = group[p]
        except KeyError:
            if p == "truth/objects":
                continue
            faults.append(f"episode {name}: array '{p}': missing")
    if "time" not in arrays or "camera/depth" not in arrays:
        return faults
    T = arrays["time"].shape[0] if arrays["time"].ndim == 1 else -1
    depth_shape = arrays["camera/depth"].shape
    H, W = (depth_shape[1], depth_shape[2]) if len(depth_shape) == 3 else (-1, -1)
    K = arrays["truth/objects"].shape[1] if "truth/objects" in arrays and arrays["truth/objects"].ndim == 3 else None
    if T < 2:
        faults.append(f"episode {name}: array 'time': expected shape (T,) with T >= 2, got {arrays['time'].shape}")
        return faults
    shapes = expected_shapes(T, H, W, arms, K)
    good: dict[str, np.ndarray] = {}
    for p, z in arrays.items():
        if tuple(z.shape) != shapes[p]:
            faults.append(f"episode {name}: array '{p}': expected shape {shapes[p]}, got {tuple(z.shape)}")
            continue
        if np.dtype(z.dtype) != np.dtype(DTYPES[p]):
            faults.append(f"episode {name}: array '{p}': expected dtype {np.dtype(DTYPES[p])}, got {np.dtype(z.dtype)}")
            continue
        good[p] = z
    # attributes of arrays
    if "camera/depth" in good:
        ds = good["camera/depth"].attrs.get("depth_scale")
        if not isinstance(ds, (int, float)) or not (0 < float(ds) <= cfg.max_depth_scale):
            faults.append(f"episode {name}: array 'camera/depth' attribute 'depth_scale': expected metres per unit in "
                          f"(0, {cfg.max_depth_scale}], got {ds!r}")
    if "truth/objects" in good:
        names = good["truth/objects"].attrs.get("names")
        if not isinstance(names, list) or len(names) != K:
            faults.append(f"episode {name}: array 'truth/objects' attribute 'names': expected {K} object names, got "
                          f"{names!r}")
    # physics on the float arrays (calibrations fully; big per-frame arrays in chunks)
    for p in ("time", "camera/intrinsics", "camera/extrinsic", "tactile/taxel_positions", "tactile/sensor_to_fingertip",
              "robot/fingertip_poses", "robot/palm_pose", "robot/state", "robot/action", "tactile/depth",
              "tactile/force",
              "truth/objects"):
        if p in good and not np.isfinite(good[p][...]).all():
            faults.append(f"episode {name}: array '{p}': expected finite values, found NaN or inf")
            good.pop(p)
    if "time" in good:
        t = good["time"][...]
        if not (np.diff(t) > 0).all():
            faults.append(f"episode {name}: array 'time': expected strictly increasing seconds")
    if "camera/intrinsics" in good:
        K3 = good["camera/intrinsics"][...]
        if not (K3[0, 0] > 0 and K3[1, 1] > 0 and np.allclose(K3[2], [0, 0, 1]) and K3[1, 0] == 0 and K3[0, 1] == 0
                and 0 < K3[0, 2] < W and 0 < K3[1, 2] < H):
            faults.append(f"episode {name}: array 'camera/intrinsics': expected a pinhole K (fx, fy > 0, principal "
                          f"point inside the {W}x{H} image, last row [0, 0, 1])")
    for p in ("camera/extrinsic", "tactile/sensor_to_fingertip", "robot/fingertip_poses", "robot/palm_pose"):
        if p in good:
            faults += _rigid_faults(name, p, good[p][...], cfg)
    if "tactile/depth" in good:
        d = good["tactile/depth"][...]
        if (d < 0).any():
            faults.append(f"episode {name}: array 'tactile/depth': expected non-negative gel depth in metres")
    if "tactile/force" in good and (good["tactile/force"][...] < 0).any():
        faults.append(f"episode {name}: array 'tactile/force': expected non-negative normal force in newtons")
    if "truth/objects" in good:
        q = good["truth/objects"][..., 3:]
        if np.abs(np.linalg.norm(q, axis=-1) - 1).max(initial=0) > 1e-3:
            faults.append(f"episode {name}: array 'truth/objects': expected unit quaternions in columns 3:7")
    if a.get("source") == "robot" and "truth/objects" in arrays:
        faults.append(f"episode {name}: array 'truth/objects': expected only in simulator episodes (source 'sim')")
    return faults


def validate_root(root: str | Path, config: ValidationConfig | None = None) -> dict[str, list[str]]:
    """Faults of every episode under ``root`` (or of one episode store)."""
    root = Path(root)
    paths = [root] if root.name.endswith(".zarr") else list_episodes(root)
    return {p.name.removesuffix(".zarr"): validate_episode(p, config) for p in paths}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Validate TACIT raw demonstration episodes.")
    ap.add_argument("paths", nargs="+", help="dataset roots or <episode>.zarr stores")
    args = ap.parse_args(argv)
    n_bad = n = 0
    for root in args.paths:
        res = validate_root(root)
        if not res:
            print(f"{root}: no episodes found")
            n_bad += 1
        for faults in res.values():
            n += 1
            n_bad += bool(faults)
            for f in faults:
                print(f)
    print(f"{n - n_bad if n >= n_bad else 0} valid, {n_bad} invalid")
    return 1 if n_bad else 0


if __name__ == "__main__":
    sys.exit(main())
