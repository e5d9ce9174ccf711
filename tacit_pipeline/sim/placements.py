"""Placements of every scene family (Paper §IV-A, §IV-B, §IV-D): the demonstrated placements and the held-out ones.

Ball and peg: five placement regions of the movable object (four corners and the centre of a 12 x 16 cm
support, as the paper's peg support), seeded jitter inside a region, and four held-out placements inside the
five centres' convex hull (50 mm from the nearest one). Fruit and cube: five positions per object, 25 joint
configurations (placement i: object 1 at position i // 5, object 2 at i % 5) and 16 held-out joint cases
(4 x 4) inside each object's hull. Peg grid: a 3 x 3 grid of (peg xy, hole xy) pairs, the fixture translated
with the peg, and the four grid-cell centres held out. Handover: five jug and two basket positions, 10
configurations (jug i // 2, basket i % 2), and the jug at the four midpoints between the centre and the
corners, with either basket (8 held out).

``PLACEMENTS`` / ``HELDOUT`` map every registered task to its family's arrays (a live view of the task
registry; the spec's ``placements`` / ``heldout`` counts are checked against them). Pure numpy, no MuJoCo.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.common.tasks import TaskSpec, TaskTable, scene_table
from tacit_pipeline.sim.families import (
    BIMANUAL_TASKS,
    GRID_TASKS,
    PAIR_SCENES,
    SINGLE_SCENES,
    TASKS,
    check_task,
    scene,
)
from tacit_pipeline.sim.task_config import TaskConfig

_CENTRE = np.array(TaskConfig().support_center)
_HALF = np.array(TaskConfig().support_half)  # 12 x 16 cm support
_CORNERS = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float)


def corner_centre_positions(centre, half) -> np.ndarray:
    """Five positions (5, 2): the four corners and the centre of a 2*half support (a die's five),
    in the order of the ball / peg regions (two corners, centre, two corners)."""
    c, h = np.asarray(centre, float), np.asarray(half, float)
    return np.vstack([c[None] + _CORNERS[:2] * h, c[None], c[None] + _CORNERS[2:] * h])


def fruit_positions(centre, half) -> np.ndarray:
    """Fruit (Paper §IV-B): five positions per fruit over its 10 x 4 cm support, the corners
    and the centre (``half`` = (2 cm, 5 cm))."""
    return corner_centre_positions(centre, half)


def fruit_heldout(centre, half) -> np.ndarray:
    """Fruit held-out positions (Paper §IV-D): four points (4, 2) on the long edges of the
    support, (+-half_x, +-half_x) from the centre: sqrt(2) * 20 mm = 28.3 mm from the centre
    position and 30 mm from the nearest corner, so 28.3 mm from the nearest demonstrated one.
    That is near the largest nearest-demonstration separation in this hull (29.0 mm), as the
    paper says of its held-out distances."""
    c, h = np.asarray(centre, float), np.asarray(half, float)
    return c[None] + _CORNERS * h[0]


def cube_positions(centre, half) -> np.ndarray:
    """Cube (Paper §IV-B): five positions per cube over its 8 x 6 cm support in a zigzag,
    three on the near long edge (both ends and the middle) and two on the far one (at a
    quarter from either end): consecutive positions differ by (6 cm, 2 cm)."""
    c, (hx, hy) = np.asarray(centre, float), np.asarray(half, float)
    offsets = np.array([[-hx, -hy], [hx, -hy / 2], [-hx, 0.0], [hx, hy / 2], [-hx, hy]])
    return c[None] + offsets


def cube_heldout(centre, half) -> np.ndarray:
    """Cube held-out positions (Paper §IV-D): the midpoints (4, 2) of the four zigzag edges,
    on the support's centre line, each half of (6 cm, 2 cm) = sqrt(10) cm = 31.6 mm from both
    its end positions and farther from the others. (Corners + centre of 8 x 6 cm cannot give
    31.6 mm: its largest nearest-demonstration separation is 31.25 mm.)"""
    p = cube_positions(centre, half)
    return 0.5 * (p[:-1] + p[1:])


def grid_positions(centre, half, shape=(3, 3)) -> np.ndarray:
    """Peg grid (Paper §IV-B): the (nx * ny, 2) points of an nx x ny grid spanning 2 * half
    about ``centre``, row i = (x index i // ny, y index i % ny)."""
    c, h = np.asarray(centre, float), np.asarray(half, float)
    xs, ys = (np.linspace(-1.0, 1.0, int(n)) for n in shape)
    return c[None] + np.array([[x, y] for x in xs for y in ys]) * h


def grid_heldout(centre, half, shape=(3, 3)) -> np.ndarray:
    """Peg grid held-out points (Paper §IV-D): the centres ((nx - 1) * (ny - 1), 2) of the grid
    cells, same order as ``grid_positions``. A cell centre is the point of its cell farthest from
    the grid points, half the cell diagonal from its four corners: the 3 x 3 grid over 12 x 16 cm
    has 6 x 8 cm cells, so sqrt(30^2 + 40^2) = 50.0 mm, the paper's held-out separation."""
    p = grid_positions(centre, half, shape).reshape(int(shape[0]), int(shape[1]), 2)
    return (0.25 * (p[:-1, :-1] + p[1:, :-1] + p[:-1, 1:] + p[1:, 1:])).reshape(-1, 2)


def paired_placements(peg: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Peg grid configurations (N, 2, 2): row i = (peg xy, hole xy), the hole translated with the
    peg from its centre configuration (peg at ``support_center``, hole at ``fixture_center_xy``)."""
    p = np.asarray(peg, float)
    hole = p - np.asarray(cfg.support_center) + np.asarray(cfg.fixture_center_xy)
    return np.stack([p, hole], axis=1)


def joint_placements(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """All joint configurations (N1 * N2, 2, 2) of two objects: row i = (first[i // N2], second[i % N2])."""
    a, b = np.asarray(first, float), np.asarray(second, float)
    return np.stack([np.repeat(a, len(b), axis=0), np.tile(b, (len(a), 1))], axis=1)


def _pair_sets(cfg: TaskConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per pair family: (per-object positions (2, 5, 2), per-object held-out (2, 4, 2))."""
    fruit = [(fruit_positions(c, cfg.fruit_support_half), fruit_heldout(c, cfg.fruit_support_half))
             for c in cfg.fruit_support_centers]
    cube = [(cube_positions(c, cfg.cube_support_half), cube_heldout(c, cfg.cube_support_half))
            for c in cfg.cube_support_centers]
    return {s: (np.stack([p for p, _ in v]), np.stack([h for _, h in v])) for s, v in (("fruit", fruit),
                                                                                        ("cube", cube))}


def handover_placements(cfg: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """Handover configurations (10, 2, 2) (jug xy, basket xy), row i = (jug i // 2, basket i % 2), and the
    held-out ones (8, 2, 2): the jug halfway between the centre and each corner, with either basket."""
    jugs = corner_centre_positions(cfg.jug_support_center, cfg.jug_support_half)
    baskets = np.asarray(cfg.handover_basket_centers, float)
    held = np.asarray(cfg.jug_support_center)[None] + 0.5 * _CORNERS * np.asarray(cfg.jug_support_half)
    return joint_placements(jugs, baskets), joint_placements(held, baskets)


_TC = TaskConfig()
_PAIRS = _pair_sets(_TC)
# per-object demonstrated positions (K, 5, 2) and held-out positions (K, 4, 2) of the pair families
OBJECT_POSITIONS = scene_table({s: v[0] for s, v in _PAIRS.items()})
OBJECT_HELDOUT = scene_table({s: v[1] for s, v in _PAIRS.items()})
# per family: ball / peg: (5, 2) xy region centres and (4, 2) held-out xy; fruit / cube: (25, 2, 2) and
# (16, 2, 2) joint cases; peg_grid: (9, 2, 2) and (4, 2, 2) (peg xy, hole xy) pairs; handover: (10, 2, 2) and
# (8, 2, 2) (jug xy, basket xy)
SCENE_PLACEMENTS: dict[str, np.ndarray] = {
    **{s: corner_centre_positions(_CENTRE, _HALF) for s in SINGLE_SCENES},
    **{s: joint_placements(*_PAIRS[s][0]) for s in PAIR_SCENES},
    "peg_grid": paired_placements(grid_positions(_CENTRE, _HALF, _TC.peg_grid_shape), _TC),
    "handover": handover_placements(_TC)[0],
}
SCENE_HELDOUT: dict[str, np.ndarray] = {
    **{s: _CENTRE[None] + 0.5 * _CORNERS * _HALF for s in SINGLE_SCENES},
    **{s: joint_placements(*_PAIRS[s][1]) for s in PAIR_SCENES},
    "peg_grid": paired_placements(grid_heldout(_CENTRE, _HALF, _TC.peg_grid_shape), _TC),
    "handover": handover_placements(_TC)[1],
}


def _counted(spec: TaskSpec, by_scene: dict[str, np.ndarray], field: str) -> np.ndarray:
    """The family's placements of ``spec``, checked against the count the spec declares."""
    out = by_scene[spec.scene]
    if len(out) != getattr(spec, field):
        raise ValueError(f"task {spec.name!r}: field {field}: expected {len(out)} (what scene family "
                         f"{spec.scene!r} makes), got {getattr(spec, field)}")
    return out


PLACEMENTS = TaskTable(lambda spec: _counted(spec, SCENE_PLACEMENTS, "placements"), TASKS)
HELDOUT = TaskTable(lambda spec: _counted(spec, SCENE_HELDOUT, "heldout"), TASKS)


def placement_xy(task: str, placement: int | np.ndarray) -> np.ndarray:
    """Region centre (2,) of placement index 0..4, or an explicit xy (e.g. a HELDOUT row);
    for a pair task the joint configuration (2, 2) of index 0..24, or an explicit (2, 2);
    for peg_grid the (peg xy, hole xy) pair (2, 2) of index 0..8, or an explicit pair."""
    check_task(task)
    if np.ndim(placement) == 0:
        p = int(placement)
        if not 0 <= p < len(PLACEMENTS[task]):
            raise ValueError(f"sim {task}: field placement: expected 0..{len(PLACEMENTS[task]) - 1}, got {p}")
        return PLACEMENTS[task][p].copy()
    xy = np.asarray(placement, float)
    shape = PLACEMENTS[task].shape[1:]
    if xy.shape != shape:
        raise ValueError(f"sim {task}: field placement: expected an index or an {shape} xy, got shape {xy.shape}")
    return xy.copy()


def jittered_xy(task: str, placement, rng: np.random.Generator, cfg: TaskConfig) -> np.ndarray:
    """Object xy: the region centre plus uniform jitter of half-width ``cfg.jitter`` (each object its own;
    peg_grid: one offset shared by the peg and the hole, which translate together)."""
    centre = placement_xy(task, placement)
    if task in GRID_TASKS:
        return centre + rng.uniform(-cfg.jitter, cfg.jitter, size=2)[None]
    if task in BIMANUAL_TASKS:  # the jug moves, the basket stays at its position
        return centre + np.array([[1.0, 1.0], [0.0, 0.0]]) * rng.uniform(-cfg.jitter, cfg.jitter, size=2)[None]
    return centre + rng.uniform(-cfg.jitter, cfg.jitter, size=centre.shape)


def rest_heights(task: str, cfg: TaskConfig) -> np.ndarray:
    """Centre height (K,) of each movable object resting on the table."""
    return np.asarray({
        "ball": [cfg.ball_radius], "peg": [cfg.peg_half[2]], "peg_grid": [cfg.peg_half[2]],
        "fruit": [cfg.orange_radius, cfg.lime_radius], "cube": [cfg.cube_half, cfg.cube_half],
        "handover": [cfg.jug_half_height],
    }[scene(task)], float)
