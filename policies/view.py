"""``tacit-view``: one episode as a Rerun recording, with a trained policy's attention.

``tacit-view EPISODE.zarr OUT.rrd [--checkpoint CKPT] [--labels LABELS.zarr] [--stride N] [--no-rgb]``
writes ``tacit_pipeline.viz.rerun_episode``'s recording of the episode and prints the command
that opens it. The labels come from ``--labels`` (a label store holding the episode) or are
built here with the label chain: with the observation config stored in ``--checkpoint`` when
one is given (so the attention weights are over the clouds the policy was trained on), else
the defaults with the episode's workspace box. ``--checkpoint`` (a policy with an attention head)
adds its attention weights over the camera cloud of every logged frame (``episode_attention``).

This lives beside the policies, not in ``tacit_pipeline``: the library never imports them.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.observation import (
    EpisodeLabels,
    ObservationConfig,
    config_from_record,
    episode_labels,
    record_difference,
)
from tacit_pipeline.labels.training_set import read_labels_store, read_observation_record
from tacit_pipeline.viz.rerun_episode import AttentionWeights, ViewConfig, write_episode_recording

from .checkpoint import CHECKPOINT_FORMAT
from .policy import VisuotactileDiffusionPolicy
from .train import load_policy

ATTENTION_BATCH = 64  # frames per encoder forward


def checkpoint_summary(checkpoint_path: str | os.PathLike) -> dict:
    """``{"policy", "step", "observation"}`` of a policy checkpoint (its observation record may be None)."""
    path = Path(checkpoint_path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a missing, truncated or foreign file
        raise ValueError(f"checkpoint {path}: expected a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint {path}: field 'format': expected {CHECKPOINT_FORMAT!r}")
    return {"policy": ck.get("identity", {}).get("policy_name", ck["policy_config"].get("name")),
            "step": int(ck["step"]), "observation": ck.get("observation")}


def episode_attention(policy: VisuotactileDiffusionPolicy, labels: EpisodeLabels, frames, source: str,
                      object_positions: np.ndarray | None = None) -> AttentionWeights:
    """The policy's attention weights over the camera cloud of ``labels`` at ``frames``.

    The observation of frame t is the label chain's (``point_cloud[t]``, ``agent_pos[t]``), the
    same arrays the training set holds. ``object_positions`` (T, 3), simulator truth, is needed
    only by the oracle diagnostic policy.
    """
    c = policy.config
    frames = np.asarray(frames, dtype=np.int64)
    where = f"policy {c.name}, episode {labels.episode_id}"
    if c.cloud_key != "point_cloud" or not c.use_attention:
        raise ValueError(f"{where}: attention weights: expected a policy with an attention head over the "
                         f"six-channel cloud (tacit, tacit_contact, a2_5_attention_unsupervised)")
    n_camera = labels.camera_points.shape[1]
    if c.n_camera != n_camera or c.n_points != labels.point_cloud.shape[1] or c.arms != labels.arms:
        raise ValueError(f"{where}: labels: expected clouds of {c.n_camera} camera + {c.n_points - c.n_camera} "
                         f"tactile points and {c.arms} hands (the checkpoint's), got {n_camera} + "
                         f"{labels.point_cloud.shape[1] - n_camera} and {labels.arms}")
    if c.oracle_object and object_positions is None:
        raise ValueError(f"{where}: the oracle policy needs the simulator's object positions (truth/objects)")
    out = []
    for lo in range(0, len(frames), ATTENTION_BATCH):
        f = frames[lo:lo + ATTENTION_BATCH]
        obs = {"point_cloud": labels.point_cloud[f], "agent_pos": labels.agent_pos[f]}
        if c.oracle_object:
            obs["object_position"] = np.asarray(object_positions, dtype=np.float32)[f]
        out.append(policy.attention_weights(obs).cpu().numpy())
    weights = np.concatenate(out) if out else np.zeros((0, labels.arms, n_camera), np.float32)
    return AttentionWeights(frames=frames, weights=weights, source=source)


def checkpoint_attention(checkpoint_path: str | os.PathLike, ep: fmt.Episode, labels: EpisodeLabels,
                         frames, label_record: dict | None = None) -> AttentionWeights:
    """``episode_attention`` of the checkpoint's (EMA) policy. ``label_record``, the observation record
    the labels were built with, must agree with the checkpoint's (one line naming the field otherwise)."""
    info = checkpoint_summary(checkpoint_path)
    if label_record is not None and info["observation"] is not None:
        diff = record_difference(info["observation"], label_record)
        if diff is not None:
            raise ValueError(f"checkpoint {checkpoint_path}: observation config differs from the labels': {diff}")
    policy = load_policy(checkpoint_path)
    objects = None
    if ep.objects is not None and len(ep.objects):
        objects = np.asarray(ep.objects[:, 0, :3], dtype=np.float32)
    source = f"{info['policy']} checkpoint {checkpoint_path} (step {info['step']}, EMA weights)"
    return episode_attention(policy, labels, frames, source, objects)


def _labels_from_store(store: Path, episode_id: str) -> tuple[EpisodeLabels, dict | None]:
    for lb in read_labels_store(store):
        if lb.episode_id == episode_id:
            return lb, read_observation_record(store)
    raise ValueError(f"label store {store}: expected episode {episode_id!r} in it")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tacit-view", description="Write a Rerun recording (.rrd) of one TACIT episode: "
                                 "world-frame cloud, taxels by force, fingertip frames, camera frustum, contact area "
                                 "and events, Gaussian targets and, with --checkpoint, attention weights.")
    ap.add_argument("episode", type=Path, help="an <episode>.zarr store (docs/data-format.md)")
    ap.add_argument("out", type=Path, help="the .rrd file to write")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="a trained policy with an attention head (e.g. .../tacit/seed1/checkpoint.pt): adds its "
                         "attention weights")
    ap.add_argument("--labels", type=Path, default=None,
                    help="a label store holding the episode (default: run the label chain here)")
    ap.add_argument("--stride", type=int, default=1, help="log the 3-D entities every N-th frame (default 1)")
    ap.add_argument("--no-rgb", action="store_true", help="leave the RGB frames out (smaller file)")
    args = ap.parse_args(argv)
    try:
        ep = fmt.read_episode(args.episode)
        info = checkpoint_summary(args.checkpoint) if args.checkpoint is not None else None
        if args.labels is not None:
            labels, record = _labels_from_store(args.labels, ep.episode_id)
            obs_cfg = config_from_record(record) if record is not None else ObservationConfig()
        else:
            record = info["observation"] if info is not None else None
            obs_cfg = config_from_record(record) if record is not None else ObservationConfig()
            labels = episode_labels(ep, obs_cfg)
        cfg = ViewConfig(stride=args.stride, rgb=not args.no_rgb).validate()
        attention = None
        if args.checkpoint is not None:
            frames = np.arange(0, labels.n_frames, cfg.stride)
            attention = checkpoint_attention(args.checkpoint, ep, labels, frames, record)
        result = write_episode_recording(ep, labels, args.out, attention=attention, config=cfg,
                                         events=obs_cfg.events)
    except (ValueError, OSError, ImportError) as exc:
        print(f"tacit-view: {(str(exc).strip().splitlines() or [type(exc).__name__])[0]}", file=sys.stderr)
        return 2
    att = f", attention on {len(result.attention_frames)}" if attention is not None else ""
    print(f"wrote {result.path} ({result.n_bytes / 1e6:.1f} MB, {len(result.entities)} entities, "
          f"{len(result.frames)} frames in 3-D{att})")
    print(f"open it with: {result.open_command()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
