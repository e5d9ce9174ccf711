"""The mapping of a LeRobot v3 import: which LeRobot feature holds which raw array.

A mapping (JSON, docs/data-format.md "LeRobot v3") names the LeRobot feature of each raw array
(its ``features``: roles ``rgb``, ``depth``, ``tactile_depth``, ``tactile_force``,
``tactile_valid``, ``fingertip_poses``, ``palm_pose``, ``state``, ``action``, ``time``,
``objects``) and may supply the calibration; without a mapping the names of our own export
(``lerobot_format.FEATURES``) are used. ``load_mapping`` reads and checks one; ``lerobot_import``
reads a dataset with it.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacit_pipeline.export.lerobot_format import FEATURES, OPTIONAL_ROLES, SIDECAR_FORMAT, LeRobotFormatError, fault

ROLES = tuple(FEATURES)


@dataclass
class Mapping:
    """Which LeRobot feature holds which raw array, and what the dataset does not say."""

    features: dict[str, str]
    calibration: Any = None  # a calibration dict for every episode, or a sidecar-form dict
    source: str | None = None
    placement: int | None = None
    arms: int | None = None
    episode_id: str | None = None


def load_mapping(mapping: str | os.PathLike | dict | None, dataset: Path) -> Mapping:
    """The mapping of a JSON file (or dict); ``None``: our export's feature names. A
    ``calibration_file`` entry (relative to the mapping file) is read into ``calibration``."""
    if mapping is None:
        return Mapping(features=dict(FEATURES))
    base = Path.cwd()
    if not isinstance(mapping, dict):
        base = Path(mapping).parent
        try:
            mapping = json.loads(Path(mapping).read_text())
        except (OSError, ValueError) as exc:
            raise LeRobotFormatError(fault(dataset, None, "mapping", "a JSON mapping file", f"{mapping} "
                                           f"({type(exc).__name__})")) from None
    feats = mapping.get("features")
    if not isinstance(feats, dict) or not all(isinstance(v, str) for v in feats.values()):
        raise LeRobotFormatError(fault(dataset, None, "mapping 'features'", "{role: feature key}", feats))
    unknown = sorted(set(feats) - set(ROLES))
    if unknown:
        raise LeRobotFormatError(fault(dataset, None, "mapping 'features'", f"roles among {list(ROLES)}", unknown))
    missing = [r for r in ROLES if r not in OPTIONAL_ROLES and r not in feats]
    if missing:
        raise LeRobotFormatError(fault(dataset, None, "mapping 'features'", f"a feature for {missing}", "none"))
    calib = mapping.get("calibration")
    if mapping.get("calibration_file"):
        path = base / mapping["calibration_file"]
        try:
            calib = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise LeRobotFormatError(fault(dataset, None, "mapping 'calibration_file'", "a JSON calibration file",
                                           f"{path} ({type(exc).__name__})")) from None
    return Mapping(features=dict(feats), calibration=calib, source=mapping.get("source"),
                   placement=mapping.get("placement"), arms=mapping.get("arms"), episode_id=mapping.get("episode_id"))


def _calibration_lookup(calib: Any) -> dict:
    """{episode_index or 'default': calibration} of a calibration dict or a sidecar-form dict."""
    if not isinstance(calib, dict):
        return {}
    if calib.get("format") == SIDECAR_FORMAT or "episodes" in calib:
        out = {int(e["episode_index"]): e for e in calib.get("episodes", []) if isinstance(e, dict)
               and "episode_index" in e}
        if isinstance(calib.get("default"), dict):
            out["default"] = calib["default"]
        return out
    return {"default": calib}

