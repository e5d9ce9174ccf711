"""Copies of the raw episodes in the layouts other tools read, and datasets read from them.

``[task, "lerobot_export"]`` writes the LeRobot v3 dataset of the episodes that passed the raw
asset's gate; ``lerobot_raw_paths`` is the raw asset's branch for ``settings.lerobot_dirs``: it
imports a LeRobot v3 dataset into the raw format, and the raw asset gates it like recorded episodes.
"""
import json
from pathlib import Path

import dagster as dg

from tacit_pipeline.export.lerobot import export_lerobot, features_markdown
from tacit_pipeline.export.lerobot_format import INFO_PATH
from tacit_pipeline.export.lerobot_import import import_lerobot

from .resources import TacitSettings


def lerobot_raw_paths(context, settings: TacitSettings, task: str) -> tuple[list[Path], str]:
    """Import ``settings.lerobot_dirs[task]`` into the layout's import directory; (episode stores, source)."""
    dataset = settings.lerobot_dirs[task]
    out = settings.layout().lerobot_import_dir(task)
    paths = import_lerobot(dataset, out, task, settings.lerobot_mappings.get(task))
    context.log.info(f"{task}: imported {len(paths)} episodes of LeRobot dataset {dataset} into {out}")
    return paths, f"lerobot: {dataset}"


def lerobot_export_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(
        key=[task, "lerobot_export"],
        group_name=task,
        deps=[dg.AssetKey([task, "raw_demonstrations"])],
        description=f"LeRobot v3 copy of the {task} raw episodes: state, action, RGB video, lossless "
        "depth and tactile arrays, poses; calibrations in meta/tacit_calibration.json (docs/data-format.md).",
        kinds={"parquet"},
    )
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        paths = settings.raw_episode_paths(task)
        out = export_lerobot(paths, settings.layout().lerobot_export(task))
        info = json.loads((out / INFO_PATH).read_text())
        context.log.info(f"{task}: LeRobot dataset {out}: {info['total_episodes']} episodes, "
                         f"{info['total_frames']} frames")
        return dg.MaterializeResult(metadata={
            "episodes": info["total_episodes"],
            "frames": info["total_frames"],
            "path": dg.MetadataValue.path(str(out)),
            "features": dg.MetadataValue.md(features_markdown(info["features"])),
        })

    return _asset

