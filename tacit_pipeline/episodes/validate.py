"""Validator for raw demonstration episodes (docs/data-format.md, Validation rules).

``check_episode(path, task=...)`` returns an ``EpisodeReport``: faults (one line each, naming
the episode, the array or attribute, what was expected and what was found) and warnings;
``validate_episode`` returns the faults only (empty: valid). ``gate_episodes`` is the one
gate every consumer of raw episodes passes (the raw asset, the label asset): it splits a
list of stores into those that passed and the named faults of the others.
``python -m tacit_pipeline.episodes.validate ROOT_OR_EPISODE...`` prints them and exits 1 on any.

The checks run in phases (``PHASES``): attributes, structure (arrays, shapes, dtypes),
integrity (the chunk manifest; ``store_checks``), values (finite, units, calibration physics;
``value_checks``, ``calibration_checks``) and semantics (id, task, timestamps against fps;
``store_checks``). Their tolerances are ``check_context.ValidationConfig``. A phase that meets
something it cannot even read reports it as a fault line; the validator itself never raises on a
malformed store.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import zarr

from tacit_pipeline.common.atomic import ensure_dir_store
from tacit_pipeline.episodes.check_context import CheckContext, EpisodeReport, ValidationConfig, first_line
from tacit_pipeline.episodes.format import list_episodes
from tacit_pipeline.episodes.store_checks import check_attributes, check_integrity, check_semantics, check_structure
from tacit_pipeline.episodes.value_checks import check_values

PHASES: tuple[tuple[str, Callable[[CheckContext], None]], ...] = (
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
    ctx = CheckContext(name=name, path=path, cfg=config or ValidationConfig(), task=task,
                       report=EpisodeReport(name, path))
    try:
        ensure_dir_store(path)
        ctx.group = zarr.open_group(str(path), mode="r")
        ctx.attrs = dict(ctx.group.attrs)
    except Exception as exc:  # noqa: BLE001 - zarr raises several kinds
        ctx.fault("store", f"expected a zarr v3 group at {path} ({first_line(exc)})")
        return ctx.report
    for phase, run in PHASES:
        try:
            run(ctx)
        except Exception as exc:  # noqa: BLE001 - never crash on a malformed store: name it
            ctx.fault(
                f"validator phase '{phase}'", f"expected a checkable store, could not check it ({first_line(exc)})"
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
