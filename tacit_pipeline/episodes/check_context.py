"""What the checks of one episode store share (docs/data-format.md, Validation rules): their
tolerances (``ValidationConfig``), the report they fill (``EpisodeReport``: one fault line each,
naming the episode, the array or attribute, what was expected and what was found) and the state
of the episode being checked (``CheckContext``), with the reading of an array in time blocks
(``blocks``) that bounds the memory of the value checks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tacit_pipeline.common.tasks import control_rates
from tacit_pipeline.episodes.format import TIME_ARRAYS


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
class CheckContext:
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


def first_line(exc: BaseException) -> str:
    """The exception's type and first line (200 characters at most), for a fault line."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:200]}" if text else type(exc).__name__


def blocks(ctx: CheckContext, p: str):
    """(start, values) blocks of array ``p`` along time (whole array when it has no time axis)."""
    z = ctx.good[p]
    if p not in TIME_ARRAYS:
        yield 0, z[...]
        return
    for start in range(0, z.shape[0], ctx.cfg.time_block):
        yield start, z[start : start + ctx.cfg.time_block]
