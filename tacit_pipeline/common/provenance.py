"""What produced a result (ours): the code's commit, the CPU, the torch version and the date.

``capture_provenance`` is recorded beside every stored trial summary
(``evaluation.trial_store``), so that results measured on different machines or commits can be
told apart. Nothing here fails: a missing ``git``, a directory that is not a git checkout, or a
platform without ``/proc/cpuinfo`` gives ``"unknown"`` in the field concerned.
"""
from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

UNKNOWN = "unknown"
REPO_DIR = Path(__file__).resolve().parents[2]  # the checkout this package was imported from


@dataclass(frozen=True)
class ProvenanceConfig:
    """Where provenance is read from and how long ``git`` may take."""

    git_timeout_s: float = 10.0
    # the instruction-set extensions that change which training and inference paths are fast (bf16, AMX)
    isa_flags: tuple[str, ...] = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
    cpuinfo_path: str = "/proc/cpuinfo"


def _git(repo_dir: Path, args: list[str], config: ProvenanceConfig) -> str | None:
    """stdout of ``git -C repo_dir <args>``, or None when git is absent, slow or fails."""
    try:
        r = subprocess.run(["git", "-C", str(repo_dir), *args], capture_output=True, text=True,
                           timeout=config.git_timeout_s, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def code_state(repo_dir: str | os.PathLike = REPO_DIR, exclude: tuple[str | os.PathLike, ...] = (),
               config: ProvenanceConfig = ProvenanceConfig()) -> dict:
    """``{"commit": <git rev-parse HEAD>, "dirty": bool}`` of the checkout at ``repo_dir``.

    ``dirty``: a tracked file differs from the commit, or an untracked file that git does not
    ignore exists, outside the ``exclude`` paths (e.g. the reports directory, which the run
    itself writes). ``{"commit": "unknown", "dirty": None}`` when it is not a git checkout or
    git is unavailable."""
    repo = Path(repo_dir)
    head = _git(repo, ["rev-parse", "HEAD"], config)
    if head is None or not head.strip():
        return {"commit": UNKNOWN, "dirty": None}
    top = _git(repo, ["rev-parse", "--show-toplevel"], config)
    root = Path(top.strip()).resolve() if top and top.strip() else repo.resolve()
    specs = ["."]
    for path in exclude:
        p = Path(path).resolve()
        if root in p.parents:
            specs.append(f":(exclude){p.relative_to(root).as_posix()}")
    status = _git(root, ["status", "--porcelain", "--untracked-files=normal", "--", *specs], config)
    return {"commit": head.strip(), "dirty": None if status is None else bool(status.strip())}


def cpu_info(config: ProvenanceConfig = ProvenanceConfig()) -> dict:
    """``{"model": ..., "isa": [the config's flags this CPU has], "logical_cores": n}`` from
    ``/proc/cpuinfo`` (first processor); elsewhere the platform's processor name and no flags."""
    model, flags = "", None
    try:
        text = Path(config.cpuinfo_path).read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "features") and flags is None:
            flags = set(value.split())
    model = model or platform.processor() or platform.machine() or UNKNOWN
    return {"model": model, "isa": [f for f in config.isa_flags if flags and f in flags],
            "isa_known": flags is not None, "logical_cores": os.cpu_count() or 0}


def torch_version() -> str:
    """The torch version of this process (the imported module's, else the installed package's)."""
    mod = sys.modules.get("torch")
    if mod is not None and getattr(mod, "__version__", None):
        return str(mod.__version__)
    try:
        from importlib.metadata import PackageNotFoundError, version
    except ImportError:  # pragma: no cover - Python < 3.8
        return UNKNOWN
    try:
        return version("torch")
    except PackageNotFoundError:
        return UNKNOWN


def capture_provenance(repo_dir: str | os.PathLike = REPO_DIR, exclude: tuple[str | os.PathLike, ...] = (),
                       config: ProvenanceConfig = ProvenanceConfig()) -> dict:
    """Everything above plus the Python version and the UTC date (ISO 8601, seconds)."""
    return {"code": code_state(repo_dir, exclude, config), "cpu": cpu_info(config), "torch": torch_version(),
            "python": platform.python_version(),
            "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()}
