"""Every knob of the built-in simulator in one place (docs/simulation.md, docs/data-format.md; paper §IV-B, §IV-D).

``SimConfig`` nests the robot, camera, tactile, task and expert parameters. Values the
paper fixes are the paper's (20 Hz control as on the robot, 30 s horizon, success held
for 10 consecutive steps while quasi-static); the rest are our defaults.

Control rate and camera per task: the task registry (``common.tasks``) gives each task its
rate and camera. ``timestep`` x ``substeps`` are the physics of the robot-rate tasks (ball,
peg: ``ROBOT_RATE``, 20 Hz); a task of another rate (the paper's simulation tasks fruit, cube,
peg_grid and handover: ``PAPER_SIM_RATE``, 30 Hz, §IV-C "IsaacLab runs at 30 Hz") runs at its
own, and a task with the two-arm camera (handover, Paper §IV "Simulation") sees the scene
through ``handover_camera``. ``SimConfig.for_task`` gives the config a task's environment runs
with, so every episode records the fps it was simulated at.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import ROBOT_RATE, task_spec
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.robot import RobotConfig
from tacit_pipeline.sim.tactile import TactileConfig
from tacit_pipeline.sim.task_config import TaskConfig

# front camera framing the workspace (objects, basket / fixture) at about 0.75 m, as a table-mounted D455
CAMERA_EYE = (0.98, 0.05, 0.52)
CAMERA_TARGET = (0.47, -0.12, 0.04)
# handover (Paper §IV "Simulation": "its own two-arm camera configuration"): the front camera above would sit in
# arm 1's base, so the two-arm scene is seen from the table's -y side, framing both hands, the jug and the baskets
HANDOVER_CAMERA_EYE = (0.55, -0.85, 0.62)
HANDOVER_CAMERA_TARGET = (0.55, 0.0, 0.08)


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

    # physics step (s) and physics steps per control step of the robot-rate tasks: 0.002 s x 25 = 20 Hz
    timestep: float = ROBOT_RATE.timestep
    substeps: int = ROBOT_RATE.substeps
    max_time: float = PROTOCOL.horizon_s  # episode horizon (s), Paper §IV-D
    settle_time: float = 0.3  # physics time after reset before the first frame (objects come to rest)
    # Start-pose variation: each arm joint of the home pose is offset by U(-j, j) rad at reset,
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
        # rounded so a rate such as 30 Hz reads 30.0, not 1/(dt * substeps)'s last-bit residue
        return round(1.0 / (self.timestep * self.substeps), 9)

    # handover's two-arm camera (Paper §IV "Simulation"), replacing ``camera`` for that task
    handover_camera: CameraConfig = field(default_factory=lambda: CameraConfig(eye=HANDOVER_CAMERA_EYE,
                                                                               target=HANDOVER_CAMERA_TARGET))

    def for_task(self, task: str) -> SimConfig:
        """The config ``task`` runs with (its ``common.tasks`` spec): this config itself for a task at the robot
        rate (ball, peg: 20 Hz from ``timestep`` x ``substeps``), else its own rate's timestep and substeps; a task
        with the two-arm camera (handover) also takes ``handover_camera``."""
        spec = task_spec(task)
        rate = spec.rate
        out = self if rate == ROBOT_RATE else dataclasses.replace(self, timestep=rate.timestep, substeps=rate.substeps)
        if spec.camera == "two_arm" and out.camera is not out.handover_camera:
            out = dataclasses.replace(out, camera=out.handover_camera)
        return out
