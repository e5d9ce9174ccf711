"""The scene families the simulator knows, and the registered tasks of each (Paper §IV-A, §IV-B).

A task's spec (``common.tasks``) names its scene family; the simulator builds the task with
that family's scene, placements, success rule and stage metrics. The families by kind:

- one movable object, a fixed receptacle: ``ball`` (into a basket), ``peg`` (into a fixture);
- two movable objects, two grasps per demonstration: ``fruit``, ``cube``;
- a peg whose fixture moves with it, a (peg, hole) pair per configuration: ``peg_grid``;
- two arms, the object passing from hand 0 to hand 1: ``handover``.

The task sets here (``TASKS``, ``SINGLE_TASKS`` ...) and ``OBJECT_NAMES`` are live views of the
registry: a task registered with an existing family is in them, and every rule of the
simulator dispatches on the family (``scene``), never on a task's name. Pure data, no MuJoCo.
"""
from __future__ import annotations

from tacit_pipeline.common.tasks import TaskSet, TaskTable, is_task, task_spec

SINGLE_SCENES = ("ball", "peg")
PAIR_SCENES = ("fruit", "cube")  # two movable objects, two grasps per demonstration
GRID_SCENES = ("peg_grid",)  # one movable object; its fixture moves with it (a (peg, hole) pair per configuration)
FIXTURE_SCENES = ("peg", "peg_grid")  # a peg inserted into a fixture
BIMANUAL_SCENES = ("handover",)  # two arms (format arms = 2): the jug passes from hand 0 to hand 1
SCENES = SINGLE_SCENES + PAIR_SCENES + GRID_SCENES + BIMANUAL_SCENES  # every family the simulator builds

TASKS = TaskSet(SCENES)  # every registered task the simulator can run
SINGLE_TASKS = TaskSet(SINGLE_SCENES)
PAIR_TASKS = TaskSet(PAIR_SCENES)
GRID_TASKS = TaskSet(GRID_SCENES)
FIXTURE_TASKS = TaskSet(FIXTURE_SCENES)
BIMANUAL_TASKS = TaskSet(BIMANUAL_SCENES)
OBJECT_NAMES = TaskTable(lambda spec: list(spec.objects), TASKS)  # task -> its movable objects' names


def check_task(task: str) -> None:
    """ValueError (one line) unless ``task`` is registered with a scene family the simulator builds."""
    if task not in TASKS:
        if is_task(task):
            raise ValueError(f"sim {task}: field scene: expected one of {SCENES}, got {task_spec(task).scene!r}")
        raise ValueError(f"sim: field task: expected one of {TASKS}, got {task!r}")


def scene(task: str) -> str:
    """The scene family of a simulated task."""
    check_task(task)
    return task_spec(task).scene


def task_arms(task: str) -> int:
    """Number of arms of a task's robot (its spec: 2 for the bimanual handover, 1 otherwise)."""
    check_task(task)
    return task_spec(task).arms


def n_objects(task: str) -> int:
    check_task(task)
    return len(task_spec(task).objects)
