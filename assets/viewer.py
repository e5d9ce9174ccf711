"""The episode viewer asset: one labelled episode as a Rerun recording (``.rrd``).

``<task>/episode_view`` writes ``tacit_pipeline.viz.rerun_episode``'s recording of the first
labelled episode (or the one named in its run config) to ``<root>/<task>/views/<episode>.rrd``;
its metadata gives the path, the entities and the command that opens it (``rerun <path>``).

Attention weights. The asset depends on the labels only, so it can run right after them. When a
trained checkpoint of ``attention_policy`` / ``attention_seed`` (run config; default TACIT, seed 1,
the partition ``make run`` trains) exists under the current profile, its attention weights over
the camera cloud are added, and the metadata names the checkpoint and its step; otherwise, or
when that checkpoint was trained on clouds built otherwise than these labels, the recording has
none and the metadata says why. Re-materialise it after training to see the attention.
"""

from pathlib import Path

import dagster as dg
import numpy as np

from policies.checkpoint import CHECKPOINT_NAME
from policies.view import checkpoint_attention
from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.observation import config_from_record
from tacit_pipeline.labels.training_set import read_labels_store, read_observation_record
from tacit_pipeline.viz.rerun_episode import ViewConfig, write_episode_recording

from .resources import TacitSettings
from .training import checkpoint_dir


class EpisodeViewConfig(dg.Config):
    episode: str = ""  # episode id; "": the first episode of the label store
    attention_policy: str = "tacit"  # whose checkpoint gives the attention weights; "": none
    attention_seed: int = 1
    stride: int = 1  # 3-D entities every stride-th frame (time series and events: every frame)
    rgb: bool = True  # the RGB frames on the camera's image plane


def episode_view_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "episode_view"], deps=[dg.AssetKey([task, "labels"])], group_name=task, kinds={"rerun"},
              description="A Rerun recording (.rrd) of one labelled episode in 3-D: world-frame camera cloud, taxels "
                          "by force, fingertip frames, camera frustum, contact area and events, Gaussian targets and "
                          "a trained TACIT's attention weights when its checkpoint exists. Open with `rerun <path>`.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings,
               config: EpisodeViewConfig) -> dg.MaterializeResult:
        store = settings.layout().labels(task)
        labels = read_labels_store(store)
        if not labels:
            raise ValueError(f"task {task}: label store {store}: expected at least one episode")
        wanted = config.episode or labels[0].episode_id
        lb = next((x for x in labels if x.episode_id == wanted), None)
        if lb is None:
            raise ValueError(f"task {task}: run config 'episode' {wanted!r}: expected one of the label store's "
                             f"episodes ({', '.join(x.episode_id for x in labels[:5])}, ...)")
        by_id = {Path(p).name.removesuffix(".zarr"): Path(p) for p in settings.raw_episode_paths(task)}
        if wanted not in by_id:
            raise ValueError(f"task {task}: episode {wanted}: expected it in the raw manifest (re-materialise "
                             f"{task}/raw_demonstrations and {task}/labels)")
        ep = fmt.read_episode(by_id[wanted])
        record = read_observation_record(store)
        view = ViewConfig(stride=config.stride, rgb=config.rgb).validate()
        frames = np.arange(0, lb.n_frames, view.stride)

        attention, attention_note = None, "none: attention_policy is empty"
        if config.attention_policy:
            ckpt = checkpoint_dir(settings, task, config.attention_policy, config.attention_seed) / CHECKPOINT_NAME
            if not ckpt.exists():
                attention_note = (f"none: no checkpoint at {ckpt} (materialise {task}/policy partition "
                                  f"{config.attention_policy}|{config.attention_seed}, then this asset again)")
            else:
                try:
                    attention = checkpoint_attention(ckpt, ep, lb, frames, record)
                    attention_note = attention.source
                except ValueError as exc:
                    attention_note = f"none: {exc}"
                    context.log.warning(f"{task}/episode_view: no attention weights: {exc}")

        events = config_from_record(record).events if record is not None else None
        out = write_episode_recording(ep, lb, settings.layout().episode_view(task, wanted), attention=attention,
                                      config=view, events=events)
        context.log.info(f"{task}: wrote {out.path} ({out.n_bytes / 1e6:.1f} MB); open it with: {out.open_command()}")
        return dg.MaterializeResult(metadata={
            "path": dg.MetadataValue.path(str(out.path)),
            "open_with": dg.MetadataValue.md(f"`rerun {out.path.resolve()}`"),
            "episode": wanted,
            "frames": lb.n_frames,
            "frames_in_3d": len(out.frames),
            "events": lb.n_events,
            "size_mb": round(out.n_bytes / 1e6, 2),
            "attention": attention_note,
            "entities": dg.MetadataValue.md("\n".join(f"- `{e}`" for e in out.entities)),
        })

    return _asset

