"""Closed-loop simulated environment (docs/INTERFACES.md, Paper §IV-B, §IV-D).

``SimEnv(task, config)`` wraps one MuJoCo scene with its RGB-D camera and gel tactile
pads. ``reset`` and ``step`` return frames whose keys are exactly the episode format's
per-frame array paths, so recorded demonstrations and live policy inputs are the same
arrays: the scripted expert drives this same ``step``.

Action = 23 joint position targets (7 arm + 16 hand, order in ``robot.JOINT_NAMES``),
held for ``config.substeps`` physics steps (20 Hz control for ball and peg, the task's registry
rate for fruit, cube, peg_grid and handover: 30 Hz; ``SimConfig.for_task``).

peg_grid (Paper §IV-B): ``reset`` moves the fixture's mocap body to the configuration's hole
xy (with the peg's jitter, the pair translates together); ``receptacle_xy`` reports it and the
success criterion checks the peg against it.

Handover (Paper §IV "Simulation", two arms): the scene holds two prefixed arms
(``robot.ARM_PREFIXES``); action and state are 46-D (arm 0's 23, then arm 1's), fingertip
poses (8, 4, 4), palm poses (2, 4, 4), 6 tactile streams (3 per hand, arm 0's first). ``reset``
moves the basket's mocap body to the configuration's basket xy (``receptacle_xy``). The live
success is ``tasks.handover_success`` step by step: a confirmed transfer (``hand_contacts``: hand
1 touching the jug, hand 0 not, the jug clear of the table) and after it the containment streak.

Camera modes (``set_camera_mode``): recorded demonstrations ("recorded", the default) render every frame, the
depth noise of frame t drawn from one stream per reset after frames 0..t-1's. Closed-loop evaluation renders
only the frames whose image is used ("on_demand": frames come without the camera arrays and
``camera_images()`` renders the current state when asked); each frame's noise then comes from its own generator
(``camera_frame_rng``: reset seed and step), so an image does not depend on which earlier frames were
rendered and equals, bit for bit, the image of "every_frame" (every frame rendered with those generators).
"""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from tacit_pipeline.sim.camera import RayCamera
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.robot import (
    ARM_PREFIXES,
    N_JOINTS,
    PAD_SITES,
    SENSED_TIP_SITES,
    TIP_SITES,
    arm_joint_names,
    arm_site_names,
    home_q,
    joint_dof_indices,
    joint_qpos_indices,
    site_pose,
)
from tacit_pipeline.sim.tactile import TactileSensor
from tacit_pipeline.sim.tasks import (
    BASKET_BODY,
    BIMANUAL_TASKS,
    FIXTURE_BODY,
    GRID_TASKS,
    OBJECT_NAMES,
    build_model,
    check_task,
    endpoint_ok,
    jittered_xy,
    quasi_static,
    rest_heights,
    success_streak,
    target_xy,
    task_arms,
    transfer_frames,
)

RESET_CLEARANCE = 1e-4  # m the object starts above its resting height (settles during settle_time)
# SeedSequence word of the per-frame camera-noise generators; the reset's other streams: 0 placement jitter,
# 1 the recorded camera stream, 2 tactile dropout, 3 the scripted expert, 4 the start pose
CAMERA_FRAME_STREAM = 5
CAMERA_MODES = ("recorded", "every_frame", "on_demand")


def camera_frame_rng(seed: int, step: int) -> np.random.Generator:
    """The camera-noise generator of the frame at control step ``step`` after a reset with ``seed`` (camera modes
    "every_frame" and "on_demand"): its own stream, independent of every other frame's (ours)."""
    return np.random.default_rng([int(seed), CAMERA_FRAME_STREAM, int(step)])


def start_pose(config: SimConfig, rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray,
               arms: int = 1) -> np.ndarray:
    """The (23 * arms)-D reset configuration: home with the hand open, each arm joint offset by
    U(-start_arm_jitter, start_arm_jitter) rad (drawn only when the jitter is on; arm 0 first),
    inside the actuator limits ``lo``/``hi``."""
    q = np.tile(home_q(config.robot), arms)
    if config.start_arm_jitter > 0:
        for a in range(arms):
            k = slice(a * N_JOINTS, a * N_JOINTS + 7)
            q[k] = np.clip(q[k] + rng.uniform(-config.start_arm_jitter, config.start_arm_jitter, 7), lo[k], hi[k])
    return q


class SimEnv:
    """One simulated task (``tasks.TASKS``) in closed loop, at the task's control rate."""

    def __init__(self, task: str, config: SimConfig | None = None):
        check_task(task)
        self.task = task
        self.config = (config or SimConfig()).for_task(task)
        c = self.config
        if c.timestep <= 0 or c.substeps < 1:
            raise ValueError(f"sim {task}: field timestep/substeps: expected > 0 and >= 1, got {c.timestep}, "
                             f"{c.substeps}")
        self.arms = task_arms(task)
        self.n_action = N_JOINTS * self.arms
        self.model = build_model(task, c)
        self.data = mujoco.MjData(self.model)
        self.camera = RayCamera(self.model, dataclasses.replace(c.camera, noise=c.camera.noise and c.noise))
        tcfg = c.tactile if c.noise else dataclasses.replace(c.tactile, dropout_rate=0.0)
        self.tactile = TactileSensor(self.model, pad_sites=arm_site_names(PAD_SITES, self.arms),
                                     tip_sites=arm_site_names(SENSED_TIP_SITES, self.arms), config=tcfg)
        self.object_names = list(OBJECT_NAMES[task])
        names = arm_joint_names(self.arms)
        self._qpos = joint_qpos_indices(self.model, names)
        self._dof = joint_dof_indices(self.model, names)
        jid = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_free") for n in self.object_names]
        self._obj_qpos = np.array([self.model.jnt_qposadr[j] for j in jid])
        self._obj_dof = np.array([self.model.jnt_dofadr[j] for j in jid])
        sid = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
        self._tips = [sid(n) for n in arm_site_names(TIP_SITES, self.arms)]
        self._palms = [sid(n) for n in arm_site_names(["palm"], self.arms)]
        self._palm = self._palms[0]
        # peg_grid: the fixture's mocap slot; its hole xy is set at every reset
        self._fixture_mocap = (int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                                             FIXTURE_BODY)])
                               if task in GRID_TASKS else None)
        # handover: the basket's mocap slot, each hand's geoms and the jug's (for the transfer check)
        self._basket_mocap = (int(self.model.body_mocapid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                                            BASKET_BODY)])
                              if task in BIMANUAL_TASKS else None)
        self._hand_geoms, self._object_geoms = self._contact_geoms()  # each hand's geoms and the objects' (contacts)
        self._transfer_streak = 0
        self._transferred = False
        self._ctrl_lo = self.model.actuator_ctrlrange[:, 0].copy()
        self._ctrl_hi = self.model.actuator_ctrlrange[:, 1].copy()
        self._rng = np.random.default_rng(0)
        self._seed = 0
        self.camera_mode = "recorded"
        self._steps = 0
        self._streak = 0
        self._success = False
        self.placement = -1

    @property
    def fps(self) -> float:
        return self.config.fps

    def _contact_geoms(self) -> tuple[list[np.ndarray], np.ndarray]:
        """Per arm a boolean geom mask of its hand (every geom under ``{prefix}palm_body``), and the objects' mask."""
        m = self.model
        parent = np.asarray(m.body_parentid)

        def under(root: int) -> np.ndarray:
            inside = np.zeros(m.nbody, bool)
            for b in range(m.nbody):
                a = b
                while a > 0 and a != root:
                    a = parent[a]
                inside[b] = a == root
            return inside[np.asarray(m.geom_bodyid)]

        bid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        hands = [under(bid(f"{p}palm_body")) for p in (ARM_PREFIXES[:self.arms] if self.arms > 1 else ("",))]
        objects = np.zeros(m.ngeom, bool)
        for n in self.object_names:
            objects |= under(bid(n))
        return hands, objects

    def hand_contacts(self) -> np.ndarray:
        """(arms,) bool, each hand (every geom under its palm body, fingers included) touching a movable object
        now (MuJoCo contacts): the jug of handover's transfer rule, and the ball / peg stages' hand contact."""
        out = np.zeros(self.arms, bool)
        for i in range(self.data.ncon):
            g1, g2 = self.data.contact[i].geom1, self.data.contact[i].geom2
            for g, other in ((g1, g2), (g2, g1)):
                if self._object_geoms[other]:
                    for a, hand in enumerate(self._hand_geoms):
                        out[a] |= bool(hand[g])
        return out

    def transferred(self) -> bool:
        """Handover: the transfer has been confirmed (``transfer_hold_steps`` steps held by hand 1 alone)."""
        return self._transferred

    # ------------------------------------------------------------------ calibration
    def calibration(self) -> dict:
        """Fixed calibrations of the episode format (camera and tactile)."""
        return {
            "intrinsics": self.camera.intrinsics.copy(),
            "extrinsic": self.camera.extrinsic.copy(),
            "depth_scale": float(self.camera.depth_scale),
            "taxel_positions": self.tactile.taxel_positions.copy(),
            "sensor_to_fingertip": self.tactile.sensor_to_fingertip.copy(),
            "workspace_min": tuple(self.config.task.workspace_min),  # the task's camera-cloud workspace box
            "workspace_max": tuple(self.config.task.workspace_max),
        }

    # ------------------------------------------------------------------ state
    def object_poses(self) -> np.ndarray:
        """(K, 7) position + quaternion (w, x, y, z) of the movable objects (simulator truth)."""
        return np.stack([self.data.qpos[a:a + 7] for a in self._obj_qpos]).astype(np.float64)

    def object_position(self) -> np.ndarray:
        """(3,) position of the task's movable object."""
        return self.object_poses()[0, :3].copy()

    def object_speed(self) -> float:
        """Largest linear speed (m/s) among the movable objects."""
        return float(max(np.linalg.norm(self.data.qvel[a:a + 3]) for a in self._obj_dof))

    def receptacle_xy(self) -> np.ndarray:
        """(2,) centre of the goal: ``tasks.target_xy``, or (peg_grid) the hole where this reset put the fixture,
        (handover) the basket where this reset put it."""
        if self._basket_mocap is not None:
            return self.data.mocap_pos[self._basket_mocap, :2].copy()
        if self._fixture_mocap is None:
            return target_xy(self.task, self.config.task)
        return self.data.mocap_pos[self._fixture_mocap, :2].copy()

    def basket_xy(self) -> np.ndarray | None:
        """Handover: the (2,) basket xy of this reset (recorded in the episode's attrs); other tasks: None."""
        return None if self._basket_mocap is None else self.receptacle_xy()

    def fixture_xy(self) -> np.ndarray | None:
        """peg_grid: the (2,) hole xy of this reset (recorded in the episode's attrs); other tasks: None."""
        return None if self._fixture_mocap is None else self.receptacle_xy()

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self._qpos].copy()

    def palm_pose(self, arm: int = 0) -> np.ndarray:
        return site_pose(self.data, self._palms[arm])

    def palm_poses(self) -> np.ndarray:
        """(arms, 4, 4) world palm poses, arm 0 first."""
        return np.stack([site_pose(self.data, s) for s in self._palms])

    def fingertip_poses(self) -> np.ndarray:
        """(4 * arms, 4, 4) world poses of the thumb, index, middle, ring fingertip frames (arm 0's four first)."""
        return np.stack([site_pose(self.data, s) for s in self._tips])

    def success(self) -> bool:
        """Task criterion held ``success_hold_steps`` consecutive steps while quasi-static (latched)."""
        return self._success

    # ------------------------------------------------------------------ loop
    def reset(self, placement, seed: int) -> dict:
        """Robot at home with the hand open, object in placement region ``placement`` (index
        0..4 or an explicit (2,) xy such as a ``tasks.HELDOUT`` row, recorded as placement -1)
        with seeded jitter; a pair task's objects at joint configuration 0..24 (or an explicit
        (2, 2)); peg_grid's (peg, hole) pair 0..8 (or an explicit (2, 2)), the fixture moved with the
        peg; returns the first frame."""
        c = self.config
        rng = np.random.default_rng([int(seed), 0])
        mujoco.mj_resetData(self.model, self.data)
        q = start_pose(c, np.random.default_rng([int(seed), 4]), self._ctrl_lo, self._ctrl_hi, self.arms)
        self.data.qpos[self._qpos] = q
        self.data.ctrl[:] = q
        xy = np.atleast_2d(jittered_xy(self.task, placement, rng, c.task))
        for a, (x, y), z in zip(self._obj_qpos, xy, rest_heights(self.task, c.task)):
            self.data.qpos[a:a + 3] = [x, y, z + RESET_CLEARANCE]
            self.data.qpos[a + 3:a + 7] = [1.0, 0.0, 0.0, 0.0]
        if self._fixture_mocap is not None:
            self.data.mocap_pos[self._fixture_mocap] = [xy[1, 0], xy[1, 1], 0.0]
        if self._basket_mocap is not None:
            self.data.mocap_pos[self._basket_mocap] = [xy[1, 0], xy[1, 1], 0.0]
        mujoco.mj_forward(self.model, self.data)
        for _ in range(int(round(c.settle_time / c.timestep))):
            mujoco.mj_step(self.model, self.data)
        self.placement = int(placement) if np.ndim(placement) == 0 else -1
        self._rng = np.random.default_rng([int(seed), 1])
        self._seed = int(seed)
        self.tactile.reset(np.random.default_rng([int(seed), 2]))
        self._steps = 0
        self._streak = 0
        self._success = False
        self._transfer_streak = 0
        self._transferred = False
        self._update_success()
        return self.frame()

    def step(self, action) -> dict:
        """Apply 23 (two arms: 46) joint position targets for one control step; returns the next frame."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.n_action,) or not np.all(np.isfinite(a)):
            raise ValueError(f"sim {self.task}: field action: expected ({self.n_action},) finite, got shape {a.shape}")
        self.data.ctrl[:] = np.clip(a, self._ctrl_lo, self._ctrl_hi)
        self._advance()
        self._steps += 1
        self._update_success()
        return self.frame()

    def _advance(self) -> None:
        """The physics of one control step: ``config.substeps`` MuJoCo steps at the current controls."""
        for _ in range(self.config.substeps):
            mujoco.mj_step(self.model, self.data)

    def _update_success(self) -> None:
        if self._basket_mocap is not None:
            self._update_handover()
            return
        ok = endpoint_ok(self.task, self.object_poses(), self.config.task, self.fixture_xy())
        still = quasi_static(self.object_speed(), self.config.task)
        self._streak = success_streak(self._streak, ok, still)
        if self._streak >= self.config.task.success_hold_steps:
            self._success = True

    def _update_handover(self) -> None:
        """``tasks.handover_success`` step by step: the transfer streak, then (once confirmed) the containment one."""
        tc = self.config.task
        poses = self.object_poses()
        if not self._transferred:
            held = bool(transfer_frames(poses[None], self.hand_contacts()[None], tc)[0])
            self._transfer_streak = self._transfer_streak + 1 if held else 0
            self._transferred = self._transfer_streak >= tc.transfer_hold_steps
        if self._transferred:
            ok = endpoint_ok(self.task, poses, tc, self.basket_xy())
            self._streak = success_streak(self._streak, ok, quasi_static(self.object_speed(), tc))
            if self._streak >= tc.success_hold_steps:
                self._success = True

    def set_camera_mode(self, mode: str) -> None:
        """How frames carry camera images from the next ``reset`` or ``step`` on (``CAMERA_MODES``, module
        docstring): "recorded" (default), "every_frame" or "on_demand"."""
        if mode not in CAMERA_MODES:
            raise ValueError(f"sim {self.task}: field camera_mode: expected one of {CAMERA_MODES}, got {mode!r}")
        self.camera_mode = mode

    def camera_images(self) -> dict:
        """``camera/depth`` and ``camera/rgb`` of the current state; the noise from the reset's stream
        ("recorded") or from the frame's own generator (``camera_frame_rng``, the other modes)."""
        rng = self._rng if self.camera_mode == "recorded" else camera_frame_rng(self._seed, self._steps)
        depth, rgb = self.camera.render(self.data, rng)
        return {"camera/depth": depth, "camera/rgb": rgb}

    def frame(self) -> dict:
        """The current per-frame slices of the episode format (camera mode "on_demand": without the camera's)."""
        images = {} if self.camera_mode == "on_demand" else self.camera_images()
        t_depth, t_force, t_valid = self.tactile.read(self.data)
        return {
            "time": float(self._steps / self.fps),
            **images,
            "tactile/depth": t_depth,
            "tactile/force": t_force,
            "tactile/valid": t_valid,
            "robot/fingertip_poses": self.fingertip_poses(),
            "robot/palm_pose": self.palm_pose()[None] if self.arms == 1 else self.palm_poses(),
            "robot/state": self.joint_positions().astype(np.float32),
            "truth/objects": self.object_poses(),
        }
