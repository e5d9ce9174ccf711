"""The MJCF scene of every scene family (Paper §IV-A, §IV-B; Paper §IV "Simulation").

Ball: a ball (35 mm radius) on the table and a basket. Peg: a square peg and a fixture with a square hole.
Fruit: an orange and a lime and the basket. Cube: two cubes and a fixed base block the tower stands on (the
stage metrics of Table V are sequential: the second-cube stage requires the first stack, so both cubes are
moved and the tower has a fixed foundation). Peg grid: the peg of task peg, its fixture a mocap body the env
moves to the configuration's hole at reset. Handover: two arms facing each other across the table (arm 0 at
the origin facing +x, arm 1 at ``TaskConfig.handover_arm1_base_xy`` facing -x; names prefixed ``a0_`` /
``a1_``, ``robot.ARM_PREFIXES``), a jug (an upright cylinder body with a box handle on its +x side, toward
arm 1) and a basket on a mocap body the env moves at reset.

Geom groups: 0 static scene, 1 robot, 2 movable objects, 3 invisible helpers.
"""
from __future__ import annotations

import mujoco
import numpy as np

from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.families import scene
from tacit_pipeline.sim.robot import ARM_PREFIXES, actuators_xml, arm_xml
from tacit_pipeline.sim.task_config import TaskConfig

STATIC = 'group="0" contype="1" conaffinity="3"'
MOVABLE = 'group="2" contype="1" conaffinity="3"'


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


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
    s = scene(task)
    if s == "ball":
        r = cfg.ball_radius
        return (f'<body name="ball" pos="0.5 0 {r:.6g}"><freejoint name="ball_free"/>'
                f'<geom name="ball_geom" type="sphere" size="{r:.6g}" mass="{cfg.ball_mass:.6g}" condim="6" '
                f'friction="{_f(cfg.ball_friction)}" rgba="0.95 0.45 0.1 1" {MOVABLE}/></body>')
    if s == "fruit":
        return (_sphere_body("orange", cfg.orange_radius, cfg.fruit_mass, cfg.fruit_friction, "0.95 0.5 0.05 1")
                + _sphere_body("lime", cfg.lime_radius, cfg.fruit_mass, cfg.fruit_friction, "0.45 0.8 0.15 1"))
    if s == "cube":
        return (_cube_body("cube1", cfg.cube_half, cfg.cube_mass, cfg.cube_friction, "0.85 0.2 0.2 1")
                + _cube_body("cube2", cfg.cube_half, cfg.cube_mass, cfg.cube_friction, "0.2 0.35 0.85 1"))
    if s == "handover":
        return jug_xml(cfg)
    hx, hy, hz = cfg.peg_half
    return (f'<body name="peg" pos="0.5 0 {hz:.6g}"><freejoint name="peg_free"/>'
            f'<geom name="peg_geom" type="box" size="{hx:.6g} {hy:.6g} {hz:.6g}" mass="{cfg.peg_mass:.6g}" condim="4" '
            f'friction="{_f(cfg.peg_friction)}" rgba="0.85 0.8 0.2 1" {MOVABLE}/></body>')


def receptacle_xml(task: str, cfg: TaskConfig) -> str:
    """The static goal of the task: basket (ball, fruit), fixture (peg), base block (cube); peg_grid: the
    fixture on a mocap body."""
    return {"ball": basket_xml, "fruit": basket_xml, "peg": fixture_xml, "cube": cube_base_xml,
            "peg_grid": moving_fixture_xml, "handover": handover_basket_xml}[scene(task)](cfg)


def scene_xml(task: str, config: SimConfig) -> str:
    """Full MJCF of one task: floor, table, receptacle, movable objects, robot and actuators."""
    s = scene(task)
    tc = config.task
    tx, ty = tc.table_center_xy
    table = _box("table", (tx, ty, -tc.table_half[2]), tc.table_half, "0.75 0.72 0.68 1")
    receptacle = receptacle_xml(task, tc)
    floor = (f'<geom name="floor" type="plane" size="3 3 0.1" pos="0 0 {tc.floor_z:.6g}" '
             f'rgba="0.35 0.35 0.38 1" {STATIC}/>')
    if s == "handover":  # arm 0 at the origin facing +x, arm 1 across the table facing -x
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
