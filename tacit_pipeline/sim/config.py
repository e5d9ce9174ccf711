"""Every knob of the built-in simulator in one place (SPEC §1-2, Paper §IV-B, §IV-D).

``SimConfig`` nests the robot, camera, tactile, task and expert parameters. Values the
paper fixes are the paper's (20 Hz control as on the robot, 30 s horizon, success held
for 10 consecutive steps while quasi-static); the rest are our defaults.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.robot import RobotConfig
from tacit_pipeline.sim.tactile import TactileConfig

# front camera framing the workspace (objects, basket / fixture) at about 0.75 m, as a table-mounted D455
CAMERA_EYE = (0.98, 0.05, 0.52)
CAMERA_TARGET = (0.47, -0.12, 0.04)


@dataclass
class TaskConfig:
    """Scene geometry and the success criterion of the ball and peg tasks (Paper §IV-A, §IV-D)."""

    table_half: tuple[float, float, float] = (0.5, 0.6, 0.02)  # table top at z = 0
    table_center_xy: tuple[float, float] = (0.55, 0.0)
    # workspace box of the camera clouds (world, m), written to every episode's attributes: the table
    # workspace, cropped above the table top (z = 0) by more than its depth noise, as DP3 crops the table
    workspace_min: tuple[float, float, float] = (0.15, -0.45, 0.012)
    workspace_max: tuple[float, float, float] = (1.0, 0.45, 0.7)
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
    robot: RobotConfig = field(default_factory=RobotConfig)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(eye=CAMERA_EYE, target=CAMERA_TARGET))
    tactile: TactileConfig = field(default_factory=TactileConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    @property
    def fps(self) -> float:
        return 1.0 / (self.timestep * self.substeps)
