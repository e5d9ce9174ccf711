"""Simulated ball-placement and peg-insertion scenes, placements and success (Paper §IV-A, §IV-D).

Ball: grasp a ball (35 mm radius) from the table and release it into a basket.
Peg: grasp a square peg and insert it into a fixture with a square hole.
Each task has five placement regions of the movable object (four corners and the centre of
a 12 x 16 cm area, as the paper's peg support), seeded jitter inside a region, and
held-out placements inside the five centres' convex hull (50 mm from the nearest one).

Success (Paper §IV-D, simulation): the endpoint geometry holds for ``success_hold_steps``
consecutive control steps while the object is quasi-static (speed below a threshold):
ball centre inside the basket volume; peg bottom below the fixture top with its centre
inside the hole.

Geom groups: 0 static scene, 1 robot, 2 movable objects, 3 invisible helpers.
"""
from __future__ import annotations

import mujoco
import numpy as np

from tacit_pipeline.sim.config import SimConfig, TaskConfig
from tacit_pipeline.sim.robot import actuators_xml, arm_xml

TASKS = ("ball", "peg")
_CENTRE = np.array([0.52, 0.04])
_HALF = np.array([0.06, 0.08])  # 12 x 16 cm support
_CORNERS = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], float)
PLACEMENTS: dict[str, np.ndarray] = {
    t: np.vstack([_CENTRE[None] + _CORNERS[:2] * _HALF, _CENTRE[None], _CENTRE[None] + _CORNERS[2:] * _HALF])
    for t in TASKS
}  # (5, 2) xy region centres
HELDOUT: dict[str, np.ndarray] = {t: _CENTRE[None] + 0.5 * _CORNERS * _HALF for t in TASKS}  # (4, 2)
OBJECT_NAMES = {"ball": ["ball"], "peg": ["peg"]}
STATIC = 'group="0" contype="1" conaffinity="3"'
MOVABLE = 'group="2" contype="1" conaffinity="3"'


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


def check_task(task: str) -> None:
    if task not in TASKS:
        raise ValueError(f"sim: field task: expected one of {TASKS}, got {task!r}")


def placement_xy(task: str, placement: int | np.ndarray) -> np.ndarray:
    """Region centre (2,) of placement index 0..4, or an explicit xy (e.g. a HELDOUT row)."""
    check_task(task)
    if np.ndim(placement) == 0:
        p = int(placement)
        if not 0 <= p < len(PLACEMENTS[task]):
            raise ValueError(f"sim {task}: field placement: expected 0..{len(PLACEMENTS[task]) - 1}, got {p}")
        return PLACEMENTS[task][p].copy()
    xy = np.asarray(placement, float)
    if xy.shape != (2,):
        raise ValueError(f"sim {task}: field placement: expected an index or an (2,) xy, got shape {xy.shape}")
    return xy.copy()


def jittered_xy(task: str, placement, rng: np.random.Generator, cfg: TaskConfig) -> np.ndarray:
    """Object xy: the region centre plus uniform jitter of half-width ``cfg.jitter``."""
    return placement_xy(task, placement) + rng.uniform(-cfg.jitter, cfg.jitter, size=2)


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


def fixture_xml(cfg: TaskConfig) -> str:
    cx, cy = cfg.fixture_center_xy
    a, w, h = cfg.fixture_hole_half, cfg.fixture_wall, cfg.fixture_height
    col = "0.2 0.45 0.75 1"
    return "".join([
        _box("fixture_xn", (cx - a - w / 2, cy, h / 2), (w / 2, a + w, h / 2), col),
        _box("fixture_xp", (cx + a + w / 2, cy, h / 2), (w / 2, a + w, h / 2), col),
        _box("fixture_yn", (cx, cy - a - w / 2, h / 2), (a, w / 2, h / 2), col),
        _box("fixture_yp", (cx, cy + a + w / 2, h / 2), (a, w / 2, h / 2), col),
    ])


def object_xml(task: str, cfg: TaskConfig) -> str:
    """The movable object at the origin of its free joint (the env places it at reset)."""
    if task == "ball":
        r = cfg.ball_radius
        return (f'<body name="ball" pos="0.5 0 {r:.6g}"><freejoint name="ball_free"/>'
                f'<geom name="ball_geom" type="sphere" size="{r:.6g}" mass="{cfg.ball_mass:.6g}" condim="6" '
                f'friction="{_f(cfg.ball_friction)}" rgba="0.95 0.45 0.1 1" {MOVABLE}/></body>')
    hx, hy, hz = cfg.peg_half
    return (f'<body name="peg" pos="0.5 0 {hz:.6g}"><freejoint name="peg_free"/>'
            f'<geom name="peg_geom" type="box" size="{hx:.6g} {hy:.6g} {hz:.6g}" mass="{cfg.peg_mass:.6g}" condim="4" '
            f'friction="{_f(cfg.peg_friction)}" rgba="0.85 0.8 0.2 1" {MOVABLE}/></body>')


def scene_xml(task: str, config: SimConfig) -> str:
    """Full MJCF of one task: floor, table, receptacle, movable object, robot and actuators."""
    check_task(task)
    tc = config.task
    tx, ty = tc.table_center_xy
    table = _box("table", (tx, ty, -tc.table_half[2]), tc.table_half, "0.75 0.72 0.68 1")
    receptacle = basket_xml(tc) if task == "ball" else fixture_xml(tc)
    floor = (f'<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 {tc.floor_z:.6g}" '
             f'rgba="0.35 0.35 0.38 1" {STATIC}/>')
    return (
        f'<mujoco model="tacit_{task}"><compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{config.timestep:.6g}" integrator="{config.integrator}" cone="{config.cone}" '
        f'impratio="{config.impratio:.6g}"/>'
        f'<worldbody>{floor}{table}{receptacle}{object_xml(task, tc)}{arm_xml(config.robot)}</worldbody>'
        f'{actuators_xml(config.robot)}</mujoco>'
    )


def build_model(task: str, config: SimConfig) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(scene_xml(task, config))


def target_xy(task: str, cfg: TaskConfig) -> np.ndarray:
    """Centre (2,) of the receptacle: basket (ball) or fixture hole (peg)."""
    check_task(task)
    return np.asarray(cfg.basket_center_xy if task == "ball" else cfg.fixture_center_xy, float)


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, float))
    return m.reshape(3, 3)


def peg_bottom_z(pose7: np.ndarray, cfg: TaskConfig) -> float:
    """Lowest corner height of the peg box from its (7,) position + quaternion."""
    R = _quat_to_mat(pose7[3:])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(cfg.peg_half)
    return float(np.min(pose7[2] + corners @ R[2]))


def endpoint_ok(task: str, pose7: np.ndarray, cfg: TaskConfig) -> bool:
    """Task endpoint geometry (Paper §IV-D): ball inside the basket volume; peg inserted
    (bottom below the fixture top, centre inside the hole)."""
    check_task(task)
    p = np.asarray(pose7, float)
    c = target_xy(task, cfg)
    if task == "ball":
        inner = np.asarray(cfg.basket_inner_half)
        return bool(np.all(np.abs(p[:2] - c) < inner) and 0.0 < p[2] < cfg.basket_wall_height)
    inside = bool(np.all(np.abs(p[:2] - c) < cfg.fixture_hole_half))
    return inside and peg_bottom_z(p, cfg) < cfg.fixture_height


def quasi_static(speed: float, cfg: TaskConfig) -> bool:
    """Object speed below the quasi-static threshold (Paper §IV-D)."""
    return bool(speed < cfg.quasi_static_speed)


def success_streak(previous: int, ok: bool, still: bool) -> int:
    """Consecutive-step counter of the success criterion (resets when it fails)."""
    return previous + 1 if (ok and still) else 0


def surface_distance(task: str, pose7: np.ndarray, points: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Unsigned distance (N,) from world points (N,3) to the movable object's surface
    (sphere for the ball, box for the peg), from the object's (7,) truth pose."""
    check_task(task)
    p = np.atleast_2d(np.asarray(points, float))
    pose7 = np.asarray(pose7, float)
    if task == "ball":
        return np.abs(np.linalg.norm(p - pose7[:3], axis=1) - cfg.ball_radius)
    local = (p - pose7[:3]) @ _quat_to_mat(pose7[3:])
    q = np.abs(local) - np.asarray(cfg.peg_half)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)
