"""Scripted expert of the two-object tasks fruit and cube (Paper §IV-B: scripted experts
provide two demonstrations per configuration; fruit placement and cube stacking).

One demonstration is two pick-and-place cycles, each a settled grasp as the ball's
(``expert.ScriptedExpert``): approach, pre-grasp descent with the fingers pre-curled, a
slow close to just past contact, settle, lift, transport, (cube: lower onto the tower),
release, retreat; then a final hold for the quasi-static success check. Fruit: the orange,
then the lime, each released over its own spot in the basket. Cube: cube 1 onto the fixed
base block, then cube 2 onto cube 1. So every demonstration makes two grasps, and the label
chain sees (at least) two contact events with a pre-contact stretch before each.

Each cycle is planned when it starts, from the objects' true poses then (the expert is
privileged, as a teleoperator watching the scene): the second grasp aims at where the
second object is, the second stack at where cube 1 came to rest. During the cube's
transport and lowering the palm target is corrected by the in-hand offset (palm minus the
carried cube's bottom centre), measured when the phase starts, as for the peg.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import PALM_DOWN, Phase, ScriptedExpert, hand_vector, yaw_rotation
from tacit_pipeline.sim.families import PAIR_TASKS
from tacit_pipeline.sim.placements import rest_heights
from tacit_pipeline.sim.robot import FINGERS
from tacit_pipeline.sim.rules import target_xy


class PairExpert(ScriptedExpert):
    """Two pick-and-place cycles (object 1, then object 2); ``act()`` -> 23-D action."""

    def __init__(self, task: str, env: SimEnv, rng: np.random.Generator, config: SimConfig):
        if task not in PAIR_TASKS:
            raise ValueError(f"sim {task}: field task: the pair expert runs {PAIR_TASKS}")
        self._cycle = 0
        super().__init__(task, env, rng, config)

    @property
    def done(self) -> bool:
        return self._cycle == 1 and self._k >= len(self.phases)

    @property
    def phase(self) -> str:
        return self.phases[self._k].name if self._k < len(self.phases) else ("done" if self.done else "between")

    # ------------------------------------------------------------------ grasp profiles
    def _closed(self, k: int) -> np.ndarray:
        """16-D closed hand for object ``k``: every finger at the object's close pose, the middle lighter."""
        e = self.config.expert
        if self.scene == "fruit":
            close, middle = ((e.ball_close, e.ball_middle_close) if k == 0 else (e.lime_close, e.lime_middle_close))
        else:
            close, middle = e.cube_close, e.cube_middle_close
        hand = hand_vector(close, e.thumb_scale)
        m = FINGERS.index("middle")
        hand[4 * m:4 * m + 4] = middle
        return hand

    def _preshape(self, k: int) -> np.ndarray:
        """16-D hand the fingers pre-curl to during the descent onto object ``k``."""
        e = self.config.expert
        return hand_vector(e.lime_preshape if (self.scene, k) == ("fruit", 1) else e.ball_preshape, e.thumb_scale)

    def _grasp_height(self, k: int) -> float:
        e = self.config.expert
        return e.fruit_grasp_heights[k] if self.scene == "fruit" else e.cube_grasp_height

    def _grasp_offset(self, k: int) -> float:
        e = self.config.expert
        return e.fruit_grasp_offsets[k] if self.scene == "fruit" else e.cube_grasp_offset

    def _sdur(self, nominal: float) -> float:
        """A moving phase's duration: nominal x ``pair_time_scale``, with the seeded speed jitter."""
        return self._dur(nominal * self.config.expert.pair_time_scale)

    # ------------------------------------------------------------------ plan
    def _plan(self, obj: np.ndarray) -> list[Phase]:
        return self._plan_cycle(0)

    def _plan_cycle(self, k: int) -> list[Phase]:
        """Phases of pick-and-place cycle ``k`` from the current true poses and palm command."""
        e, tc = self.config.expert, self.config.task
        poses = self.env.object_poses()
        obj = poses[k, :3]
        start = self.palm_start if k == 0 else self._palm_cmd.copy()
        grasp_xy = obj[:2] + self.rng.uniform(-e.pose_jitter, e.pose_jitter, size=2)
        yaw = self.rng.uniform(-e.yaw_jitter, e.yaw_jitter)
        # the palm sits toward the thumb so thumb and index / ring reach the object together
        grasp_xy = grasp_xy + (yaw_rotation(yaw) @ PALM_DOWN @ np.array([0.0, -self._grasp_offset(k), 0.0]))[:2]
        grasp = np.array([grasp_xy[0], grasp_xy[1], obj[2] + self._grasp_height(k)])
        pre = grasp + np.array([0.0, 0.0, e.pregrasp_height])
        lift = grasp + np.array([0.0, 0.0, e.lift_height])
        phases = [
            Phase(f"approach{k + 1}", self._sdur(e.approach_time), pre, self._via(start, pre, e.approach_arc),
                  yaw_end=yaw),
            Phase(f"pregrasp{k + 1}", self._sdur(e.pregrasp_time), grasp, hand_end=self._preshape(k)),
            Phase(f"close{k + 1}", self._dur(e.ball_close_time), hand_end=self._closed(k)),
            Phase(f"settle{k + 1}", e.settle_time),
            Phase(f"lift{k + 1}", self._sdur(e.lift_time), lift),
        ]
        if self.scene == "fruit":
            spot = target_xy(self.task, tc) + np.asarray(e.fruit_release_offsets[k], float)
            over = np.array([spot[0], spot[1], e.basket_release_height])
            phases += [Phase(f"transport{k + 1}", self._sdur(e.transport_time), over,
                             self._via(lift, over, e.transport_arc), yaw_end=0.0)]
        else:
            # palm targets for the carried cube's bottom centre: over, then onto the tower top
            below = (np.append(target_xy(self.task, tc), 2 * tc.cube_base_half) if k == 0
                     else poses[0, :3] + np.array([0.0, 0.0, tc.cube_half]))
            over = below + np.array([0.0, 0.0, e.cube_over_height])
            place = below + np.array([0.0, 0.0, e.cube_place_height])
            phases += [
                Phase(f"transport{k + 1}", self._sdur(e.transport_time), over, self._via(lift, over, e.transport_arc),
                      yaw_end=0.0, track_object=True),
                Phase(f"lower{k + 1}", self._sdur(e.lower_time), place, track_object=True),
            ]
        phases += [
            Phase(f"release{k + 1}", self._sdur(e.release_time), hand_end=self.release_hand),
            Phase(f"retreat{k + 1}", self._sdur(e.retreat_time), None),
        ]
        return phases

    def _carried_bottom_offset(self) -> np.ndarray:
        """Palm position minus the carried object's bottom centre (the in-hand offset)."""
        k = self._cycle
        pose = self.env.object_poses()[k]
        half = rest_heights(self.task, self.config.task)[k]
        return self.env.palm_pose()[:3, 3] - (pose[:3] - np.array([0.0, 0.0, half]))

    def _begin(self, ph: Phase) -> None:
        self._start_palm = self._palm_cmd.copy()
        self._start_hand = self._hand_cmd.copy()
        self._start_yaw = self._yaw_cmd
        if ph.track_object:
            self._offset = self._carried_bottom_offset()
        if ph.name.startswith("retreat") and ph.palm_end is None:
            ph.palm_end = self._palm_cmd + np.array([0.0, 0.0, self.config.expert.retreat_height])

    def act(self) -> np.ndarray:
        """Advance one control step; the second cycle (then the hold) is planned when the first ends."""
        if self._cycle == 0 and self._k >= len(self.phases):
            self._cycle = 1
            self.phases += self._plan_cycle(1) + [Phase("hold", self.config.expert.hold_time)]
        return super().act()
