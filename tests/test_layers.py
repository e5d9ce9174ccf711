"""The layers the code keeps, read from every module's imports (ast: module level and inside functions).

Ranks, lowest first; a module imports its own package or a package of a lower rank, never one of the same
rank beside it nor a higher one:

0. ``tacit_pipeline.common``: utilities and the task registry;
1. ``tacit_pipeline.episodes``: the raw episode format and its validator;
2. ``tacit_pipeline.labels`` (the label chain) and ``tacit_pipeline.sim`` (the simulator), side by side;
3. ``tacit_pipeline.evaluation`` (rollouts, metrics, report), ``tacit_pipeline.export`` (copies of our stores in
   other tools' layouts, and the LeRobot importer) and ``tacit_pipeline.viz`` (the episode viewer, which draws
   labels), side by side;
4. ``policies``: torch models, training and the closed loop;
5. ``assets``: the Dagster wiring.

The library (``tacit_pipeline``) and ``policies`` never import Dagster, and importing any module of
``tacit_pipeline.evaluation`` (or the simulator's pure task modules) leaves MuJoCo unloaded.
"""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tacit_pipeline", "policies", "assets")
RANKS = {
    "tacit_pipeline.common": 0,
    "tacit_pipeline.episodes": 1,
    "tacit_pipeline.labels": 2, "tacit_pipeline.sim": 2,
    "tacit_pipeline.evaluation": 3, "tacit_pipeline.export": 3, "tacit_pipeline.viz": 3,
    "policies": 4,
    "assets": 5,
}
DAGSTER = ("dagster", "dagster_k8s", "dagster_postgres", "dagster_webserver")
# the simulator's modules that hold pure data and rules over arrays (the evaluation reads them)
PURE_SIM = ("families", "placements", "rules", "stages", "surfaces", "task_config")


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.AST, module: str, is_package: bool):
    """(imported module, line) of every import in ``tree`` (relative imports resolved against ``module``)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            yield name, node.lineno


def package_of(name: str) -> str | None:
    """The layer package a dotted module name belongs to (None: outside the layers, e.g. numpy)."""
    for pkg in sorted(RANKS, key=len, reverse=True):
        if name == pkg or name.startswith(pkg + "."):
            return pkg
    return None


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """Every import of ``module`` (its source) that crosses the layers, one line each."""
    own = package_of(module)
    out = []
    for name, line in _imports(ast.parse(source), module, is_package):
        top = name.split(".")[0]
        if top in DAGSTER and own != "assets":
            out.append(f"{module}:{line} imports {name} (only assets/ wires Dagster)")
        target = package_of(name)
        if own is None or target is None or target == own:
            continue
        if RANKS[target] >= RANKS[own]:
            out.append(f"{module}:{line} imports {name} ({target}, rank {RANKS[target]}; {own} is rank {RANKS[own]})")
    return out


def _tree():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield _module(path), path


def test_every_module_is_in_a_layer():
    """A new subpackage must be placed in RANKS (and its rank documented above)."""
    outside = [m for m, _ in _tree() if package_of(m) is None and m != "tacit_pipeline"]
    assert outside == []


def test_every_import_keeps_the_layers():
    found = [v for m, path in _tree() for v in violations(m, path.read_text(), path.name == "__init__.py")]
    assert found == []


def test_the_scan_finds_an_import_inside_a_function_and_a_sibling():
    """The scan is not vacuous: an upward import hidden in a function, a sibling of the same rank, Dagster in
    the library and a relative import are all found."""
    up = "def f():\n    from tacit_pipeline.evaluation.metrics import EvalConfig\n"
    assert violations("tacit_pipeline.sim.tasks", up) == [
        "tacit_pipeline.sim.tasks:2 imports tacit_pipeline.evaluation.metrics (tacit_pipeline.evaluation, rank 3; "
        "tacit_pipeline.sim is rank 2)"]
    assert len(violations("tacit_pipeline.labels.x", "import tacit_pipeline.sim.env\n")) == 1
    assert len(violations("policies.train", "import dagster as dg\n")) == 1
    assert violations("assets.raw", "import dagster as dg\nfrom .resources import TacitSettings\n") == []
    assert len(violations("tacit_pipeline.sim.x", "from ..evaluation import rollout\n")) == 1
    assert violations("tacit_pipeline.evaluation.report", "from tacit_pipeline.sim.stages import X\n") == []


def _loaded_mujoco(modules: list[str]) -> list[str]:
    """The mujoco modules loaded after importing ``modules`` in a fresh interpreter."""
    code = ("import importlib, json, sys\n"
            f"for m in {modules!r}:\n    importlib.import_module(m)\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'mujoco')))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def evaluation_modules() -> list[str]:
    return sorted(m for m, _ in _tree() if package_of(m) == "tacit_pipeline.evaluation")


@pytest.mark.slow
def test_evaluation_imports_no_mujoco(evaluation_modules):
    pure = [f"tacit_pipeline.sim.{m}" for m in PURE_SIM] + ["tacit_pipeline.common.tasks"]
    assert len(evaluation_modules) >= 6 and _loaded_mujoco(evaluation_modules + pure) == []


@pytest.mark.slow
def test_the_mujoco_check_sees_the_simulator():
    """The subprocess check can fail: the simulator's env does load MuJoCo."""
    assert "mujoco" in _loaded_mujoco(["tacit_pipeline.sim.env"])
