"""Scripted bimanual expert of the handover task (Paper §IV "Simulation": "two arms with two
hands"; the jug passes from hand 0 to hand 1, which places it in the basket).

Script (each move a minimum-jerk segment of one or both palms, with the seeded variation of
``expert.ScriptedExpert``: phase speeds, via points, grasp point, palm yaw):
  1. arm 0 approaches above the jug, descends, closes on the jug's body (as on a cube), settles, lifts;
  2. arm 0 carries the jug to the handover point while arm 1 moves above where the handle will be;
  3. arm 1 descends on the handle (planned from the jug's true pose then), closes (as on the peg), settles;
  4. arm 0 opens and retreats; arm 1 holds the jug alone (the confirmed transfer);
  5. arm 1 carries the jug over the basket, lowers it (palm target corrected by the in-hand offset
     measured when the move starts), opens, retreats; a final hold for the quasi-static check.
Grasps are physical (friction of position-controlled fingers; the two hands never collide with
each other). Each arm has its own mink IK on the one-arm model, its targets in its base frame.
The expert is privileged (reads the jug's true pose), as the other scripted experts.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import PALM_DOWN, PalmIK, bezier, hand_vector, min_jerk, release_vector, yaw_rotation
from tacit_pipeline.sim.families import BIMANUAL_TASKS
from tacit_pipeline.sim.robot import FINGERS, N_JOINTS, home_q


def _quat_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class HandoverExpert:
    """Two-arm scripted controller; ``act()`` -> 46-D action (arm 0's 23, then arm 1's)."""

    def __init__(self, task: str, env: SimEnv, rng: np.random.Generator, config: SimConfig):
        if task not in BIMANUAL_TASKS:
            raise ValueError(f"sim {task}: field task: the handover expert runs {BIMANUAL_TASKS}")
        self.task, self.env, self.rng, self.config = task, env, rng, config
        e, tc = config.expert, config.task
        q = env.joint_positions()
        # base frames: arm 0 at the origin, arm 1 at its base xy turned by its yaw
        self.base_p = [np.zeros(3), np.array([*tc.handover_arm1_base_xy, 0.0])]
        self.base_R = [np.eye(3), yaw_rotation(tc.handover_arm1_base_yaw)]
        self.ik = [PalmIK(config, q[a * N_JOINTS:a * N_JOINTS + 7]) for a in range(2)]
        self.open_hand = home_q(config.robot)[7:]
        self.release_hand = release_vector(self.open_hand, e.release_mcp, e.release_spread)
        m = FINGERS.index("middle")
        self.body_hand = hand_vector(e.cube_close, e.thumb_scale)
        self.body_hand[4 * m:4 * m + 4] = e.cube_middle_close
        self.handle_hand = hand_vector(e.peg_close, e.thumb_scale)
        if e.peg_middle_close is not None:
            self.handle_hand[4 * m:4 * m + 4] = e.peg_middle_close
        self.preshape = hand_vector(e.ball_preshape, e.thumb_scale)
        # commanded palm position (world), yaw (in the arm's base frame) and hand per arm
        self.palm = [env.palm_pose(a)[:3, 3].copy() for a in range(2)]
        self.yaw = [0.0, 0.0]
        self.hand = [self.open_hand.copy(), self.open_hand.copy()]
        self._script = self._run()
        self.done = False
        self.phase = "start"

    # ------------------------------------------------------------------ helpers
    def _dur(self, nominal: float, scale: bool = True) -> float:
        e = self.config.expert
        return nominal * (e.handover_time_scale if scale else 1.0) * self.rng.uniform(1 - e.speed_jitter,
                                                                                       1 + e.speed_jitter)

    def _via(self, a: np.ndarray, b: np.ndarray, lift: float) -> np.ndarray:
        e = self.config.expert
        mid = 0.5 * (a + b)
        mid[:2] += self.rng.uniform(-e.via_jitter, e.via_jitter, size=2)
        mid[2] = max(a[2], b[2]) + lift * self.rng.uniform(e.arc_min_fraction, 1.0)
        return mid

    def _move(self, name: str, duration: float, targets: dict):
        """Generator of one segment: ``targets`` {arm: (palm_end | None, via | None, hand_end | None,
        yaw_end | None)}; the other arm holds its command."""
        self.phase = name
        start = {a: (self.palm[a].copy(), self.hand[a].copy(), self.yaw[a]) for a in targets}
        n = max(1, int(round(duration * self.config.fps)))
        for i in range(1, n + 1):
            s = min_jerk(i / n)
            for a, (palm_end, via, hand_end, yaw_end) in targets.items():
                p0, h0, y0 = start[a]
                if palm_end is not None:
                    self.palm[a] = bezier(p0, 0.5 * (p0 + palm_end) if via is None else via, palm_end, s)
                if hand_end is not None:
                    self.hand[a] = h0 + s * (hand_end - h0)
                if yaw_end is not None:
                    self.yaw[a] = y0 + s * (yaw_end - y0)
            yield

    def _jug(self) -> tuple[np.ndarray, np.ndarray]:
        pose = self.env.object_poses()[0]
        return pose[:3].copy(), _quat_mat(pose[3:])

    def _handle_top(self) -> tuple[np.ndarray, float]:
        """World centre of the handle block's top face and the jug's yaw (world)."""
        tc = self.config.task
        p, R = self._jug()
        top = p + R @ np.array([tc.jug_handle_offset, 0.0, tc.jug_half_height])
        return top, float(np.arctan2(R[1, 0], R[0, 0]))

    # ------------------------------------------------------------------ script
    def _run(self):
        e, tc = self.config.expert, self.config.task
        jug, _ = self._jug()
        yaw0 = self.rng.uniform(-e.yaw_jitter, e.yaw_jitter)
        xy = jug[:2] + self.rng.uniform(-e.pose_jitter, e.pose_jitter, size=2)
        xy = xy + (yaw_rotation(yaw0) @ PALM_DOWN @ np.array([0.0, -e.cube_grasp_offset, 0.0]))[:2]
        grasp = np.array([xy[0], xy[1], jug[2] + tc.jug_half_height + e.jug_grasp_height])
        pre = grasp + np.array([0.0, 0.0, e.pregrasp_height])
        lift = grasp + np.array([0.0, 0.0, e.lift_height])
        yield from self._move("approach0", self._dur(e.approach_time), {
            0: (pre, self._via(self.palm[0], pre, e.approach_arc), None, yaw0)})
        yield from self._move("pregrasp0", self._dur(e.pregrasp_time), {0: (grasp, None, self.preshape, None)})
        yield from self._move("close0", self._dur(e.ball_close_time, False), {0: (None, None, self.body_hand, None)})
        yield from self._move("settle0", e.settle_time, {})
        yield from self._move("lift0", self._dur(e.lift_time), {0: (lift, None, None, None)})
        # carry to the handover point (palm over the jug by the in-hand offset); arm 1 moves above the handle
        jug, _ = self._jug()
        offset = self.env.palm_pose(0)[:3, 3] - jug
        point = np.asarray(e.handover_point, float) + self.rng.uniform(-e.pose_jitter, e.pose_jitter, size=3)
        carry = point + offset
        handle_guess = point + np.array([tc.jug_handle_offset, 0.0, tc.jug_half_height + e.handle_grasp_height])
        wait1 = handle_guess + np.array([0.0, 0.0, e.pregrasp_height])
        yield from self._move("transport0", self._dur(e.transport_time), {
            0: (carry, self._via(self.palm[0], carry, e.transport_arc), None, 0.0),
            1: (wait1, self._via(self.palm[1], wait1, e.approach_arc), None, 0.0)})
        yield from self._move("steady", e.settle_time, {})
        # arm 1 onto the handle, planned from the jug's true pose now
        top, jug_yaw = self._handle_top()
        yaw1 = jug_yaw + self.rng.uniform(-0.5, 0.5) * e.yaw_jitter  # arm 1's base frame faces -x: same yaw
        g1 = top + np.array([0.0, 0.0, e.handle_grasp_height])
        g1[:2] += self.rng.uniform(-e.pose_jitter, e.pose_jitter, size=2) * 0.5
        yield from self._move("align1", self._dur(e.pregrasp_time * 0.5), {
            1: (g1 + np.array([0.0, 0.0, e.pregrasp_height]), None, None, yaw1)})
        yield from self._move("pregrasp1", self._dur(e.pregrasp_time), {1: (g1, None, None, None)})
        yield from self._move("close1", self._dur(e.close_time, False), {1: (None, None, self.handle_hand, None)})
        yield from self._move("settle1", e.settle_time, {})
        # arm 0 lets go and retreats: hand 1 alone holds the jug
        yield from self._move("release0", self._dur(e.release_time), {0: (None, None, self.release_hand, None)})
        back = self.palm[0] + np.asarray(e.handover_retreat, float)
        yield from self._move("retreat0", self._dur(e.retreat_time), {0: (back, None, None, None)})
        # arm 1 carries the jug over the basket and lowers it in
        basket = self.env.receptacle_xy()
        jug, _ = self._jug()
        offset = self.env.palm_pose(1)[:3, 3] - (jug - np.array([0.0, 0.0, tc.jug_half_height]))
        body_xy = basket - np.array([0.5 * (tc.jug_handle_offset + tc.jug_handle_half[0] - tc.jug_radius), 0.0])
        place = np.array([body_xy[0], body_xy[1], tc.basket_wall_thickness + e.jug_place_height])
        over = place + np.array([0.0, 0.0, tc.basket_wall_height + 0.04])
        home0 = self.palm[0].copy()
        yield from self._move("transport1", self._dur(e.transport_time), {
            1: (over + offset, self._via(self.palm[1], over + offset, e.transport_arc), None, 0.0),
            0: (home0, None, self.open_hand, None)})
        jug, _ = self._jug()
        offset = self.env.palm_pose(1)[:3, 3] - (jug - np.array([0.0, 0.0, tc.jug_half_height]))
        yield from self._move("lower1", self._dur(e.lower_time), {1: (place + offset, None, None, None)})
        yield from self._move("release1", self._dur(e.release_time), {1: (None, None, self.release_hand, None)})
        yield from self._move("retreat1", self._dur(e.retreat_time), {
            1: (self.palm[1] + np.array([0.0, 0.0, e.retreat_height]), None, None, None)})
        yield from self._move("hold", e.hold_time, {})

    def _arm_action(self, a: int) -> np.ndarray:
        """Arm ``a``'s 7 joint targets: its palm command in its base frame through its IK."""
        R, p = self.base_R[a], self.base_p[a]
        local = R.T @ (self.palm[a] - p)
        return self.ik[a].solve(local, yaw_rotation(self.yaw[a]) @ PALM_DOWN)

    def act(self) -> np.ndarray:
        """Advance one control step and return the 46-D action."""
        if not self.done:
            try:
                next(self._script)
            except StopIteration:
                self.done = True
                self.phase = "done"
        return np.concatenate([self._arm_action(0), self.hand[0], self._arm_action(1), self.hand[1]])
