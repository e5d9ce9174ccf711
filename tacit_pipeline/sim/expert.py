"""Scripted expert for the simulated ball and peg tasks (Paper §IV-B: scripted experts
provide the simulated demonstrations; §IV-A: ball placement, peg insertion).

The expert plans a palm trajectory in phases (approach, pre-grasp descent, close, lift,
transport, release or lower-and-insert, retreat, hold) and a hand closing schedule, with
seeded variation of phase speeds, via points, grasp point and palm yaw (demonstrations
differ as teleoperated ones do). At every 20 Hz control step mink IK turns the palm
target into arm joint targets; the 23-D action drives ``SimEnv.step``, so the recorded
frames are exactly the closed-loop observations. The grasp is physical: position-
controlled fingers squeeze the object by friction (no welds, no teleporting).

The ball grasp is a settled grasp, as a teleoperator's: the fingers pre-curl during the
descent (tips clear of the table), close on a slow ramp to a target just past contact
(the thumb opposing index and ring, the middle a light touch), the hand holds still for
``settle_time``, then lifts; so the first contact frames see a resting ball (Paper §III-A
onset centroids come from those frames).

The expert is privileged: it reads the object's true pose (at reset and, for the peg,
the in-hand offset after the lift, as a human teleoperator watching the peg would).
"""
from __future__ import annotations

from dataclasses import dataclass

import mink
import numpy as np

from tacit_pipeline.episodes.format import Episode
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.families import BIMANUAL_TASKS, PAIR_TASKS, scene
from tacit_pipeline.sim.robot import FINGERS, N_JOINTS, home_q, ik_model
from tacit_pipeline.sim.stages import stage_metrics

PALM_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # palm +z = world -z


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 of a normalised phase time s in [0, 1]."""
    s = float(np.clip(s, 0.0, 1.0))
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def bezier(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, s: float) -> np.ndarray:
    """Quadratic Bezier point at parameter s (the via point p1 bends the path)."""
    return (1 - s) ** 2 * p0 + 2 * (1 - s) * s * p1 + s**2 * p2


def yaw_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Phase:
    """One segment of the plan: palm moves start -> end (via ``via``), hand start -> end."""

    name: str
    duration: float
    palm_end: np.ndarray | None = None  # (3,) palm target at the end; None: hold
    via: np.ndarray | None = None  # Bezier control point
    hand_end: np.ndarray | None = None  # (16,) hand target at the end; None: hold
    yaw_end: float | None = None
    track_object: bool = False  # peg: targets are in-hand-offset corrected when the phase starts


class PalmIK:
    """mink IK of the palm site on the arm-only model (hand joints are not in this model)."""

    def __init__(self, config: SimConfig, q0: np.ndarray):
        e = config.expert
        self.config = e
        self.model = ik_model(config.robot)
        self.configuration = mink.Configuration(self.model, q0.copy())
        self.frame = mink.FrameTask("palm", "site", position_cost=e.ik_position_cost,
                                    orientation_cost=e.ik_orientation_cost, lm_damping=e.ik_lm_damping)
        self.posture = mink.PostureTask(self.model, cost=e.ik_posture_cost)
        self.posture.set_target(q0.copy())
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.dt = 1.0 / config.fps

    def solve(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Arm joint targets (7,) that put the palm at ``position`` with ``rotation``."""
        target = mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rotation), np.asarray(position, float))
        self.frame.set_target(target)
        for _ in range(self.config.ik_iterations):
            vel = mink.solve_ik(self.configuration, [self.frame, self.posture], self.dt, self.config.ik_solver,
                                damping=self.config.ik_damping, limits=self.limits)
            self.configuration.integrate_inplace(vel, self.dt)
        return self.configuration.q.copy()


def hand_vector(per_finger: tuple[float, float, float, float], thumb_scale: float = 1.0) -> np.ndarray:
    """16-D hand target with the same (abd, mcp, pip, dip) on every finger (thumb scaled)."""
    out = []
    for f in FINGERS:
        v = np.asarray(per_finger, float).copy()
        if f == "thumb":
            v[1:] *= thumb_scale
        out.append(v)
    return np.concatenate(out)


def release_vector(open_hand: np.ndarray, mcp: float, spread: float) -> np.ndarray:
    """16-D release pose: every MCP at ``mcp``, index and ring abducted apart by ``spread``."""
    out = np.asarray(open_hand, float).reshape(len(FINGERS), 4).copy()
    out[:, 1] = mcp
    out[FINGERS.index("index"), 0] = spread
    out[FINGERS.index("ring"), 0] = -spread
    return out.ravel()


class ScriptedExpert:
    """Phase-scripted palm + hand controller; ``act()`` -> 23-D action."""

    def __init__(self, task: str, env: SimEnv, rng: np.random.Generator, config: SimConfig):
        self.task, self.env, self.rng, self.config = task, env, rng, config
        self.scene = scene(task)  # the scene family the script is written for (ball, or a peg)
        e = config.expert
        q = env.joint_positions()
        self.ik = PalmIK(config, q[:7])
        self.open_hand = home_q(config.robot)[7:]
        close = e.ball_close if self.scene == "ball" else e.peg_close
        self.closed_hand = hand_vector(close, e.thumb_scale)
        # thumb opposes index + ring; the middle closes less, so the thumb's pad carries the largest load
        middle = e.ball_middle_close if self.scene == "ball" else e.peg_middle_close
        if middle is not None:
            m = FINGERS.index("middle")
            self.closed_hand[4 * m:4 * m + 4] = middle
        # ball: the fingers pre-curl during the descent so the tips stay off the table and the
        # close ramp starts just short of the ball (a settled grasp, no scoop)
        self.preshape_hand = hand_vector(e.ball_preshape, e.thumb_scale) if self.scene == "ball" else None
        self.release_hand = release_vector(self.open_hand, e.release_mcp, e.release_spread)
        self.palm_start = env.palm_pose()[:3, 3].copy()
        self.phases = self._plan(env.object_position())
        self._k = 0
        self._t_phase = 0.0
        self._start_palm = self.palm_start.copy()
        self._start_hand = self.open_hand.copy()
        self._start_yaw = 0.0
        self._palm_cmd = self.palm_start.copy()
        self._hand_cmd = self.open_hand.copy()
        self._yaw_cmd = 0.0
        self._offset = np.zeros(3)

    def _dur(self, nominal: float) -> float:
        j = self.config.expert.speed_jitter
        return nominal * self.rng.uniform(1.0 - j, 1.0 + j)

    def _via(self, a: np.ndarray, b: np.ndarray, lift: float) -> np.ndarray:
        j = self.config.expert.via_jitter
        mid = 0.5 * (a + b)
        mid[:2] += self.rng.uniform(-j, j, size=2)
        mid[2] = max(a[2], b[2]) + lift * self.rng.uniform(self.config.expert.arc_min_fraction, 1.0)
        return mid

    def _plan(self, obj: np.ndarray) -> list[Phase]:
        e, tc = self.config.expert, self.config.task
        grasp_xy = obj[:2] + self.rng.uniform(-e.pose_jitter, e.pose_jitter, size=2)
        yaw = self.rng.uniform(-e.yaw_jitter, e.yaw_jitter)
        if self.scene == "ball":
            grasp_z = obj[2] + e.ball_grasp_height
            # the palm sits toward the thumb so thumb and index / ring reach the ball together
            grasp_xy = grasp_xy + (yaw_rotation(yaw) @ PALM_DOWN @ np.array([0.0, -e.ball_grasp_offset, 0.0]))[:2]
        else:
            grasp_z = obj[2] + tc.peg_half[2] + e.peg_grasp_height
        grasp = np.array([grasp_xy[0], grasp_xy[1], grasp_z])
        pre = grasp + np.array([0.0, 0.0, e.pregrasp_height])
        lift = grasp + np.array([0.0, 0.0, e.lift_height])
        goal_xy = self.env.receptacle_xy()  # peg_grid: the hole of this configuration
        phases = [
            Phase("approach", self._dur(e.approach_time), pre, self._via(self.palm_start, pre, e.approach_arc),
                  yaw_end=yaw),
            Phase("pregrasp", self._dur(e.pregrasp_time), grasp, hand_end=self.preshape_hand),
            Phase("close", self._dur(e.ball_close_time if self.scene == "ball" else e.close_time),
                  hand_end=self.closed_hand),
            Phase("settle", e.settle_time),
            Phase("lift", self._dur(e.lift_time), lift),
        ]
        if self.scene == "ball":
            over = np.array([goal_xy[0], goal_xy[1], e.basket_release_height])
            phases += [
                Phase("transport", self._dur(e.transport_time), over, self._via(lift, over, e.transport_arc),
                      yaw_end=0.0),
                Phase("release", self._dur(e.release_time), hand_end=self.release_hand),
                Phase("retreat", self._dur(e.retreat_time), None),
                Phase("hold", e.hold_time),
            ]
        else:
            # palm targets for the peg bottom; the in-hand offset (palm - peg bottom) is measured when the phase starts
            over = np.array([goal_xy[0], goal_xy[1], tc.fixture_height + e.peg_over_height])
            inserted = np.array([goal_xy[0], goal_xy[1], tc.fixture_height - e.peg_insert_depth])
            phases += [
                Phase("transport", self._dur(e.transport_time), over, self._via(lift, over, e.transport_arc),
                      yaw_end=0.0, track_object=True),
                Phase("lower", self._dur(e.lower_time), inserted, track_object=True),
                Phase("release", self._dur(e.release_time), hand_end=self.release_hand),
                Phase("retreat", self._dur(e.retreat_time), None),
                Phase("hold", e.hold_time),
            ]
        return phases

    @property
    def done(self) -> bool:
        return self._k >= len(self.phases)

    @property
    def phase(self) -> str:
        return self.phases[self._k].name if not self.done else "done"

    def _peg_bottom_offset(self) -> np.ndarray:
        """Palm position minus the peg's bottom-centre (the in-hand offset)."""
        pose = self.env.object_poses()[0]
        return self.env.palm_pose()[:3, 3] - (pose[:3] - np.array([0.0, 0.0, self.config.task.peg_half[2]]))

    def _begin(self, ph: Phase) -> None:
        self._start_palm = self._palm_cmd.copy()
        self._start_hand = self._hand_cmd.copy()
        self._start_yaw = self._yaw_cmd
        if ph.track_object:
            self._offset = self._peg_bottom_offset()
        if ph.name == "retreat" and ph.palm_end is None:
            ph.palm_end = self._palm_cmd + np.array([0.0, 0.0, self.config.expert.retreat_height])

    def act(self) -> np.ndarray:
        """Advance one control step and return the 23-D action."""
        dt = 1.0 / self.config.fps
        if not self.done:
            ph = self.phases[self._k]
            if self._t_phase == 0.0:
                self._begin(ph)
            self._t_phase += dt
            s = min_jerk(self._t_phase / ph.duration)
            if ph.palm_end is not None:
                end = ph.palm_end + (self._offset if ph.track_object else 0.0)
                via = (ph.via + (self._offset if ph.track_object else 0.0) if ph.via is not None
                       else 0.5 * (self._start_palm + end))
                self._palm_cmd = bezier(self._start_palm, via, end, s)
            if ph.hand_end is not None:
                self._hand_cmd = self._start_hand + s * (ph.hand_end - self._start_hand)
            if ph.yaw_end is not None:
                self._yaw_cmd = self._start_yaw + s * (ph.yaw_end - self._start_yaw)
            if self._t_phase >= ph.duration - 1e-9:
                self._k += 1
                self._t_phase = 0.0
        arm = self.ik.solve(self._palm_cmd, yaw_rotation(self._yaw_cmd) @ PALM_DOWN)
        return np.concatenate([arm, self._hand_cmd])


def make_expert(task: str, env: SimEnv, rng: np.random.Generator, config: SimConfig) -> ScriptedExpert:
    """The task's scripted expert: one pick (ball, peg, peg_grid: the peg expert aimed at the moved
    hole), two (fruit, cube: ``pick_place.PairExpert``) or the two-arm handover
    (``handover.HandoverExpert``)."""
    from tacit_pipeline.sim.pick_place import PairExpert  # it builds on this module's expert (a cycle at import)

    if task in BIMANUAL_TASKS:
        from tacit_pipeline.sim.handover import HandoverExpert  # it builds on this module's expert (a cycle)

        return HandoverExpert(task, env, rng, config)

    return PairExpert(task, env, rng, config) if task in PAIR_TASKS else ScriptedExpert(task, env, rng, config)


def _stack(frames: list[dict], key: str) -> np.ndarray:
    return np.stack([f[key] for f in frames])


def generate_demo(task: str, placement, seed: int, config: SimConfig | None = None) -> Episode:
    """One scripted demonstration driven through ``SimEnv.step`` (Paper §IV-B).

    Frame t is the observation before action t. Stops when the script ends (or at the
    30 s cap); ``attrs["success"]`` is the env's latched success criterion. Handover records
    ``arms = 2`` (46-D state / action, 8 fingertip and 2 palm poses, 6 tactile streams) and, in
    its attributes, the basket xy, whether the transfer was confirmed and the stage metrics
    (``stages.handover_stages``, from the simulator's per-hand contacts).
    """
    config = (config or SimConfig()).for_task(task)  # the task's control rate: the episode records its fps
    env = SimEnv(task, config)
    frame = env.reset(placement, seed)
    expert = make_expert(task, env, np.random.default_rng([int(seed), 3]), config)
    frames, actions, contacts = [], [], []
    max_steps = int(round(config.max_time * config.fps))
    while len(frames) < max_steps and not expert.done:
        action = expert.act()
        frames.append(frame)
        actions.append(action)
        if env.arms == 2:
            contacts.append(env.hand_contacts())
        frame = env.step(action)
    calib = env.calibration()
    # handover: the stage metrics need each hand's jug contact, simulator truth the format does not carry
    stages = ({} if env.arms == 1 else {"stages": stage_metrics(task, _stack(frames, "truth/objects"), config.task,
                                                                contacts=np.asarray(contacts),
                                                                basket_xy=env.basket_xy())})
    return Episode(
        episode_id=f"sim_{task}_p{env.placement}_s{int(seed)}",
        task=task,
        fps=float(config.fps),
        arms=env.arms,
        placement=env.placement,
        source="sim",
        time=_stack(frames, "time"),
        depth=_stack(frames, "camera/depth"),
        depth_scale=calib["depth_scale"],
        rgb=_stack(frames, "camera/rgb"),
        intrinsics=calib["intrinsics"],
        extrinsic=calib["extrinsic"],
        tactile_depth=_stack(frames, "tactile/depth"),
        tactile_force=_stack(frames, "tactile/force"),
        tactile_valid=_stack(frames, "tactile/valid"),
        taxel_positions=calib["taxel_positions"],
        sensor_to_fingertip=calib["sensor_to_fingertip"],
        fingertip_poses=_stack(frames, "robot/fingertip_poses"),
        palm_pose=_stack(frames, "robot/palm_pose"),
        state=_stack(frames, "robot/state"),
        action=np.stack(actions).astype(np.float32).reshape(-1, N_JOINTS * env.arms),
        objects=_stack(frames, "truth/objects"),
        object_names=list(env.object_names),
        attrs={"success": bool(env.success()), "seed": int(seed), "generator": "scripted_expert",
               "workspace_min": list(config.task.workspace_min), "workspace_max": list(config.task.workspace_max),
               "start_arm_jitter": float(config.start_arm_jitter),
               **({} if env.fixture_xy() is None else {"fixture_xy": [float(v) for v in env.fixture_xy()]}),
               **({} if env.basket_xy() is None else {"basket_xy": [float(v) for v in env.basket_xy()],
                                                      "transferred": bool(env.transferred())}), **stages},
    )
