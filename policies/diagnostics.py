"""Diagnostics of a trained checkpoint on recorded demonstrations.

``demo_start_diagnostic`` runs a checkpoint closed loop from exactly a recorded simulated
demonstration's initial state (``tacit_pipeline.evaluation.demo_start``); the policy sees
what every evaluation trial gives it, ``observation_from_frame`` of each simulator frame.
One call per (checkpoint, episode), for an asset to record.
"""

from __future__ import annotations

import os


def demo_start_diagnostic(
    checkpoint_path: str | os.PathLike,
    episode_path: str | os.PathLike,
    config=None,
    observation=None,
    sim=None,
    use_ema: bool = True,
    device: str = "cpu",
    meta: dict | None = None,
):
    """Closed loop of ``checkpoint_path``'s policy from ``episode_path``'s initial state.

    ``config``: ``demo_start.DemoStartConfig`` (threshold, report times, horizon, control
    loop); ``observation``: ``labels.observation.ObservationConfig`` (default: the one stored
    in the checkpoint, i.e. the training set's); ``sim``: ``sim.config.SimConfig`` (default:
    the recording's camera resolution and start-pose jitter, ``sim.replay.replay_config``).
    Returns a ``demo_start.DemoStartResult`` (``plot_demo_start`` draws it).
    """
    import numpy as np
    import zarr

    from tacit_pipeline.episodes.format import read_episode
    from tacit_pipeline.evaluation.demo_start import DemoStartConfig, run_from_demo_start
    from tacit_pipeline.labels.observation import ObservationConfig
    from tacit_pipeline.sim.env import SimEnv
    from tacit_pipeline.sim.replay import replay_config

    from .closed_loop import observation_builder
    from .train import load_policy

    ep = read_episode(episode_path, arrays={"time", "robot/palm_pose", "robot/state", "robot/action", "truth/objects"})
    image_shape = tuple(zarr.open_group(str(episode_path), mode="r")["camera/depth"].shape[1:])
    policy = load_policy(checkpoint_path, use_ema=use_ema, device=device)
    env = SimEnv(ep.task, replay_config(ep, sim, image_shape))
    if not np.allclose(env.calibration()["intrinsics"], ep.intrinsics):
        raise ValueError(
            f"episode {ep.episode_id}: field 'camera/intrinsics': expected the simulator camera's "
            f"{env.calibration()['intrinsics'].tolist()}, got {np.asarray(ep.intrinsics).tolist()}"
        )
    if observation is None:
        import torch

        from tacit_pipeline.labels.observation import config_from_record

        record = torch.load(checkpoint_path, map_location="cpu", weights_only=False).get("observation")
        observation = config_from_record(record) if record is not None else ObservationConfig()
    obs_builder = observation_builder(observation, policy.config.oracle_object)
    return run_from_demo_start(
        env, policy.predict_action, obs_builder, ep, config or DemoStartConfig(), dict(meta or {}, policy=policy.name)
    )
