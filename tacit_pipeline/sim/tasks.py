"""Simulated task scenes, placements and success (Paper §IV-A, §IV-B, §IV-D).

Ball: grasp a ball (35 mm radius) from the table and release it into a basket.
Peg: grasp a square peg and insert it into a fixture with a square hole.
Each task has five placement regions of the movable object (four corners and the centre of
a 12 x 16 cm area, as the paper's peg support), seeded jitter inside a region, and
held-out placements inside the five centres' convex hull (50 mm from the nearest one).

Fruit and cube (Paper §IV-B, the paper's simulation tasks) move two objects each: five
positions per object, 25 joint configurations (placement index i: object 1 at position
i // 5, object 2 at i % 5), and 16 held-out joint cases (4 x 4) inside each object's hull.
Fruit: an orange and a lime into the basket. Cube: cube 1 onto a fixed base block, then
cube 2 onto cube 1 (the stage metrics of Table V are sequential: the second-cube stage
requires the first stack, so both cubes are moved and the tower has a fixed foundation).

Peg grid (Paper §IV-B "a paired 3 x 3 peg/hole grid over 12 x 16 cm", the paper's
simulated peg insertion): the peg of task peg on a 3 x 3 grid over the same 12 x 16 cm
support, the fixture translated with it (peg and hole move together, the peg-to-hole offset
is that of task peg at every configuration). Placement index i = 0..8 is grid point
(i // 3, i % 3) along (x, y); a configuration is the pair (peg xy, hole xy), a (2, 2) row
as the pair tasks' joint cases, so explicit held-out pairs are (2, 2) arrays too. The
seeded jitter translates the pair together (one offset). The fixture is a mocap body placed
at reset; the episode records the hole xy in its attribute ``fixture_xy``. Held-out: the
four grid-cell centres, 50.0 mm from the nearest demonstrated pair (Paper §IV-D).

Handover (Paper §IV "Simulation", the bimanual task: "two arms with two hands; five jug and two
basket positions"): two arms facing each other across the table (arm 0 at the origin facing +x,
arm 1 at ``TaskConfig.handover_arm1_base_xy`` facing -x; names prefixed ``a0_`` / ``a1_``,
``robot.ARM_PREFIXES``), a jug (upright cylinder body with a box handle on its +x side, toward
arm 1) at five positions on arm 0's side (corners and centre of ``jug_support_half`` about
``jug_support_center``) and a basket (a mocap body, moved at reset as peg_grid's fixture) at two
positions on arm 1's side: 10 configurations, placement i = (jug i // 2, basket i % 2), a
(2, 2) row (jug xy, basket xy); the seeded jitter moves the jug only. Held-out: the jug at the
four midpoints between the centre and the corners, with either basket (8). Arm 0 grasps the jug
and brings it to a handover pose, arm 1 takes it, arm 0 lets go, arm 1 places it in the basket.
Success (``handover_success``): a confirmed transfer (hand 1 touching the jug, hand 0 not, the
jug clear of the table, ``transfer_hold_steps`` consecutive steps) followed by the jug inside
the basket for ``success_hold_steps`` steps while quasi-static.

Success (Paper §IV-D, simulation): the endpoint geometry holds for ``success_hold_steps``
consecutive control steps while the objects are quasi-static (speed below a threshold):
ball centre inside the basket volume; peg bottom below the fixture top with its centre
inside the hole (peg_grid: the hole where its configuration put the fixture, relative
pose); both fruits inside the basket (containment); the tower base / cube 1 / cube 2 in
relative pose (stacked).

Stages (``stage_metrics``; per frame ``stage_frames`` for ball and peg): Table V's fixed stage metrics for
fruit, cube and peg_grid, handover's, and ours for ball and peg (the paper scores its real ball and peg trials
by stage from video). Ball: touched (first tactile activation), grasped (the hand touches the ball and it is
off the table: centre over ``grasp_rise`` above its start), lifted (centre over ``stage_lift_height`` above its
start), over_basket (lifted within ``over_basket_radius`` of the basket centre in xy), released_inside (inside
the basket volume, the hand not touching it), each reached at or after the one before, and placed, the success
rule itself. Peg: touched, grasped, lifted as the ball's, above_hole (lifted over the hole's opening), in
order; moved (Table VI's "peg moved", counted on its own) and inserted (the success rule). Every rule reads
only per-step arrays a trial log carries: the object poses, the hand-object contacts, the tactile activation
and the object speed (simulator truth the policy never sees). ``STAGE_CHAINS`` orders each task's stages for
a failed trial's "last stage reached", ``SECURED_STAGES`` names the stages that mean an object is in hand.

Geom groups: 0 static scene, 1 robot, 2 movable objects, 3 invisible helpers.
"""
from __future__ import annotations

import mujoco
import numpy as np

from tacit_pipeline.sim.config import SimConfig, TaskConfig
from tacit_pipeline.sim.robot import ARM_PREFIXES, actuators_xml, arm_xml

SINGLE_TASKS = ("ball", "peg")
PAIR_TASKS = ("fruit", "cube")  # two movable objects, two grasps per demonstration
GRID_TASKS = ("peg_grid",)  # one movable object; its fixture moves with it (a (peg, hole) pair per configuration)
FIXTURE_TASKS = ("peg", "peg_grid")  # a peg inserted into a fixture
BIMANUAL_TASKS = ("handover",)  # two arms (format arms = 2): the jug passes from hand 0 to hand 1
TASKS = SINGLE_TASKS + PAIR_TASKS + GRID_TASKS + BIMANUAL_TASKS
_CENTRE = np.array(TaskConfig().support_center)
_HALF = np.array(TaskConfig().support_half)  # 12 x 16 cm support
_CORNERS = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float)
OBJECT_NAMES = {"ball": ["ball"], "peg": ["peg"], "fruit": ["orange", "lime"], "cube": ["cube1", "cube2"],
                "peg_grid": ["peg"], "handover": ["jug"]}


def task_arms(task: str) -> int:
    """Number of arms of a task's robot: 2 for the bimanual handover, 1 otherwise."""
    check_task(task)
    return 2 if task in BIMANUAL_TASKS else 1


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
    """Per pair task: (per-object positions (2, 5, 2), per-object held-out (2, 4, 2))."""
    fruit = [(fruit_positions(c, cfg.fruit_support_half), fruit_heldout(c, cfg.fruit_support_half))
             for c in cfg.fruit_support_centers]
    cube = [(cube_positions(c, cfg.cube_support_half), cube_heldout(c, cfg.cube_support_half))
            for c in cfg.cube_support_centers]
    return {t: (np.stack([p for p, _ in v]), np.stack([h for _, h in v])) for t, v in (("fruit", fruit),
                                                                                        ("cube", cube))}


def handover_placements(cfg: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """Handover configurations (10, 2, 2) (jug xy, basket xy), row i = (jug i // 2, basket i % 2), and the
    held-out ones (8, 2, 2): the jug halfway between the centre and each corner, with either basket."""
    jugs = corner_centre_positions(cfg.jug_support_center, cfg.jug_support_half)
    baskets = np.asarray(cfg.handover_basket_centers, float)
    held = np.asarray(cfg.jug_support_center)[None] + 0.5 * _CORNERS * np.asarray(cfg.jug_support_half)
    return joint_placements(jugs, baskets), joint_placements(held, baskets)


_PAIRS = _pair_sets(TaskConfig())
# per-object demonstrated positions (K, 5, 2) and held-out positions (K, 4, 2) of the pair tasks
OBJECT_POSITIONS: dict[str, np.ndarray] = {t: v[0] for t, v in _PAIRS.items()}
OBJECT_HELDOUT: dict[str, np.ndarray] = {t: v[1] for t, v in _PAIRS.items()}
_TC = TaskConfig()
# ball / peg: (5, 2) xy region centres and (4, 2) held-out xy; fruit / cube: (25, 2, 2) and (16, 2, 2) joint cases;
# peg_grid: (9, 2, 2) and (4, 2, 2) (peg xy, hole xy) pairs
PLACEMENTS: dict[str, np.ndarray] = {
    **{t: corner_centre_positions(_CENTRE, _HALF) for t in SINGLE_TASKS},
    **{t: joint_placements(*OBJECT_POSITIONS[t]) for t in PAIR_TASKS},
    "peg_grid": paired_placements(grid_positions(_CENTRE, _HALF, _TC.peg_grid_shape), _TC),
    "handover": handover_placements(_TC)[0],
}
HELDOUT: dict[str, np.ndarray] = {
    **{t: _CENTRE[None] + 0.5 * _CORNERS * _HALF for t in SINGLE_TASKS},
    **{t: joint_placements(*OBJECT_HELDOUT[t]) for t in PAIR_TASKS},
    "peg_grid": paired_placements(grid_heldout(_CENTRE, _HALF, _TC.peg_grid_shape), _TC),
    "handover": handover_placements(_TC)[1],
}
STATIC = 'group="0" contype="1" conaffinity="3"'
MOVABLE = 'group="2" contype="1" conaffinity="3"'


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


def check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"sim: field task: expected one of {TASKS}, got {task!r}")


def n_objects(task: str) -> int:
    check_task(task)
    return len(OBJECT_NAMES[task])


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
    check_task(task)
    return np.asarray({
        "ball": [cfg.ball_radius], "peg": [cfg.peg_half[2]], "peg_grid": [cfg.peg_half[2]],
        "fruit": [cfg.orange_radius, cfg.lime_radius], "cube": [cfg.cube_half, cfg.cube_half],
        "handover": [cfg.jug_half_height],
    }[task], float)


def _box(name: str, pos, half, rgba: str, attrs: str = STATIC) -> str:
    return f'<geom name="{name}" type="box" pos="{_f(pos)}" size="{_f(half)}" rgba="{rgba}" {attrs}/>'


def basket_xml(cfg: TaskConfig) -> str:
    cx, cy = cfg.basket_center_xy
    hx, hy = cfg.basket_inner_half
    t, h = cfg.basket_wall_thickness, cfg.basket_wall_height
    col = "0.55 0.35 0.2 1"
    return "".join([
        _box("basket_floor", (cx, cy, t / 2), (hx + t, hy + t, t / 2), col),
        _box("basket_wall_xn", (cx - hx - t / 2, cy, h / 2), (t / 2, hy + t, h / 2), col),
        _box("basket_wall_xp", (cx + hx + t / 2, cy, h / 2), (t / 2, hy + t, h / 2), col),
        _box("basket_wall_yn", (cx, cy - hy - t / 2, h / 2), (hx, t / 2, h / 2), col),
        _box("basket_wall_yp", (cx, cy + hy + t / 2, h / 2), (hx, t / 2, h / 2), col),
    ])


def _fixture_walls(cx: float, cy: float, cfg: TaskConfig) -> str:
    a, w, h = cfg.fixture_hole_half, cfg.fixture_wall, cfg.fixture_height
    col = "0.2 0.45 0.75 1"
    return "".join([
        _box("fixture_xn", (cx - a - w / 2, cy, h / 2), (w / 2, a + w, h / 2), col),
        _box("fixture_xp", (cx + a + w / 2, cy, h / 2), (w / 2, a + w, h / 2), col),
        _box("fixture_yn", (cx, cy - a - w / 2, h / 2), (a, w / 2, h / 2), col),
        _box("fixture_yp", (cx, cy + a + w / 2, h / 2), (a, w / 2, h / 2), col),
    ])


def fixture_xml(cfg: TaskConfig) -> str:
    """The peg task's fixture: four static walls around the hole at ``fixture_center_xy``."""
    return _fixture_walls(*cfg.fixture_center_xy, cfg)


FIXTURE_BODY = "fixture"  # peg_grid: the mocap body carrying the fixture (its position is the hole centre)


def moving_fixture_xml(cfg: TaskConfig) -> str:
    """The peg grid's fixture: the same walls on a mocap body at the hole centre (the env moves it
    to the configuration's hole xy at reset; mocap bodies are fixed in the physics, as static geoms)."""
    cx, cy = cfg.fixture_center_xy
    return f'<body name="{FIXTURE_BODY}" mocap="true" pos="{_f((cx, cy, 0.0))}">{_fixture_walls(0.0, 0.0, cfg)}</body>'



BASKET_BODY = "basket"  # handover: the mocap body carrying the basket (its position is the basket centre)


def handover_basket_xml(cfg: TaskConfig) -> str:
    """The handover basket: floor and walls on a mocap body at the basket centre (the env moves it to the
    configuration's basket xy at reset)."""
    hx, hy = cfg.handover_basket_inner_half
    t, h = cfg.basket_wall_thickness, cfg.basket_wall_height
    col = "0.55 0.35 0.2 1"
    walls = "".join([
        _box("basket_floor", (0, 0, t / 2), (hx + t, hy + t, t / 2), col),
        _box("basket_wall_xn", (-hx - t / 2, 0, h / 2), (t / 2, hy + t, h / 2), col),
        _box("basket_wall_xp", (hx + t / 2, 0, h / 2), (t / 2, hy + t, h / 2), col),
        _box("basket_wall_yn", (0, -hy - t / 2, h / 2), (hx, t / 2, h / 2), col),
        _box("basket_wall_yp", (0, hy + t / 2, h / 2), (hx, t / 2, h / 2), col),
    ])
    cx, cy = cfg.handover_basket_centers[0]
    return f'<body name="{BASKET_BODY}" mocap="true" pos="{_f((cx, cy, 0.0))}">{walls}</body>'


def jug_xml(cfg: TaskConfig) -> str:
    """The handover jug (ours; the paper names no shape): an upright cylinder body and a box handle on its +x
    side, one free body whose origin is the body's centre."""
    r, h = cfg.jug_radius, cfg.jug_half_height
    hx, hy, hz = cfg.jug_handle_half
    fr = _f(cfg.jug_friction)
    return (f'<body name="jug" pos="0.4 0 {h:.6g}"><freejoint name="jug_free"/>'
            f'<geom name="jug_geom" type="cylinder" size="{r:.6g} {h:.6g}" mass="{0.8 * cfg.jug_mass:.6g}" '
            f'condim="4" friction="{fr}" rgba="0.3 0.55 0.8 1" {MOVABLE}/>'
            f'<geom name="jug_handle" type="box" pos="{cfg.jug_handle_offset:.6g} 0 {h - hz:.6g}" '
            f'size="{hx:.6g} {hy:.6g} {hz:.6g}" mass="{0.2 * cfg.jug_mass:.6g}" condim="4" friction="{fr}" '
            f'rgba="0.25 0.45 0.7 1" {MOVABLE}/>'
            f'<geom name="jug_bridge" type="box" pos="{0.5 * (r + cfg.jug_handle_offset - hx):.6g} 0 {h - 0.01:.6g}" '
            f'size="{0.5 * (cfg.jug_handle_offset - hx - r) + 0.002:.6g} 0.005 0.01" mass="0.001" condim="4" '
            f'friction="{fr}" rgba="0.25 0.45 0.7 1" {MOVABLE}/></body>')


def cube_base_xml(cfg: TaskConfig) -> str:
    """The fixed base block the cube tower stands on."""
    cx, cy = cfg.cube_base_center_xy
    h = cfg.cube_base_half
    return _box("cube_base", (cx, cy, h), (h, h, h), "0.45 0.45 0.5 1")


def _sphere_body(name: str, radius: float, mass: float, friction, rgba: str) -> str:
    return (f'<body name="{name}" pos="0.5 0 {radius:.6g}"><freejoint name="{name}_free"/>'
            f'<geom name="{name}_geom" type="sphere" size="{radius:.6g}" mass="{mass:.6g}" condim="6" '
            f'friction="{_f(friction)}" rgba="{rgba}" {MOVABLE}/></body>')


def _cube_body(name: str, half: float, mass: float, friction, rgba: str) -> str:
    return (f'<body name="{name}" pos="0.5 0 {half:.6g}"><freejoint name="{name}_free"/>'
            f'<geom name="{name}_geom" type="box" size="{half:.6g} {half:.6g} {half:.6g}" mass="{mass:.6g}" '
            f'condim="4" friction="{_f(friction)}" rgba="{rgba}" {MOVABLE}/></body>')


def object_xml(task: str, cfg: TaskConfig) -> str:
    """The movable objects at the origin of their free joints (the env places them at reset)."""
    if task == "ball":
        r = cfg.ball_radius
        return (f'<body name="ball" pos="0.5 0 {r:.6g}"><freejoint name="ball_free"/>'
                f'<geom name="ball_geom" type="sphere" size="{r:.6g}" mass="{cfg.ball_mass:.6g}" condim="6" '
                f'friction="{_f(cfg.ball_friction)}" rgba="0.95 0.45 0.1 1" {MOVABLE}/></body>')
    if task == "fruit":
        return (_sphere_body("orange", cfg.orange_radius, cfg.fruit_mass, cfg.fruit_friction, "0.95 0.5 0.05 1")
                + _sphere_body("lime", cfg.lime_radius, cfg.fruit_mass, cfg.fruit_friction, "0.45 0.8 0.15 1"))
    if task == "cube":
        return (_cube_body("cube1", cfg.cube_half, cfg.cube_mass, cfg.cube_friction, "0.85 0.2 0.2 1")
                + _cube_body("cube2", cfg.cube_half, cfg.cube_mass, cfg.cube_friction, "0.2 0.35 0.85 1"))
    if task == "handover":
        return jug_xml(cfg)
    hx, hy, hz = cfg.peg_half
    return (f'<body name="peg" pos="0.5 0 {hz:.6g}"><freejoint name="peg_free"/>'
            f'<geom name="peg_geom" type="box" size="{hx:.6g} {hy:.6g} {hz:.6g}" mass="{cfg.peg_mass:.6g}" condim="4" '
            f'friction="{_f(cfg.peg_friction)}" rgba="0.85 0.8 0.2 1" {MOVABLE}/></body>')


def receptacle_xml(task: str, cfg: TaskConfig) -> str:
    """The static goal of the task: basket (ball, fruit), fixture (peg), base block (cube); peg_grid: the
    fixture on a mocap body."""
    return {"ball": basket_xml, "fruit": basket_xml, "peg": fixture_xml, "cube": cube_base_xml,
            "peg_grid": moving_fixture_xml, "handover": handover_basket_xml}[task](cfg)


def scene_xml(task: str, config: SimConfig) -> str:
    """Full MJCF of one task: floor, table, receptacle, movable objects, robot and actuators."""
    check_task(task)
    tc = config.task
    tx, ty = tc.table_center_xy
    table = _box("table", (tx, ty, -tc.table_half[2]), tc.table_half, "0.75 0.72 0.68 1")
    receptacle = receptacle_xml(task, tc)
    floor = (f'<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 {tc.floor_z:.6g}" '
             f'rgba="0.35 0.35 0.38 1" {STATIC}/>')
    if task in BIMANUAL_TASKS:  # arm 0 at the origin facing +x, arm 1 across the table facing -x
        (bx, by), yaw = tc.handover_arm1_base_xy, tc.handover_arm1_base_yaw
        robot = (arm_xml(config.robot, prefix=ARM_PREFIXES[0], base_pos=(0.0, 0.0, 0.0), base_yaw=0.0)
                 + arm_xml(config.robot, prefix=ARM_PREFIXES[1], base_pos=(bx, by, 0.0), base_yaw=yaw))
        actuators = actuators_xml(config.robot, ARM_PREFIXES)
    else:
        robot, actuators = arm_xml(config.robot), actuators_xml(config.robot)
    return (
        f'<mujoco model="tacit_{task}"><compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{config.timestep:.17g}" integrator="{config.integrator}" cone="{config.cone}" '
        f'impratio="{config.impratio:.6g}"/>'
        f'<worldbody>{floor}{table}{receptacle}{object_xml(task, tc)}{robot}</worldbody>'
        f'{actuators}</mujoco>'
    )


def build_model(task: str, config: SimConfig) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(scene_xml(task, config))


def target_xy(task: str, cfg: TaskConfig) -> np.ndarray:
    """Centre (2,) of the receptacle: basket (ball, fruit), fixture hole (peg) or base block (cube);
    peg_grid: the hole of its centre configuration (the env knows where a configuration moved it:
    ``SimEnv.receptacle_xy``)."""
    check_task(task)
    return np.asarray({"ball": cfg.basket_center_xy, "fruit": cfg.basket_center_xy, "peg": cfg.fixture_center_xy,
                       "cube": cfg.cube_base_center_xy, "peg_grid": cfg.fixture_center_xy,
                       "handover": cfg.handover_basket_centers[0]}[task], float)


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, float))
    return m.reshape(3, 3)


def peg_bottom_z(pose7: np.ndarray, cfg: TaskConfig) -> float:
    """Lowest corner height of the peg box from its (7,) position + quaternion."""
    R = _quat_to_mat(pose7[3:])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(cfg.peg_half)
    return float(np.min(pose7[2] + corners @ R[2]))


def in_basket(pose7: np.ndarray, cfg: TaskConfig) -> bool:
    """Containment (Paper §IV-D): the object centre inside the basket volume."""
    p = np.asarray(pose7, float)
    inner = np.asarray(cfg.basket_inner_half)
    inside = np.all(np.abs(p[:2] - np.asarray(cfg.basket_center_xy)) < inner)
    return bool(inside and 0.0 < p[2] < cfg.basket_wall_height)


def fruit_contained(poses: np.ndarray, cfg: TaskConfig) -> bool:
    """Fruit endpoint (Paper §IV-D "containment for fruit"): both fruits inside the basket."""
    return all(in_basket(p, cfg) for p in np.asarray(poses, float))


def cube_base_pose(cfg: TaskConfig) -> np.ndarray:
    """(7,) pose of the fixed base block (upright, at its centre)."""
    cx, cy = cfg.cube_base_center_xy
    return np.array([cx, cy, cfg.cube_base_half, 1.0, 0.0, 0.0, 0.0])


def stacked(lower7: np.ndarray, upper7: np.ndarray, cfg: TaskConfig, lower_half: float | None = None) -> bool:
    """Relative pose "stacked" (Paper §IV-D "relative pose for cube"): the upper cube's centre
    within ``stack_xy_tolerance`` of the lower block's in xy, one half-height of each above it
    (within ``stack_z_tolerance``), and the upper cube upright (z axis within
    ``stack_tilt_tolerance`` of vertical). ``lower_half``: the lower block's half-height
    (default a cube's; the base block's for the first stack)."""
    lo, up = np.asarray(lower7, float), np.asarray(upper7, float)
    lower_half = cfg.cube_half if lower_half is None else lower_half
    rise = up[2] - lo[2] - (lower_half + cfg.cube_half)
    tilt = float(np.arccos(np.clip(_quat_to_mat(up[3:])[2, 2], -1.0, 1.0)))
    return bool(np.linalg.norm(up[:2] - lo[:2]) < cfg.stack_xy_tolerance and abs(rise) < cfg.stack_z_tolerance
                and tilt < cfg.stack_tilt_tolerance)


def cube_tower(poses: np.ndarray, cfg: TaskConfig) -> bool:
    """Cube endpoint: cube 1 stacked on the base block and cube 2 stacked on cube 1."""
    c1, c2 = np.asarray(poses, float)
    return stacked(cube_base_pose(cfg), c1, cfg, cfg.cube_base_half) and stacked(c1, c2, cfg)


def peg_inserted(pose7: np.ndarray, hole_xy, cfg: TaskConfig) -> bool:
    """Peg endpoint: the peg centre inside the square hole at ``hole_xy`` and its bottom below the
    fixture top (relative pose of peg and hole)."""
    p = np.asarray(pose7, float)
    inside = bool(np.all(np.abs(p[:2] - np.asarray(hole_xy, float)) < cfg.fixture_hole_half))
    return inside and peg_bottom_z(p, cfg) < cfg.fixture_height


def _fixture_xy(task: str, fixture_xy) -> np.ndarray:
    if fixture_xy is None:
        raise ValueError(f"sim {task}: field fixture_xy: expected the hole xy of the configuration (the fixture "
                         "moves with the peg; episodes record it in attrs['fixture_xy']), got None")
    xy = np.asarray(fixture_xy, float)
    if xy.shape != (2,):
        raise ValueError(f"sim {task}: field fixture_xy: expected (2,), got shape {xy.shape}")
    return xy


def jug_bottom_z(pose7: np.ndarray, cfg: TaskConfig) -> float:
    """Lowest point height of the jug's cylinder body from its (7,) pose (any tilt)."""
    up = abs(float(_quat_to_mat(np.asarray(pose7, float)[3:])[2, 2]))
    return float(pose7[2] - cfg.jug_half_height * up - cfg.jug_radius * np.sqrt(max(0.0, 1.0 - up * up)))


def jug_in_basket(pose7: np.ndarray, basket_xy, cfg: TaskConfig) -> bool:
    """Handover containment (Paper §IV "Simulation", "basket containment"): the jug centre inside the basket's
    inner footprint at ``basket_xy`` and its lowest point below the basket rim (above the floor plane z = 0)."""
    p = np.asarray(pose7, float)
    inside = bool(np.all(np.abs(p[:2] - np.asarray(basket_xy, float)) < np.asarray(cfg.handover_basket_inner_half)))
    return inside and 0.0 < jug_bottom_z(p, cfg) < cfg.basket_wall_height


def transfer_frames(objects: np.ndarray, contacts: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Per frame (T,) bool: the jug held by hand 1 alone (hand 1 touching it, hand 0 not) and clear of the
    table by ``transfer_clearance``. ``objects`` (T, 1, 7), ``contacts`` (T, 2) hand-touches-jug flags."""
    o, c = np.asarray(objects, float), np.asarray(contacts, bool)
    if c.ndim != 2 or c.shape != (len(o), 2):
        raise ValueError(f"sim handover: field contacts: expected ({len(o)}, 2) per-hand jug contact, got {c.shape}")
    clear = np.array([jug_bottom_z(p, cfg) > cfg.transfer_clearance for p in o[:, 0]])
    return c[:, 1] & ~c[:, 0] & clear


def first_confirmed(flags: np.ndarray, hold: int) -> int:
    """Index of the frame ending the first run of ``hold`` consecutive true flags, or -1."""
    streak = 0
    for t, f in enumerate(np.asarray(flags, bool)):
        streak = streak + 1 if f else 0
        if streak >= hold:
            return t
    return -1


def handover_success(objects: np.ndarray, speeds: np.ndarray, contacts: np.ndarray, basket_xy,
                     cfg: TaskConfig) -> bool:
    """Handover success (Paper §IV "Simulation": "confirmed transfer followed by basket containment"): a
    transfer confirmed over ``transfer_hold_steps`` consecutive frames (``transfer_frames``), then, at or after
    it, the jug inside the basket for ``success_hold_steps`` consecutive quasi-static frames."""
    t0 = first_confirmed(transfer_frames(objects, contacts, cfg), cfg.transfer_hold_steps)
    if t0 < 0:
        return False
    o, v = np.asarray(objects, float)[t0:], np.asarray(speeds, float)[t0:]
    ok = [jug_in_basket(p[0], basket_xy, cfg) and quasi_static(sp, cfg) for p, sp in zip(o, v)]
    return first_confirmed(ok, cfg.success_hold_steps) >= 0


def handover_stages(objects: np.ndarray, contacts: np.ndarray, basket_xy, cfg: TaskConfig) -> dict[str, bool]:
    """Handover stage metrics (Paper §IV "Simulation"; sequential, ours): "jug lifted" (its centre over
    ``jug_lift_height`` above the first frame's), "transferred" (a confirmed transfer), "in basket" (the jug
    inside the basket at or after the confirmed transfer)."""
    o = np.asarray(objects, float)
    t0 = first_confirmed(transfer_frames(o, contacts, cfg), cfg.transfer_hold_steps)
    inside = t0 >= 0 and any(jug_in_basket(p, basket_xy, cfg) for p in o[t0:, 0])
    return {"jug_lifted": bool(np.any(o[:, 0, 2] - o[0, 0, 2] > cfg.jug_lift_height)), "transferred": t0 >= 0,
            "in_basket": bool(inside)}


def endpoint_ok(task: str, poses: np.ndarray, cfg: TaskConfig, fixture_xy=None) -> bool:
    """Task endpoint geometry (Paper §IV-D): ball inside the basket volume; peg inserted
    (bottom below the fixture top, centre inside the hole); both fruits in the basket; the
    cube tower stacked. ``poses``: (7,) or (K, 7) truth poses of the task's objects.
    ``fixture_xy``: peg_grid only (required there), the hole xy its configuration put the fixture at;
    handover: the basket xy (containment only; the transfer is ``handover_success``'s)."""
    check_task(task)
    if task in BIMANUAL_TASKS:
        p = np.asarray(poses, float)
        return jug_in_basket(p[0] if p.ndim == 2 else p, _fixture_xy(task, fixture_xy), cfg)
    if task in GRID_TASKS:
        p = np.asarray(poses, float)
        return peg_inserted(p[0] if p.ndim == 2 else p, _fixture_xy(task, fixture_xy), cfg)
    if task == "fruit":
        return fruit_contained(poses, cfg)
    if task == "cube":
        return cube_tower(poses, cfg)
    p = np.asarray(poses, float)
    p = p[0] if p.ndim == 2 else p
    c = target_xy(task, cfg)
    if task == "ball":
        inner = np.asarray(cfg.basket_inner_half)
        return bool(np.all(np.abs(p[:2] - c) < inner) and 0.0 < p[2] < cfg.basket_wall_height)
    return peg_inserted(p, c, cfg)


def quasi_static(speed: float, cfg: TaskConfig) -> bool:
    """Object speed below the quasi-static threshold (Paper §IV-D); the env passes the largest
    speed among the task's objects, so every object must be still."""
    return bool(speed < cfg.quasi_static_speed)


def success_streak(previous: int, ok: bool, still: bool) -> int:
    """Consecutive-step counter of the success criterion (resets when it fails)."""
    return previous + 1 if (ok and still) else 0


def success_over(task: str, objects: np.ndarray, speeds: np.ndarray, cfg: TaskConfig, fixture_xy=None,
                 contacts=None) -> bool:
    """The simulation success rule over a recorded trajectory (Paper §IV-D): endpoint geometry
    held ``success_hold_steps`` consecutive steps while quasi-static. ``objects`` (T, K, 7),
    ``speeds`` (T,) the largest object speed per step; ``fixture_xy`` as ``endpoint_ok`` (peg_grid;
    handover: the basket xy). Handover also needs ``contacts`` (T, 2), each hand touching the jug
    (``handover_success``: confirmed transfer, then containment)."""
    if task in BIMANUAL_TASKS:
        if contacts is None:
            raise ValueError("sim handover: field contacts: expected (T, 2) per-hand jug contact, got None")
        return handover_success(objects, speeds, contacts, _fixture_xy(task, fixture_xy), cfg)
    return bool(np.any(success_frames(task, objects, speeds, cfg, fixture_xy)))


def success_frames(task: str, objects: np.ndarray, speeds: np.ndarray, cfg: TaskConfig, fixture_xy=None) -> np.ndarray:
    """Per frame (T,) bool: the simulation success rule (Paper §IV-D) decided by that frame, i.e. True from the
    frame whose streak of endpoint geometry (``endpoint_ok``) while quasi-static (``speeds`` (T,), the largest
    object speed) reaches ``success_hold_steps``, the step at which the env's latched ``success()`` turns True.
    ``objects`` (T, K, 7). Not for handover (``handover_success`` needs the per-hand contacts)."""
    if task in BIMANUAL_TASKS:
        raise ValueError("sim handover: field task: expected a one-arm task (handover success is handover_success)")
    o, v = np.asarray(objects, float), np.asarray(speeds, float)
    if v.shape != (len(o),):
        raise ValueError(f"sim {task}: field speeds: expected ({len(o)},) per-step object speed, got {v.shape}")
    out = np.zeros(len(o), bool)
    streak = 0
    for t, (poses, speed) in enumerate(zip(o, v)):
        streak = success_streak(streak, endpoint_ok(task, poses, cfg, fixture_xy), quasi_static(speed, cfg))
        if streak >= cfg.success_hold_steps:
            out[t:] = True
            break
    return out


def fruit_stages(objects: np.ndarray, cfg: TaskConfig) -> dict[str, bool]:
    """Fruit stage metrics of Table V (Paper §IV-D): each fruit lifted (its centre risen
    ``fruit_lift_height`` above its first-frame height, or contained in the basket) at any
    frame, counted independently so either order counts. ``objects`` (T, 2, 7)."""
    o = np.asarray(objects, float)
    out = {}
    for k, name in enumerate(OBJECT_NAMES["fruit"]):
        risen = o[:, k, 2] - o[0, k, 2] > cfg.fruit_lift_height
        inside = np.array([in_basket(p, cfg) for p in o[:, k]])
        out[f"{name}_lifted"] = bool(np.any(risen | inside))
    return out


def cube_stages(objects: np.ndarray, cfg: TaskConfig) -> dict[str, bool]:
    """Cube stage metrics of Table V (Paper §IV-D), sequential: "lift 1 or stack" (cube 1
    raised by over ``cube_lift_height`` or stacked on the base), "stack 1" (cube 1 stacked on
    the base), "lift 2 or stack" (cube 2 raised by over ``cube_lift_height`` or stacked on
    cube 1, at or after a frame where cube 1 is stacked: the second-cube stage requires the
    first stack). ``objects`` (T, 2, 7). A successful rollout passes all three."""
    o = np.asarray(objects, float)
    base = cube_base_pose(cfg)
    stack1 = np.array([stacked(base, p, cfg, cfg.cube_base_half) for p in o[:, 0]])
    lift1 = o[:, 0, 2] - o[0, 0, 2] > cfg.cube_lift_height
    lift2 = (o[:, 1, 2] - o[0, 1, 2] > cfg.cube_lift_height) | np.array([stacked(a, b, cfg) for a, b in o[:, :2]])
    after_stack1 = np.maximum.accumulate(stack1)
    return {"cube1_lift_or_stack": bool(np.any(lift1 | stack1)), "cube1_stack": bool(np.any(stack1)),
            "cube2_lift_or_stack": bool(np.any(lift2 & after_stack1))}


def peg_grid_stages(objects: np.ndarray) -> dict[str, bool]:
    """Peg grid stage metric of Table V (Paper §IV-D "peg displacement"): "peg moved", the
    evaluation's ``object_moved`` (3-D displacement from the first frame over
    ``EvalConfig.moved_threshold``), the same rule as the trial summary's ``moved`` column."""
    from tacit_pipeline.evaluation.metrics import EvalConfig, object_moved  # the threshold's owner

    return {"peg_moved": object_moved(np.asarray(objects, float)[:, 0, :3], EvalConfig())}


STAGE_TASKS = PAIR_TASKS + GRID_TASKS + BIMANUAL_TASKS  # Table V's tasks with stage metrics, and handover

# ball and peg stages (ours: the paper scores its real ball and peg trials from video, by stage; the simulator
# knows every pose, so each stage is a rule over the trial's truth, which the policy never sees)
BALL_STAGES = ("touched", "grasped", "lifted", "over_basket", "released_inside", "placed")
PEG_STAGES = ("touched", "grasped", "lifted", "moved", "above_hole", "inserted")
SUCCESS_STAGES = {"ball": BALL_STAGES[-1], "peg": PEG_STAGES[-1]}  # the stage that is the task's success rule
# every task's stage names, in the order a trial progresses through them
TASK_STAGES: dict[str, tuple[str, ...]] = {
    "ball": BALL_STAGES, "peg": PEG_STAGES, "fruit": ("orange_lifted", "lime_lifted"),
    "cube": ("cube1_lift_or_stack", "cube1_stack", "cube2_lift_or_stack"), "peg_grid": ("peg_moved",),
    "handover": ("jug_lifted", "transferred", "in_basket"),
}
# the stages a failed trial's "last stage reached" is read along (peg's "moved", Table VI's displacement measure,
# is counted beside the chain: a lift always moves the peg, a push moves it without a grasp)
STAGE_CHAINS: dict[str, tuple[str, ...]] = {**TASK_STAGES, "peg": tuple(s for s in PEG_STAGES if s != "moved")}
# the stage(s) that mean the hand has secured an object (any of them): the paper's failure categories split
# post-arrival failures there (peg_grid's only stage is Table V's displacement, its closest to a secured peg)
SECURED_STAGES: dict[str, tuple[str, ...]] = {
    "ball": ("grasped",), "peg": ("grasped",), "fruit": ("orange_lifted", "lime_lifted"),
    "cube": ("cube1_lift_or_stack",), "peg_grid": ("peg_moved",), "handover": ("jug_lifted",),
}


def reached_frames(flags) -> np.ndarray:
    """Per frame (T,) bool "reached by this frame": True from the first true flag on."""
    return np.logical_or.accumulate(np.asarray(flags, bool))


def sequential_stages(now: dict[str, np.ndarray], chain: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Stages reached in order (ours): stage k is reached by frame t when its rule ``now[k]`` holds at some frame
    s <= t at which stage k - 1 is already reached (the first stage needs no predecessor). Per-frame (T,) flags."""
    out, prev = {}, None
    for name in chain:
        f = np.asarray(now[name], bool)
        out[name] = reached_frames(f if prev is None else f & prev)
        prev = out[name]
    return out


def grasp_frames(heights: np.ndarray, contacts: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Per frame (T,) bool "grasped now" (ours): a hand touches a movable object (``contacts`` (T,) or
    (T, arms), simulator contacts) while an object's centre is over ``grasp_rise`` above its first-frame
    height, i.e. off the table and in the hand. ``heights`` (T,) or (T, K): the objects' centre heights."""
    h = np.asarray(heights, float)
    h = h.reshape(len(h), -1)
    c = np.asarray(contacts, bool)
    c = c.reshape(len(c), -1).any(axis=1) if c.ndim > 1 else c
    return c & (np.max(h - h[:1], axis=1) > cfg.grasp_rise)


def _single_inputs(task: str, objects, contacts, tactile, speeds):
    """Validated (T, 1, 7) poses and (T,) contact, tactile and speed arrays of a ball / peg trajectory."""
    o = np.asarray(objects, float)
    o = o[:, None] if o.ndim == 2 else o
    if o.ndim != 3 or o.shape[1:] != (1, 7) or len(o) == 0:
        raise ValueError(f"sim {task}: field objects: expected a non-empty (T, 1, 7) trajectory, got {o.shape}")
    T = len(o)
    out = [o]
    for name, v, what in (("contacts", contacts, "hand-object contact"), ("tactile", tactile, "tactile activation"),
                          ("speeds", speeds, "object speed")):
        if v is None:
            raise ValueError(f"sim {task}: field {name}: expected ({T},) per-step {what}, got None")
        a = np.asarray(v, float if name == "speeds" else bool)
        a = a.reshape(T, -1).any(axis=1) if name == "contacts" and a.ndim == 2 and len(a) == T else a
        if a.shape != (T,):
            raise ValueError(f"sim {task}: field {name}: expected ({T},) per-step {what}, got {a.shape}")
        out.append(a)
    return out


def ball_stage_frames(objects, contacts, tactile, speeds, cfg: TaskConfig) -> dict[str, np.ndarray]:
    """Ball stages (ours; Paper §IV-D scores the real ball from video), per frame (T,) "reached by this frame":
    touched (first tactile activation, ``tactile`` (T,) any valid taxel below the activation depth), grasped
    (``grasp_frames``), lifted (centre over ``stage_lift_height`` above its start), over_basket (lifted with the
    centre within ``over_basket_radius`` of the basket centre in xy), released_inside (the centre inside the
    basket volume, ``in_basket``, with no hand contact), each at or after the one before (``sequential_stages``);
    placed is the success rule itself (``success_frames``: inside the basket, quasi-static, held). ``objects``
    (T, 1, 7) truth poses, ``contacts`` (T,) hand touching the ball, ``speeds`` (T,) ball speed (m/s)."""
    o, contact, touch, speed = _single_inputs("ball", objects, contacts, tactile, speeds)
    p = o[:, 0]
    lifted = p[:, 2] - p[0, 2] > cfg.stage_lift_height
    near = np.linalg.norm(p[:, :2] - np.asarray(cfg.basket_center_xy), axis=1) <= cfg.over_basket_radius
    inside = np.array([in_basket(q, cfg) for q in p])
    now = {"touched": touch, "grasped": grasp_frames(p[:, 2], contact, cfg), "lifted": lifted,
           "over_basket": lifted & near, "released_inside": inside & ~contact}
    out = sequential_stages(now, BALL_STAGES[:-1])
    out["placed"] = success_frames("ball", o, speed, cfg)
    return out


def peg_stage_frames(objects, contacts, tactile, speeds, cfg: TaskConfig) -> dict[str, np.ndarray]:
    """Peg stages (ours; Paper §IV-D scores the real peg from video), per frame (T,) "reached by this frame":
    touched, grasped, lifted as the ball's (``ball_stage_frames``), above_hole (lifted with the centre over the
    hole's opening: within ``fixture_hole_half`` of the hole centre along x and y), each at or after the one
    before; moved is Table VI's "peg moved" (``evaluation.metrics.moved_frames``, ``EvalConfig.moved_threshold``,
    the trial summary's ``moved``), counted on its own; inserted is the success rule itself (``success_frames``)."""
    from tacit_pipeline.evaluation.metrics import EvalConfig, moved_frames  # the moved threshold's owner

    o, contact, touch, speed = _single_inputs("peg", objects, contacts, tactile, speeds)
    p = o[:, 0]
    lifted = p[:, 2] - p[0, 2] > cfg.stage_lift_height
    over = np.all(np.abs(p[:, :2] - target_xy("peg", cfg)) < cfg.fixture_hole_half, axis=1)
    now = {"touched": touch, "grasped": grasp_frames(p[:, 2], contact, cfg), "lifted": lifted,
           "above_hole": lifted & over}
    out = sequential_stages(now, STAGE_CHAINS["peg"][:-1])
    out["moved"] = reached_frames(moved_frames(p[:, :3], EvalConfig()))
    out["inserted"] = success_frames("peg", o, speed, cfg)
    return {k: out[k] for k in PEG_STAGES}


def stage_frames(task: str, objects, cfg: TaskConfig, contacts=None, tactile=None,
                 speeds=None) -> dict[str, np.ndarray]:
    """Ball / peg: per-frame (T,) "reached by this frame" flags of every stage (``ball_stage_frames``,
    ``peg_stage_frames``), from per-step arrays alone (a trial log carries them)."""
    check_task(task)
    if task not in SINGLE_TASKS:
        raise ValueError(f"sim {task}: field task: per-frame stage rules exist for {SINGLE_TASKS}")
    fn = ball_stage_frames if task == "ball" else peg_stage_frames
    return fn(objects, contacts, tactile, speeds, cfg)


def stage_metrics(task: str, objects: np.ndarray, cfg: TaskConfig, contacts=None, basket_xy=None, tactile=None,
                  speeds=None) -> dict[str, bool]:
    """Stage metrics of a task over a trajectory (T, K, 7): a stage counts when reached at some frame. Table V's
    (fruit, cube, peg_grid); handover (``handover_stages``) also needs ``contacts`` (T, 2) and ``basket_xy`` (2,);
    ball and peg (``stage_frames``) need ``contacts`` (T,), ``tactile`` (T,) and ``speeds`` (T,)."""
    check_task(task)
    if task not in TASK_STAGES:
        raise ValueError(f"sim {task}: field task: stage metrics exist for {tuple(TASK_STAGES)}")
    if task in SINGLE_TASKS:
        return {k: bool(v[-1]) for k, v in stage_frames(task, objects, cfg, contacts, tactile, speeds).items()}
    if task in BIMANUAL_TASKS:
        if contacts is None:
            raise ValueError("sim handover: field contacts: expected (T, 2) per-hand jug contact, got None")
        return handover_stages(objects, contacts, _fixture_xy(task, basket_xy), cfg)
    if task in GRID_TASKS:
        return peg_grid_stages(objects)
    return fruit_stages(objects, cfg) if task == "fruit" else cube_stages(objects, cfg)


def _sphere_distance(pose7, p, radius) -> np.ndarray:
    return np.abs(np.linalg.norm(p - pose7[:3], axis=1) - radius)


def _box_distance(pose7, p, half) -> np.ndarray:
    local = (p - pose7[:3]) @ _quat_to_mat(pose7[3:])
    q = np.abs(local) - np.asarray(half)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)


def _jug_distance(pose7, p, cfg: TaskConfig) -> np.ndarray:
    """Unsigned distance to the jug: the nearer of its cylinder body's and its handle box's surfaces (the thin
    bridge between them is left out)."""
    R = _quat_to_mat(pose7[3:])
    local = (p - pose7[:3]) @ R
    radial = np.linalg.norm(local[:, :2], axis=1) - cfg.jug_radius
    axial = np.abs(local[:, 2]) - cfg.jug_half_height
    q = np.stack([radial, axial], axis=1)
    body = np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(np.max(q, axis=1), 0.0))
    hz = cfg.jug_handle_half[2]
    centre = pose7[:3] + R @ np.array([cfg.jug_handle_offset, 0.0, cfg.jug_half_height - hz])
    handle = _box_distance(np.concatenate([centre, pose7[3:]]), p, cfg.jug_handle_half)
    return np.minimum(body, handle)


def surface_distance(task: str, pose7: np.ndarray, points: np.ndarray, cfg: TaskConfig, obj: int = 0) -> np.ndarray:
    """Unsigned distance (N,) from world points (N,3) to the surface of movable object ``obj``
    (sphere for the ball and the fruits, box for the peg (peg, peg_grid) and the cubes), from its (7,) truth pose."""
    check_task(task)
    p = np.atleast_2d(np.asarray(points, float))
    pose7 = np.asarray(pose7, float)
    if task == "ball":
        return _sphere_distance(pose7, p, cfg.ball_radius)
    if task == "fruit":
        return _sphere_distance(pose7, p, (cfg.orange_radius, cfg.lime_radius)[obj])
    if task == "cube":
        return _box_distance(pose7, p, (cfg.cube_half,) * 3)
    if task == "handover":
        return _jug_distance(pose7, p, cfg)
    return _box_distance(pose7, p, cfg.peg_half)


def nearest_surface_distance(task: str, poses: np.ndarray, points: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Distance (N,) from world points to the nearest movable object's surface; ``poses`` (K, 7)."""
    poses = np.atleast_2d(np.asarray(poses, float))
    return np.min([surface_distance(task, pose, points, cfg, k) for k, pose in enumerate(poses)], axis=0)
