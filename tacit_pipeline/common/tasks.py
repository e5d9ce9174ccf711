"""The registry of tasks: every fact about a task in one ``TaskSpec`` entry (layer 0).

A spec holds what the stages need to know about one task: its arms, control rate (and the
physics timestep x substeps that give it), θ_on, demonstrations, sweeps and evaluation seeds,
how many placements and held-out cases it has, its scene family (which names its success
rule, stage metrics, placements and scene), its objects, camera, whether it belongs to the
simulation benchmark (Tables IV and V) or to the robot-like tasks of ``make run``, and its
display labels. Everything else reads the registry: the simulator (``tacit_pipeline.sim``
maps a spec's scene family to its rule functions), the episode validator's control rates,
the label chain's θ_on, the rollout design, the Dagster code location (one asset group per
task, built from ``task_names()``), the plan of ``make run`` / ``make sim`` and the report's
task lists and row labels.

Adding a task of an existing scene family is one ``register_task(TaskSpec(...))`` (or one entry
of ``BUILTIN_TASKS``); a new family also needs its rule functions in ``tacit_pipeline.sim``
(docs/simulation.md). The registry is pure data: no MuJoCo and nothing from a higher layer.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import TypeVar

V = TypeVar("V")


@dataclass(frozen=True)
class TaskRate:
    """Control rate of one task: ``control_hz`` control steps per second, each ``substeps``
    physics steps long (physics timestep 1 / (control_hz * substeps))."""

    control_hz: float
    substeps: int

    @property
    def timestep(self) -> float:
        return 1.0 / (self.control_hz * self.substeps)


# the robot's 20 Hz (Paper §IV-C, as on the hardware): 2 ms physics steps x 25
ROBOT_RATE = TaskRate(control_hz=20.0, substeps=25)
# the paper's 30 Hz simulation rate (§IV-C "IsaacLab runs at 30 Hz"); 17 substeps keep the physics step at
# 1/510 s ~ 1.96 ms, next to the robot rate's 2 ms, so contacts behave alike on every task
PAPER_SIM_RATE = TaskRate(control_hz=30.0, substeps=17)
# θ_on of the paper's simulation tasks (Paper §III-A: "θ_on 5 cells on the robot and 20 in simulation to reflect
# their different contact-patch scales"); the robot-like 5 is ``labels.contact.EventConfig.theta_on``.
# Why the benchmark tasks take 20 on our pads (the same calibrated 20 x 15 grid of 1.96 mm^2 cells over the
# 9DTact's 28 x 21 mm gel, so a cell count carries over unscaled: 20 cells = 39 mm^2, 6.7 % of the pad): their
# settled patches are larger (median selected-finger patch over the contact frames: 56 cells on fruit, 46 on
# cube, 10 demonstrations each, against 28 on the ball and 15 on the peg, one each), so 20 opens an event on a
# real grip and not on a brushing fingertip, while it would sit at or above the ball's and peg's patches, which
# keep 5. peg_grid's settled in-hand patch is the peg's (median 15 cells) but its events open on the close's
# squeeze peak (about 30 cells); handover takes 20 for both hands (docs/simulation.md: coverage and accuracy).
PAPER_SIM_THETA_ON = 20.0  # cells
EVAL_SEEDS = (0, 1, 42)  # the paper's evaluation seeds, one session each (§IV "Evaluation protocol")
DEFAULT_N_DEMOS = 10  # demonstrations of a robot-like task: two per placement region (Paper §IV-A)
DEFAULT_EVAL_TRIALS = 2  # sweeps (trials per placement and evaluation seed) of a robot-like task (Paper §IV-D)
PAPER_SIM_SWEEPS = 3  # sweeps of a benchmark task (Paper §IV "Evaluation protocol": three per seed)
CAMERAS = ("front", "two_arm")  # the simulator's cameras (sim.config: SimConfig.camera, handover_camera)
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")  # a task name is one Dagster asset-key part and one directory


@dataclass(frozen=True)
class TaskSpec:
    """Everything the pipeline knows about one task (what the simulator does with ``scene``: its family's rules)."""

    name: str
    scene: str  # scene family: the scene, placements, success rule and stage metrics the simulator builds it with
    label: str  # the task's name at the head of a table row ("Peg grid")
    objects: tuple[str, ...]  # the movable objects (the family's bodies), in the episode's ``objects`` order
    placements: int  # demonstrated placements (regions, joint configurations) the family makes
    heldout: int  # held-out placements (Paper §IV-D) the family makes
    arms: int = 1
    rate: TaskRate = ROBOT_RATE
    camera: str = "front"  # one of CAMERAS
    theta_on: float | None = None  # cells; None: the label chain's robot-like default (EventConfig.theta_on)
    benchmark: bool = False  # a simulation-benchmark task (Tables IV, V; `make sim`), else robot-like (`make run`)
    benchmark_label: str | None = None  # its Table IV / V row; None: ``label``
    n_demos: int = DEFAULT_N_DEMOS  # simulated demonstrations
    eval_trials: int = DEFAULT_EVAL_TRIALS  # sweeps: trials per placement and evaluation seed
    eval_seeds: tuple[int, ...] = EVAL_SEEDS  # one evaluation session per seed

    def __post_init__(self):
        where = f"task {self.name!r}"
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"{where}: field name: expected lower-case letters, digits and '_' (an asset key part)")
        checks = (("arms", self.arms >= 1, ">= 1"), ("objects", len(self.objects) >= 1, "at least one object name"),
                  ("placements", self.placements >= 1, ">= 1"), ("heldout", self.heldout >= 0, ">= 0"),
                  ("rate", self.rate.control_hz > 0 and self.rate.substeps >= 1, "control_hz > 0, substeps >= 1"),
                  ("camera", self.camera in CAMERAS, f"one of {CAMERAS}"),
                  ("n_demos", self.n_demos >= 1, ">= 1"), ("eval_trials", self.eval_trials >= 1, ">= 1"),
                  ("eval_seeds", len(self.eval_seeds) >= 1, "at least one seed"))
        for field, ok, expected in checks:
            if not ok:
                raise ValueError(f"{where}: field {field}: expected {expected}, got {getattr(self, field)!r}")

    @property
    def table_label(self) -> str:
        """The row name of the simulation-benchmark tables (``benchmark_label``, else ``label``)."""
        return self.benchmark_label or self.label


BUILTIN_TASKS = (  # registry order: the robot-like tasks, then the benchmark in the paper's row order of Table IV
    TaskSpec("ball", scene="ball", label="Ball", objects=("ball",), placements=5, heldout=4),
    TaskSpec("peg", scene="peg", label="Peg", objects=("peg",), placements=5, heldout=4),
    # fruit, cube (Paper §IV-B): five positions per object, 25 joint configurations, 16 held-out joint cases;
    # two demonstrations per configuration (§IV "Simulation": 50)
    TaskSpec("fruit", scene="fruit", label="Fruit", objects=("orange", "lime"), placements=25, heldout=16,
             rate=PAPER_SIM_RATE, theta_on=PAPER_SIM_THETA_ON, benchmark=True, benchmark_label="Fruit placement",
             n_demos=50, eval_trials=PAPER_SIM_SWEEPS),
    # the paper's simulated peg insertion: a 3 x 3 peg/hole grid (9 pairs, 18 demonstrations), 4 held-out cells
    TaskSpec("peg_grid", scene="peg_grid", label="Peg grid", objects=("peg",), placements=9, heldout=4,
             rate=PAPER_SIM_RATE, theta_on=PAPER_SIM_THETA_ON, benchmark=True, benchmark_label="Peg insertion",
             n_demos=18, eval_trials=PAPER_SIM_SWEEPS),
    TaskSpec("cube", scene="cube", label="Cube", objects=("cube1", "cube2"), placements=25, heldout=16,
             rate=PAPER_SIM_RATE, theta_on=PAPER_SIM_THETA_ON, benchmark=True, benchmark_label="Cube stack",
             n_demos=50, eval_trials=PAPER_SIM_SWEEPS),
    # the bimanual task (Paper §IV "Simulation": five jug and two basket positions, 10 configurations, 20 demos)
    TaskSpec("handover", scene="handover", label="Handover", objects=("jug",), placements=10, heldout=8, arms=2,
             camera="two_arm", rate=PAPER_SIM_RATE, theta_on=PAPER_SIM_THETA_ON, benchmark=True,
             benchmark_label="Bimanual handover", n_demos=20, eval_trials=PAPER_SIM_SWEEPS),
)
_REGISTRY: dict[str, TaskSpec] = {s.name: s for s in BUILTIN_TASKS}


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to the registry (after the tasks already there). Register before building what lists the
    tasks (``assets.definitions.build_definitions``); a registered task is everywhere a task list is read."""
    if spec.name in _REGISTRY:
        raise ValueError(f"task {spec.name!r}: field name: expected a new task, it is registered already")
    _REGISTRY[spec.name] = spec
    return spec


def unregister_task(name: str) -> TaskSpec:
    """Remove task ``name`` from the registry and return its spec."""
    return _REGISTRY.pop(task_spec(name).name)


def is_task(name: str) -> bool:
    return name in _REGISTRY


def task_spec(name: str) -> TaskSpec:
    """The spec of task ``name``; ValueError (one line) for a task that is not registered."""
    spec = _REGISTRY.get(name)
    if spec is None:
        raise ValueError(f"task {name!r}: field task: expected one of {tuple(_REGISTRY)}")
    return spec


def task_specs(benchmark: bool | None = None) -> tuple[TaskSpec, ...]:
    """Every registered spec in registry order; ``benchmark`` True / False: only the simulation-benchmark /
    only the robot-like tasks."""
    return tuple(s for s in _REGISTRY.values() if benchmark is None or s.benchmark == benchmark)


def task_names(benchmark: bool | None = None) -> tuple[str, ...]:
    """The names of ``task_specs(benchmark)``."""
    return tuple(s.name for s in task_specs(benchmark))


def task_scene(name: str) -> str:
    """The scene family of task ``name``; a task outside the registry (a recording's own name) is its own."""
    spec = _REGISTRY.get(name)
    return name if spec is None else spec.scene


def task_label(name: str) -> str:
    """The task's name at the head of a table row (``TaskSpec.label``; unregistered: the capitalised name)."""
    spec = _REGISTRY.get(name)
    return name.capitalize() if spec is None else spec.label


def benchmark_label(name: str) -> str:
    """The task's row of the simulation-benchmark tables (``TaskSpec.table_label``; unregistered: the name)."""
    spec = _REGISTRY.get(name)
    return name if spec is None else spec.table_label


def control_rates() -> tuple[float, ...]:
    """The control rates (Hz) of the registered tasks, ascending: the rates a recorded episode may have."""
    return tuple(sorted({float(s.rate.control_hz) for s in _REGISTRY.values()}))


class TaskSet(Collection):
    """The registered tasks whose scene family is one of ``scenes``, in registry order: a live view (a task
    registered later is in it). Iterates, tests membership and prints as the tuple of their names."""

    def __init__(self, scenes: Iterable[str]):
        self.scenes = tuple(scenes)

    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in _REGISTRY.values() if s.scene in self.scenes)

    def __contains__(self, task) -> bool:
        spec = _REGISTRY.get(task) if isinstance(task, str) else None
        return spec is not None and spec.scene in self.scenes

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def __eq__(self, other) -> bool:
        return isinstance(other, (tuple, TaskSet)) and self.names() == tuple(other)

    __hash__ = None

    def __repr__(self) -> str:
        return repr(self.names())


class TaskTable(Mapping):
    """task -> ``value(spec)`` for the registered tasks of ``tasks`` (a ``TaskSet``; None: every registered
    task): a live, read-only view of the registry."""

    def __init__(self, value: Callable[[TaskSpec], V], tasks: TaskSet | None = None):
        self._value, self._tasks = value, tasks

    def _names(self) -> tuple[str, ...]:
        return tuple(_REGISTRY) if self._tasks is None else self._tasks.names()

    def __getitem__(self, task: str) -> V:
        if task not in _REGISTRY or (self._tasks is not None and task not in self._tasks):
            raise KeyError(task)
        return self._value(_REGISTRY[task])

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def __repr__(self) -> str:
        return repr(dict(self))


def scene_table(by_scene: Mapping[str, V]) -> TaskTable:
    """task -> ``by_scene[its scene family]``, for the registered tasks of the families ``by_scene`` names."""
    return TaskTable(lambda spec: by_scene[spec.scene], TaskSet(by_scene))
