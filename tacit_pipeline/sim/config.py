"""Every knob of the built-in simulator in one place (SPEC §1-2, Paper §IV-B, §IV-D).

``SimConfig`` nests the robot, camera, tactile, task and expert parameters. Values the
paper fixes are the paper's (20 Hz control as on the robot, 30 s horizon, success held
for 10 consecutive steps while quasi-static); the rest are our defaults.

Bimanual handover (Paper §IV "Simulation", issue 9): its own camera (``handover_camera``, the
eye and target above) and the same 30 Hz as the paper's other simulation tasks.

Control rate per task (issue 9 item 2): ball and peg run at the robot's 20 Hz
(``timestep`` x ``substeps``); the paper's simulation tasks fruit, cube and peg_grid run at
the paper's 30 Hz (§IV-C "IsaacLab runs at 30 Hz"), owned by ``SimConfig.task_rates``.
``SimConfig.for_task`` gives the config a task's environment runs with, so every episode
records the fps it was simulated at.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.robot import RobotConfig
from tacit_pipeline.sim.tactile import TactileConfig

# front camera framing the workspace (objects, basket / fixture) at about 0.75 m, as a table-mounted D455
CAMERA_EYE = (0.98, 0.05, 0.52)
CAMERA_TARGET = (0.47, -0.12, 0.04)
# handover (Paper §IV "Simulation": "its own two-arm camera configuration"): the front camera above would sit in
# arm 1's base, so the two-arm scene is seen from the table's -y side, framing both hands, the jug and the baskets
HANDOVER_CAMERA_EYE = (0.55, -0.85, 0.62)
HANDOVER_CAMERA_TARGET = (0.55, 0.0, 0.08)


@dataclass(frozen=True)
class TaskRate:
    """Control rate of one task: ``control_hz`` control steps per second, each ``substeps``
    physics steps long (physics timestep 1 / (control_hz * substeps))."""

    control_hz: float
    substeps: int

    @property
    def timestep(self) -> float:
        return 1.0 / (self.control_hz * self.substeps)


# fruit, cube and peg_grid: the paper's 30 Hz simulation rate (§IV-C); 17 substeps keep the physics step at
# 1/510 s ~ 1.96 ms, next to the 2 ms of ball and peg, so contacts behave alike on every task
PAPER_SIM_RATE = TaskRate(control_hz=30.0, substeps=17)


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
    # metrics; ``tasks.ball_stage_frames`` / ``peg_stage_frames``): "grasped" = the hand touches the object and its
    # centre is over ``grasp_rise`` above its first-frame height (off the table); "lifted" = its centre over
    # ``stage_lift_height`` above that height; ball "over the basket" = lifted with its centre within
    # ``over_basket_radius`` (xy) of the basket centre (the basket's inner half-width is 90 mm)
    grasp_rise: float = 0.01
    stage_lift_height: float = 0.03
    over_basket_radius: float = 0.10
    quasi_static_speed: float = 0.03  # object speed (m/s) below which a step counts as quasi-static
    success_hold_steps: int = 10  # consecutive control steps the criterion must hold


@dataclass
class ExpertConfig:
    """Scripted-expert timings (s), heights (m) and the seeded variation between demonstrations."""

    approach_time: float = 3.5
    pregrasp_time: float = 2.0
    close_time: float = 1.5  # peg: hand ramp open -> closed
    ball_close_time: float = 1.2  # ball: slow ramp preshape -> closed (contact builds gradually)
    settle_time: float = 0.6  # hand and palm still after closing (the first contact frames see a resting object)
    lift_time: float = 2.0
    transport_time: float = 3.5
    lower_time: float = 1.5  # peg: lowering into the hole
    release_time: float = 1.0
    retreat_time: float = 1.5
    hold_time: float = 2.5  # final wait for the quasi-static success check
    speed_jitter: float = 0.12  # each phase duration is scaled by U(1 - j, 1 + j)
    via_jitter: float = 0.04  # lateral offset (m) of the approach / transport via points
    pose_jitter: float = 0.004  # grasp-point jitter (m)
    yaw_jitter: float = 0.12  # palm yaw variation (rad) at the grasp
    approach_arc: float = 0.05  # approach via point rises up to this much above the straight path (m)
    transport_arc: float = 0.04  # same for the transport
    arc_min_fraction: float = 0.5  # the arc height is drawn from U(fraction, 1) * arc
    retreat_height: float = 0.09  # palm rise after releasing (m)
    pregrasp_height: float = 0.10  # palm above the grasp pose before the final descent
    lift_height: float = 0.22  # palm lift above the grasp pose
    ball_grasp_height: float = 0.09  # palm above the ball centre at the grasp (fingertips clear the table)
    ball_grasp_offset: float = 0.006  # palm shift toward the thumb side (m) at the ball grasp
    peg_grasp_height: float = 0.012  # palm above the peg top at the grasp
    basket_release_height: float = 0.22  # palm above the table when releasing the ball
    peg_insert_depth: float = 0.035  # peg bottom below the fixture top when the hand opens
    peg_over_height: float = 0.04  # peg bottom above the fixture top before lowering
    ball_preshape: tuple[float, float, float, float] = (0.0, -0.30, 0.20, 0.18)  # reached during the descent
    # target (abd, mcp, pip, dip): just past contact
    ball_close: tuple[float, float, float, float] = (0.0, -0.12, 0.38, 0.33)
    ball_middle_close: tuple[float, float, float, float] = (0.0, -0.22, 0.30, 0.26)  # middle finger: a light touch
    peg_close: tuple[float, float, float, float] = (0.0, 0.75, 0.6, 0.5)
    # lighter middle; None: as the others
    peg_middle_close: tuple[float, float, float, float] | None = (0.0, 0.5, 0.45, 0.4)
    thumb_scale: float = 1.0  # thumb flexion target relative to the fingers
    release_spread: float = 0.25  # abduction (rad) spreading index and ring apart when releasing
    release_mcp: float = -0.55  # MCP target when releasing (opens wider than the approach pose)
    # pair tasks (fruit, cube; Paper §IV-B): two pick-and-place cycles in one 30 s demonstration. The moving
    # phases (approach ... retreat) run at this fraction of the nominal durations above; close, settle and hold
    # keep theirs (the settled grasp the onset centroids come from)
    pair_time_scale: float = 0.65
    fruit_release_offsets: tuple[tuple[float, float], ...] = ((-0.045, 0.0), (0.045, 0.0))  # basket spots (m)
    fruit_grasp_heights: tuple[float, float] = (0.09, 0.09)  # palm above the orange / lime centre at the grasp
    fruit_grasp_offsets: tuple[float, float] = (0.006, 0.006)  # palm shift toward the thumb (m), orange / lime
    # the smaller lime: pre-curled and closed further than the ball, so the slow close ramp again ends just past
    # contact (settled onset frames)
    lime_preshape: tuple[float, float, float, float] = (0.0, -0.2, 0.27, 0.25)
    lime_close: tuple[float, float, float, float] = (0.0, -0.02, 0.45, 0.4)
    lime_middle_close: tuple[float, float, float, float] = (0.0, -0.12, 0.38, 0.33)
    # palm above the cube centre at the grasp: the pads close on the upper half, so the fingertips stay clear of
    # the block below when they open over the tower
    cube_grasp_height: float = 0.10
    cube_grasp_offset: float = 0.006  # palm shift toward the thumb (m) at the cube grasp
    cube_close: tuple[float, float, float, float] = (0.0, 0.05, 0.5, 0.45)
    cube_middle_close: tuple[float, float, float, float] = (0.0, -0.05, 0.42, 0.38)
    cube_over_height: float = 0.03  # cube bottom above the tower top before lowering
    # cube bottom relative to the tower top when the hand opens: pressed 2 mm down, so the support's friction holds
    # the cube while the fingers part (released above it, the faster thumb lets go first and the fingers shove it)
    cube_place_height: float = -0.002
    # bimanual handover (Paper §IV "Simulation"; ours): arm 0 closes on the jug's body as on a cube, arm 1 on the
    # handle block as on the peg; the moving phases run at ``handover_time_scale`` of the nominal durations above
    handover_time_scale: float = 0.7
    jug_grasp_height: float = 0.075  # arm 0's palm above the jug top at the grasp
    handle_grasp_height: float = 0.012  # arm 1's palm above the handle top at the grasp
    handover_point: tuple[float, float, float] = (0.52, 0.0, 0.22)  # the jug centre at the handover (world, m)
    jug_place_height: float = 0.005  # jug bottom above the basket floor when arm 1 opens its hand
    handover_retreat: tuple[float, float, float] = (-0.12, 0.0, 0.10)  # arm 0's palm move after letting go
    ik_iterations: int = 3
    ik_damping: float = 1e-3
    ik_posture_cost: float = 1e-2
    ik_position_cost: float = 1.0
    ik_orientation_cost: float = 0.5
    ik_solver: str = "daqp"
    ik_lm_damping: float = 1.0  # Levenberg-Marquardt damping of the palm frame task


@dataclass
class SimConfig:
    """The simulator: physics rates, sensors, tasks and the scripted expert."""

    timestep: float = 0.002  # physics step (s)
    substeps: int = 25  # physics steps per control step: 0.002 * 25 = 0.05 s -> 20 Hz
    max_time: float = PROTOCOL.horizon_s  # episode horizon (s), Paper §IV-D
    settle_time: float = 0.3  # physics time after reset before the first frame (objects come to rest)
    # Start-pose variation (issue 8): each arm joint of the home pose is offset by U(-j, j) rad at reset,
    # seeded by the reset seed, for demonstrations and evaluation alike. A teleoperated demonstration
    # never starts from one exact pose; 0 keeps the identical home pose of every reset.
    start_arm_jitter: float = 0.0
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    impratio: float = 10.0
    noise: bool = True  # camera depth noise and tactile dropout
    # per-task control rate; a task listed here runs at its own rate (replacing timestep / substeps above)
    task_rates: dict[str, TaskRate] = field(default_factory=lambda: {"fruit": PAPER_SIM_RATE, "cube": PAPER_SIM_RATE,
                                                                     "peg_grid": PAPER_SIM_RATE,
                                                                     "handover": PAPER_SIM_RATE})
    robot: RobotConfig = field(default_factory=RobotConfig)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(eye=CAMERA_EYE, target=CAMERA_TARGET))
    tactile: TactileConfig = field(default_factory=TactileConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    @property
    def fps(self) -> float:
        # rounded so a rate such as 30 Hz reads 30.0, not 1/(dt * substeps)'s last-bit residue
        return round(1.0 / (self.timestep * self.substeps), 9)

    # handover's two-arm camera (Paper §IV "Simulation"), replacing ``camera`` for that task
    handover_camera: CameraConfig = field(default_factory=lambda: CameraConfig(eye=HANDOVER_CAMERA_EYE,
                                                                               target=HANDOVER_CAMERA_TARGET))

    def for_task(self, task: str) -> SimConfig:
        """The config ``task`` runs with: its ``task_rates`` entry's timestep and substeps, if
        it has one; otherwise this config itself (ball and peg: 20 Hz). Handover also takes its
        two-arm camera ``handover_camera``."""
        rate = self.task_rates.get(task)
        out = self if rate is None else dataclasses.replace(self, timestep=rate.timestep, substeps=rate.substeps)
        if task == "handover" and out.camera is not out.handover_camera:
            out = dataclasses.replace(out, camera=out.handover_camera)
        return out
