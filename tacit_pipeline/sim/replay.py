"""Expert replay diagnostic (Paper §IV-B: the scripted experts' demonstrations).

A recorded simulated demonstration is replayed open loop: the env is reset to the
demonstration's placement and seed and its recorded actions are applied in order. If the
simulator is deterministic and the recording faithful, the replay reproduces the recorded
joints, palm, object and outcome; any gap locates a failure in the data chain (recording,
float32 storage of actions and state, reset) rather than in a policy.

Frame convention (``sim.expert.generate_demo``): frame t is the observation before action t,
so replayed frame t (the reset frame for t = 0, else the frame after action t - 1) is
compared with recorded frame t, t = 0..T-1. The replay applies all T actions; success is
the env's latched criterion after the last one, as the recording's ``attrs["success"]``.

Actions are stored as float32 while the expert drove the env with float64 targets, so a
replay is not bit-exact in general; ``ReplayResult`` reports how far it drifts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from tacit_pipeline.episodes.format import Episode
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.placements import placement_xy

# what a replay reads of a stored episode (no images: they do not enter the comparison)
REPLAY_ARRAYS = {"time", "robot/state", "robot/action", "robot/palm_pose", "truth/objects"}


@dataclass(frozen=True)
class ReplayResult:
    """Replayed vs recorded demonstration (units: rad, mm)."""

    episode_id: str
    task: str
    placement: int
    seed: int
    n_frames: int
    joint_error_max_rad: float  # max over frames and joints of |q_replay - q_recorded|
    joint_error_final_rad: float  # max over joints at the last recorded frame
    palm_error_max_mm: float  # max over frames of the palm-origin distance
    palm_error_final_mm: float
    object_error_final_mm: float  # object position at the last recorded frame
    recorded_success: bool
    replayed_success: bool
    joint_error: np.ndarray  # (T,) per-frame max over joints (rad)
    palm_error_mm: np.ndarray  # (T,) per-frame palm distance (mm)
    object_error_mm: np.ndarray  # (T,) per-frame object-position distance (mm)

    @property
    def outcome_matches(self) -> bool:
        return self.recorded_success == self.replayed_success

    def row(self) -> dict:
        """The scalar fields (a table row)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("joint_error", "palm_error_mm", "object_error_mm")
        } | {"outcome_matches": self.outcome_matches}


def replay_config(
    ep: Episode, config: SimConfig | None = None, image_shape: tuple[int, int] | None = None
) -> SimConfig:
    """The simulator config of a replay: ``config`` if given, else ``SimConfig()`` with the
    camera resolution of the recording (``image_shape`` (H, W), else the shape of
    ``ep.depth`` when it was read). Either way the start-pose jitter is the recording's
    (attribute ``start_arm_jitter``): with the seed it decides the reset pose. The camera does
    not enter the physics; matching it keeps replayed frames, and the clouds a policy sees, the
    recording's."""
    jitter = float(ep.attrs.get("start_arm_jitter", 0.0))
    if config is not None:
        return dataclasses.replace(config, start_arm_jitter=jitter)
    cfg = SimConfig(start_arm_jitter=jitter)
    if image_shape is None and ep.depth.ndim == 3 and ep.depth.shape[0] > 0:
        image_shape = ep.depth.shape[1:]
    if image_shape is not None:
        cfg.camera = dataclasses.replace(cfg.camera, width=int(image_shape[1]), height=int(image_shape[0]))
    return cfg


def reset_target(ep: Episode, xy=None):
    """What ``SimEnv.reset`` needs to put the object where the recording began: the placement
    index, or the explicit ``xy`` of a held-out placement (recorded as placement -1), in the
    task's shape: (2,) for ball and peg, (2, 2) for the pair tasks and peg_grid (a ``HELDOUT`` row)."""
    if xy is not None:
        return placement_xy(ep.task, np.asarray(xy, dtype=np.float64))
    if ep.placement < 0:
        raise ValueError(
            f"episode {ep.episode_id}: field 'placement': expected a region index >= 0 "
            f"(held-out placement -1: pass its xy), got {ep.placement}"
        )
    return int(ep.placement)


def episode_seed(ep: Episode) -> int:
    """The reset seed of a simulated demonstration (``attrs["seed"]``)."""
    if ep.source != "sim" or "seed" not in ep.attrs:
        raise ValueError(
            f"episode {ep.episode_id}: attribute 'seed': expected a simulated episode with its reset seed, "
            f"got source {ep.source!r} and attrs {sorted(ep.attrs)}"
        )
    return int(ep.attrs["seed"])


def replay_episode(ep: Episode, config: SimConfig | None = None, xy=None) -> ReplayResult:
    """Reset a ``SimEnv`` to the demonstration's placement and seed, apply its recorded
    actions open loop and compare with the recording (see the module docstring)."""
    from tacit_pipeline.sim.env import SimEnv

    seed = episode_seed(ep)
    target = reset_target(ep, xy)
    T = ep.n_frames
    if ep.action.shape[0] != T or ep.state.shape[0] != T or ep.objects is None:
        raise ValueError(
            f"episode {ep.episode_id}: fields 'robot/action'/'robot/state'/'truth/objects': expected "
            f"{T} frames each, got {ep.action.shape[0]}/{ep.state.shape[0]}/"
            f"{None if ep.objects is None else ep.objects.shape[0]}"
        )
    env = SimEnv(ep.task, replay_config(ep, config))
    frame = env.reset(target, seed)
    q, palm, obj = [], [], []
    for t in range(T):
        q.append(frame["robot/state"])
        palm.append(frame["robot/palm_pose"][0, :3, 3])
        obj.append(frame["truth/objects"][0, :3])
        frame = env.step(np.asarray(ep.action[t], dtype=np.float64))
    q, palm, obj = np.stack(q), np.stack(palm), np.stack(obj)
    joint_error = np.abs(q.astype(np.float64) - np.asarray(ep.state, np.float64)).max(axis=1)
    palm_mm = 1e3 * np.linalg.norm(palm - np.asarray(ep.palm_pose, np.float64)[:, 0, :3, 3], axis=1)
    obj_mm = 1e3 * np.linalg.norm(obj - np.asarray(ep.objects, np.float64)[:, 0, :3], axis=1)
    return ReplayResult(
        episode_id=ep.episode_id,
        task=ep.task,
        placement=int(ep.placement),
        seed=seed,
        n_frames=T,
        joint_error_max_rad=float(joint_error.max()),
        joint_error_final_rad=float(joint_error[-1]),
        palm_error_max_mm=float(palm_mm.max()),
        palm_error_final_mm=float(palm_mm[-1]),
        object_error_final_mm=float(obj_mm[-1]),
        recorded_success=bool(ep.attrs.get("success", False)),
        replayed_success=bool(env.success()),
        joint_error=joint_error,
        palm_error_mm=palm_mm,
        object_error_mm=obj_mm,
    )


def small_camera(config: SimConfig | None = None, width: int = 64, height: int = 36) -> SimConfig:
    """A config whose camera renders at ``width`` x ``height`` (a cheap replay: the camera
    does not enter the physics)."""
    cfg = dataclasses.replace(config) if config is not None else SimConfig()
    cfg.camera = dataclasses.replace(cfg.camera, width=int(width), height=int(height))
    return cfg
