"""The object-blind reference (ours, beside every closed-loop table of §V): a scripted policy that replays one
demonstration's recorded actions and never looks at the scene.

Why: on the ball task every placement lies within about 100 mm of the placements' mean, and the reach criterion
(§IV-D: the palm within ``EvalConfig.reach_radius`` of the object in the first ``reach_window``) is wider than
that, so a policy that replays the centre demonstration's joint trajectory reaches the object in every trial.
A metric that such a policy already passes cannot show that a policy localises the object; the report prints
the reference beside the trained policies and says, per metric, whether it passes (``report.blind``).

* ``centre_demonstration(start_xy)``: which demonstration (pure, over arrays): the one whose first-frame object
  xy is nearest the centroid of all the task's demonstrated start positions, ties broken by episode order;
  ``centre_episode(paths)`` reads the start positions from the raw episode stores (``truth/objects``).
* ``replay_actions(path, fps, n_action)``: the chosen store's recorded ``robot/action`` (absolute joint targets),
  checked against the rollout's control rate and action size.
* ``BlindReplay(actions, n_action_steps)``: the policy callable of the closed loop (``rollout.run_trials``,
  ``lockstep.run_lockstep``). It indexes the demonstration by each trial's own step count since its reset, read
  from the trial's clock (the frame's ``time`` x the control rate, ``clock_builder``) rather than kept as state:
  trials in a lockstep batch start and finish at different ticks, and a stateless callable keeps every trial's
  index its own with no per-trial bookkeeping, so the loop may batch it (``per_sample_generators``; no ``reset``).
  After the demonstration's last action it holds that action.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from tacit_pipeline.episodes.format import FormatError, read_episode

STEP_KEY = "trial_step"  # the only policy input: the trial's control steps since its reset (clock_builder)


@dataclass(frozen=True)
class BlindReplayConfig:
    """The reference's identity in the trial store and the report (ours)."""

    policy: str = "blind_replay"  # the store key's policy name
    # the store key's training seed: the reference is not trained; 0 lies outside the training seeds (1, 2, 3), so
    # its entry never shares a cell with a trained policy and never enters the by-seed tables
    seed: int = 0
    label: str = "object-blind replay"  # its row / column in the report's tables
    # the trained policy whose closed-loop design (n_action_steps) the reference runs: the report's reference
    # policy, TACIT, so the reference's design record equals the one it sits beside
    design_policy: str = "tacit"


BLIND = BlindReplayConfig()


def centre_demonstration(start_xy) -> int:
    """Index of the demonstration whose start position is nearest the centroid of all start positions.

    ``start_xy`` is ``(E, 2)`` (first-frame object xy of each of E demonstrations) or ``(E, K, 2)`` (K objects: the
    joint configuration, compared as one 2K-vector). The centroid is the mean over all E; the distance is
    Euclidean; ties go to the first in episode order. This is the demonstration an object-blind replay should
    use (docs/evaluation.md, "The object-blind reference"): on average it starts closest to every evaluated
    placement, the strongest replay a policy blind to the object could choose, so a metric it passes (§IV-D reach
    on the ball task) cannot show localisation."""
    xy = np.asarray(start_xy, dtype=np.float64)
    if xy.ndim not in (2, 3) or xy.shape[0] < 1 or xy.shape[-1] != 2 or not np.all(np.isfinite(xy)):
        raise ValueError(f"blind replay: field 'start_xy': expected (E >= 1, 2) or (E, K, 2) finite, got "
                         f"{xy.shape}")
    flat = xy.reshape(len(xy), -1)
    d = np.linalg.norm(flat - flat.mean(axis=0), axis=1)
    return int(np.argmin(d))  # argmin returns the first of equal minima: episode order breaks ties


def _name(path) -> str:
    return Path(path).name.removesuffix(".zarr")


def start_positions(paths) -> np.ndarray:
    """``(E, K, 2)`` first-frame object xy of each raw episode store (``truth/objects`` row 0). A store without the
    simulator truth, or with another object count than the first, is a one-line FormatError."""
    out = []
    for p in paths:
        ep = read_episode(p, arrays={"truth/objects"})
        objects = ep.objects
        if objects is None or objects.ndim != 3 or objects.shape[0] < 1 or objects.shape[2] != 7:
            got = None if objects is None else objects.shape
            raise FormatError(f"episode {_name(p)}: array 'truth/objects': expected (T >= 1, K, 7) object poses "
                              f"(the blind replay picks its demonstration by the first-frame object xy), got {got}")
        if out and objects.shape[1] != out[0].shape[0]:
            raise FormatError(f"episode {_name(p)}: array 'truth/objects': expected {out[0].shape[0]} objects as "
                              f"the first episode, got {objects.shape[1]}")
        out.append(np.asarray(objects[0, :, :2], dtype=np.float64))
    if not out:
        raise ValueError("blind replay: field 'episodes': expected at least one raw episode store, got none")
    return np.stack(out)


def centre_episode(paths) -> Path:
    """The raw episode store of ``paths`` (in episode order) that ``centre_demonstration`` chooses."""
    paths = [Path(p) for p in paths]
    return paths[centre_demonstration(start_positions(paths))]


def replay_actions(path: str | os.PathLike, fps: float, n_action: int) -> np.ndarray:
    """The recorded ``robot/action`` of one raw episode store, ``(T, n_action)`` float64 absolute joint targets,
    at the rollout's control rate: an episode recorded at another rate than ``fps``, or with another action size,
    is a one-line FormatError (a replay at the wrong rate would run the trajectory faster or slower)."""
    ep = read_episode(path, arrays={"robot/action"})
    if abs(float(ep.fps) - float(fps)) > 1e-9:
        raise FormatError(f"episode {_name(path)}: attribute 'fps': expected the rollout's control rate {fps:g} Hz, "
                          f"got {ep.fps:g}")
    a = np.asarray(ep.action, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] != int(n_action) or not np.all(np.isfinite(a)):
        raise FormatError(f"episode {_name(path)}: array 'robot/action': expected (T >= 1, {n_action}) finite, "
                          f"got {a.shape}")
    return a


def clock_builder(fps: float):
    """``obs_builder(frame, calib)`` of the reference: the trial's control steps since its reset (the frame's
    ``time``, ``SimEnv.frame``: steps / fps, 0 at the reset), and nothing of the scene."""
    def build(frame: dict, calib: dict) -> dict:
        return {STEP_KEY: np.asarray(int(round(float(frame["time"]) * float(fps))), dtype=np.int64)}

    return build


class BlindReplay:
    """The object-blind policy: ``policy(obs_batch, generator=None) -> {"action": (B, horizon, D)}``, where trial
    b's chunk is the demonstration's actions from its own step ``obs_batch[STEP_KEY][b]`` on, the last action
    repeated past the end. Stateless (the step comes with the observation), so one instance serves a lockstep
    batch whose trials started at different ticks; it ignores the generators (nothing is sampled)."""

    per_sample_generators = True  # a batch may be planned together: no trial's output depends on another's

    def __init__(self, actions, n_action_steps: int, horizon: int | None = None):
        self.actions = np.asarray(actions, dtype=np.float64)
        if self.actions.ndim != 2 or len(self.actions) < 1:
            raise ValueError(f"blind replay: field 'actions': expected (T >= 1, D), got {self.actions.shape}")
        self.n_action_steps = int(n_action_steps)
        self.horizon = int(horizon if horizon is not None else n_action_steps)
        if not 1 <= self.n_action_steps <= self.horizon:
            raise ValueError(f"blind replay: field 'n_action_steps': expected 1..{self.horizon} (the chunk's "
                             f"horizon), got {self.n_action_steps}")

    def __call__(self, obs: dict, generator=None) -> dict:
        step = np.asarray(torch.as_tensor(obs[STEP_KEY]).reshape(-1).cpu().numpy(), dtype=np.int64)
        if np.any(step < 0):
            raise ValueError(f"blind replay: field '{STEP_KEY}': expected steps >= 0, got {step.min()}")
        idx = np.minimum(step[:, None] + np.arange(self.horizon)[None, :], len(self.actions) - 1)
        return {"action": torch.as_tensor(self.actions[idx], dtype=torch.float32)}

    def __repr__(self) -> str:
        return f"BlindReplay({len(self.actions)} actions, n_action_steps={self.n_action_steps})"
