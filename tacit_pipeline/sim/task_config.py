"""Scene geometry and the success and stage thresholds of every task (Paper §IV-A, §IV-B, §IV-D).

Pure data (no MuJoCo), so the pure rules (``sim.rules``, ``sim.stages``) and the evaluation read it
without the simulator; ``SimConfig.task`` nests it.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TaskConfig:
    """Scene geometry and the success criterion of every task (Paper §IV-A, §IV-B, §IV-D).

    Fruit and cube (Paper §IV-B): each movable object has its own placement support, the
    long side along world y (the axis the fingers close along), the two supports side by side
    along x, far enough apart that the open hand grasping one object clears the other.
    """

    table_half: tuple[float, float, float] = (0.5, 0.6, 0.02)  # table top at z = 0
    table_center_xy: tuple[float, float] = (0.55, 0.0)
    # workspace box of the camera clouds (world, m), written to every episode's attributes: the table
    # workspace, cropped above the table top (z = 0) by more than its depth noise, as DP3 crops the table
    workspace_min: tuple[float, float, float] = (0.15, -0.45, 0.012)
    workspace_max: tuple[float, float, float] = (1.0, 0.45, 0.7)
    # the 12 x 16 cm placement support of ball and peg (its corners and centre are their five regions) and of the
    # peg grid (Paper §IV-A, §IV-B): centre and half-size (m)
    support_center: tuple[float, float] = (0.52, 0.04)
    support_half: tuple[float, float] = (0.06, 0.08)
    floor_z: float = -0.75  # room floor under the table (a ball knocked off the table lands there)
    jitter: float = 0.006  # half-width (m) of the uniform placement jitter inside a region
    ball_radius: float = 0.035
    ball_mass: float = 0.08
    ball_friction: tuple[float, float, float] = (1.2, 0.01, 0.0005)
    basket_center_xy: tuple[float, float] = (0.40, -0.30)
    basket_inner_half: tuple[float, float] = (0.09, 0.09)
    basket_wall_height: float = 0.07
    basket_wall_thickness: float = 0.01
    peg_half: tuple[float, float, float] = (0.02, 0.02, 0.08)  # square peg 40 x 40 x 160 mm
    peg_mass: float = 0.05
    peg_friction: tuple[float, float, float] = (1.2, 0.01, 0.0005)
    fixture_center_xy: tuple[float, float] = (0.42, -0.25)
    fixture_hole_half: float = 0.026  # square hole half-width (6 mm clearance per side)
    fixture_wall: float = 0.025
    fixture_height: float = 0.05
    # peg grid (Paper §IV-B "a paired 3 x 3 peg/hole grid over 12 x 16 cm"): the peg on a grid of this shape over
    # the support above (x, y counts), the hole translated with it: at the grid's centre configuration the hole is
    # at ``fixture_center_xy``, the peg at ``support_center``
    peg_grid_shape: tuple[int, int] = (3, 3)
    # fruit placement (Paper §IV-B): an orange and a lime, each on a 10 x 4 cm support, into the basket above
    orange_radius: float = 0.035
    lime_radius: float = 0.03
    fruit_mass: float = 0.08
    fruit_friction: tuple[float, float, float] = (1.2, 0.01, 0.0005)
    fruit_support_centers: tuple[tuple[float, float], ...] = ((0.45, 0.06), (0.61, 0.06))  # orange, lime
    fruit_support_half: tuple[float, float] = (0.02, 0.05)  # 4 cm along x, 10 cm along y (the paper's 10 x 4 cm)
    fruit_lift_height: float = 0.05  # stage "fruit lifted": centre this far above its start (ours; paper: unstated)
    # cube stacking (Paper §IV-B): two cubes, each on an 8 x 6 cm support, stacked in turn on a fixed base block
    cube_half: float = 0.025  # 50 mm cubes
    cube_mass: float = 0.06
    cube_friction: tuple[float, float, float] = (1.2, 0.01, 0.0005)
    cube_support_centers: tuple[tuple[float, float], ...] = ((0.45, 0.07), (0.62, 0.07))  # cube 1, cube 2
    cube_support_half: tuple[float, float] = (0.03, 0.04)  # 6 cm along x, 8 cm along y (the paper's 8 x 6 cm)
    cube_base_center_xy: tuple[float, float] = (0.42, -0.25)  # the fixed base the tower stands on
    cube_base_half: float = 0.025  # a fixed block of a cube's size
    stack_xy_tolerance: float = 0.015  # relative pose "stacked": centres this close in xy ...
    stack_z_tolerance: float = 0.008  # ... and the upper centre one cube edge above the lower one, within this
    stack_tilt_tolerance: float = 0.2  # ... with the upper cube's z axis within this angle (rad) of vertical
    cube_lift_height: float = 0.08  # stage "lift": cube raised by over 8 cm (Paper §IV-D)
    # bimanual handover (Paper §IV "Simulation": "two arms with two hands; five jug and two basket positions"):
    # arm 0 at the world origin facing +x, arm 1 across the table at this base xy facing -x (yaw pi), so the
    # table's long axis x runs between the two bases and each base is 0.55 m from the table centre
    handover_arm1_base_xy: tuple[float, float] = (1.1, 0.0)
    handover_arm1_base_yaw: float = 3.141592653589793
    # the jug (ours; the paper names no shape): an upright cylinder body (radius, half-height) with a block handle
    # on its +x side (toward arm 1), flush with the body's top: half-size (along x, y, z), centre offset from the
    # body axis along x; a thin bridge joins it to the body, leaving a gap the fingers of the body grasp clear
    jug_radius: float = 0.03
    jug_half_height: float = 0.06
    jug_handle_half: tuple[float, float, float] = (0.03, 0.02, 0.045)
    jug_handle_offset: float = 0.072
    jug_mass: float = 0.08
    jug_friction: tuple[float, float, float] = (1.2, 0.01, 0.0005)
    # five jug positions on arm 0's side (corners and centre of 2 * half about the centre) ...
    jug_support_center: tuple[float, float] = (0.40, 0.10)
    jug_support_half: tuple[float, float] = (0.04, 0.06)
    # ... and two basket positions on arm 1's side: 5 x 2 = 10 configurations (placement i: jug i // 2, basket i % 2)
    handover_basket_centers: tuple[tuple[float, float], ...] = ((0.74, -0.14), (0.74, 0.12))
    handover_basket_inner_half: tuple[float, float] = (0.09, 0.09)
    # "confirmed transfer" (Paper §IV "Simulation", ours in detail): hand 1 touches the jug, hand 0 does not, and
    # the jug's lowest point is over this height above the table, for ``transfer_hold_steps`` consecutive steps
    transfer_clearance: float = 0.03
    transfer_hold_steps: int = 10
    jug_lift_height: float = 0.05  # stage "jug lifted": the jug centre this far above its first-frame height
    # stages of ball and peg (ours: the paper scores its real trials from video and gives these tasks no fixed stage
    # metrics; ``stages.ball_stage_frames`` / ``peg_stage_frames``): "grasped" = the hand touches the object and its
    # centre is over ``grasp_rise`` above its first-frame height (off the table); "lifted" = its centre over
    # ``stage_lift_height`` above that height; ball "over the basket" = lifted with its centre within
    # ``over_basket_radius`` (xy) of the basket centre (the basket's inner half-width is 90 mm)
    grasp_rise: float = 0.01
    stage_lift_height: float = 0.03
    over_basket_radius: float = 0.10
    # "moved" (ours; Table VI "peg moved", Table V's peg-grid "peg displacement"): the object's 3-D displacement
    # from its first-frame position over this; the evaluation's ``EvalConfig.moved_threshold`` reads it
    moved_threshold: float = 0.020
    quasi_static_speed: float = 0.03  # object speed (m/s) below which a step counts as quasi-static
    success_hold_steps: int = 10  # consecutive control steps the criterion must hold
