"""Label assets (paper §III-A, §IV-C): the label chain per episode, coverage, training set."""
import json
from pathlib import Path

import dagster as dg
import pandas as pd

from tacit_pipeline.common.atomic import atomic_write_bytes
from tacit_pipeline.common.integrity import store_digest
from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.episodes.validate import gate_episodes
from tacit_pipeline.labels.coverage import CoverageConfig, label_coverage
from tacit_pipeline.labels.observation import (
    balance_contact_budget,
    record_difference,
)
from tacit_pipeline.labels.plots import best_target_frame, plot_area_events, plot_target_overlay
from tacit_pipeline.labels.training_set import (
    read_labels_attrs,
    read_labels_store,
    read_object_truth,
    read_observation_record,
    write_labels_store,
    write_training_set,
)

from .episodes import (
    episode_fault_line,
    episode_name,
    episode_set,
    label_episode,
    observation_config,
    stored_labels,
)
from .plots import figure_markdown
from .raw import faults_summary, read_raw_manifest
from .resources import TacitSettings, write_json_atomic


def coverage_config(settings: TacitSettings, task: str) -> CoverageConfig:
    """Coverage counts with the η the label store was built with (its recorded observation config)."""
    record = read_observation_record(labels_path(settings, task))
    return CoverageConfig() if record is None else CoverageConfig(eta=record["config"]["labels"]["eta"])


def labels_path(settings: TacitSettings, task: str) -> Path:
    return settings.layout().labels(task)


def training_set_path(settings: TacitSettings, task: str) -> Path:
    return settings.layout().training_set(task)


def bad_episodes_path(settings: TacitSettings, task: str) -> Path:
    return settings.layout().bad_episodes(task)


def labels_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "labels"], deps=[dg.AssetKey([task, "raw_demonstrations"]),
                                          dg.AssetKey([task, "episode_labels"])], group_name=task, kinds={"zarr"},
              description="TACIT label chain of every episode (§III-A): clouds, tactile points, contact areas, "
                          "events, onset centroids, supervised masks, aligned targets, TACIT-contact targets.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        cfg = observation_config(settings, task)
        m = read_raw_manifest(settings, task)
        skip = settings.skip_bad_episodes
        if m["rejected"] and not skip:
            raise ValueError(faults_summary(task, "raw_demonstrations rejected episodes (fix them, or set "
                                            "skip_bad_episodes)", m["rejected"],
                                            len(m["episodes"]) + len(m["rejected"])))
        # the raw manifest's episodes plus those the sensor registered since (assets/episodes.py)
        episodes = episode_set(context.instance, settings, task, m["episodes"])
        # the gate again: the stores may have changed since the raw asset ran
        gate = gate_episodes(episodes, task)
        if gate.rejected and not skip:
            raise ValueError(faults_summary(task, "validation", gate.rejected, len(episodes)))
        bad = [f for faults in {**m["rejected"], **gate.rejected}.values() for f in faults]
        for line in bad:
            context.log.warning(f"skipped: {line}")
        labelled, record, first = [], None, None  # (path, labels); the observation record of the set, its episode
        reused = []
        for i, p in enumerate(gate.passed):
            name = episode_name(p)
            try:
                lb, how = stored_labels(settings, task, Path(p), store_digest(p))
                if lb is None:  # the single-run path: labelled here, in memory, as its partition would be
                    context.log.info(f"{task}: {name}: {how}: labelling it in this run")
                    lb, rec = label_episode(settings, task, Path(p))
                else:
                    reused.append(name)
                    rec = read_labels_attrs(settings.layout().episode_labels(task, name))["observation"]
                if record is None:
                    record, first = rec, name
                elif (diff := record_difference(record, rec)) is not None:
                    raise ValueError(f"episode {name}: observation record: expected that of episode {first}, got "
                                     f"another ({diff}; stored: {first}, given: {name}); one crop box per set: set "
                                     "settings.crop_min/crop_max")
            except Exception as exc:  # noqa: BLE001 - any per-episode failure is named, then raised or skipped
                line = episode_fault_line(name, exc)
                if not skip:
                    raise ValueError(line) from exc
                bad.append(line)
                context.log.warning(f"skipped: {line}")
                continue
            labelled.append((p, lb))
            context.log.info(f"{task}: labels {i + 1}/{len(gate.passed)} {lb.episode_id}: {lb.n_events} events, "
                             f"{int(lb.tacit_mask.sum())}/{lb.n_frames} supervised frames")
        if not labelled:
            raise ValueError(f"task {task}: no episode yielded labels ({len(bad)} bad): " + "; ".join(bad[:3]))
        labels = [lb for _, lb in labelled]
        source_of = {lb.episode_id: p for p, lb in labelled}
        unsupervised = [f"episode {lb.episode_id}: no supervised frame (no contact event): it adds no attention "
                        "supervision" for lb in labels if not lb.tacit_mask.any()]
        for w in unsupervised:
            context.log.warning(w)
        labels = balance_contact_budget(labels, cfg)
        write_labels_store(labels_path(settings, task), labels, observation=record)
        write_json_atomic(bad_episodes_path(settings, task), {"bad": bad, "warnings": unsupervised})
        cov = label_coverage(labels, CoverageConfig(eta=cfg.labels.eta))
        # figures on the first episode with an event (else the first)
        lb = next((x for x in labels if x.n_events), labels[0])
        md = {
            "episodes": len(labels),
            "reused_partitions": len(reused),
            "labelled_in_this_run": len(labels) - len(reused),
            "skipped_episodes": len(bad),
            "episodes_without_supervision": dg.MetadataValue.md("\n".join(f"- {w}" for w in unsupervised) or "none"),
            "events": int(sum(x.n_events for x in labels)),
            "frames": int(sum(x.n_frames for x in labels)),
            "supervised_frames": int(sum(int(x.tacit_mask.sum()) for x in labels)),
            "contact_frames": int(sum(int(x.contact_mask.sum()) for x in labels)),
            "coverage": dg.MetadataValue.md(cov.to_markdown()),
            "area_events_plot": figure_markdown(plot_area_events(lb, cfg.events), f"ã_t and events, {lb.episode_id}"),
            "path": dg.MetadataValue.path(str(labels_path(settings, task))),
        }
        frame = best_target_frame(lb)
        if frame is not None:
            ep = fmt.read_episode(source_of[lb.episode_id], arrays={"camera/rgb"})
            fig = plot_target_overlay(ep.rgb[frame], ep.intrinsics, ep.extrinsic, lb, frame)
            md["target_overlay"] = figure_markdown(fig, "Gaussian target on RGB (Fig. 1)")
        return dg.MaterializeResult(metadata=md)

    return _asset


def labels_check(task: str) -> dg.AssetChecksDefinition:
    @dg.asset_check(asset=dg.AssetKey([task, "labels"]), name="no_bad_episodes",
                    description="Lists episodes skipped as malformed (settings.skip_bad_episodes); fails if any.")
    def _check(settings: TacitSettings) -> dg.AssetCheckResult:
        record = json.loads(bad_episodes_path(settings, task).read_text())
        bad, warnings = record["bad"], record.get("warnings", [])
        summary = f"task {task}: {len(bad)} episodes skipped" if bad else f"task {task}: no episode skipped"
        return dg.AssetCheckResult(passed=not bad, description="\n".join([summary] + bad + warnings),
                                   metadata={"bad_episodes": len(bad),
                                             "list": dg.MetadataValue.md("\n".join(f"- {b}" for b in bad) or "none"),
                                             "warnings": dg.MetadataValue.md(
                                                 "\n".join(f"- {w}" for w in warnings) or "none")})

    return _check


def coverage_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "label_coverage"], deps=[dg.AssetKey([task, "labels"])], group_name=task, kinds={"csv"},
              description="Label coverage as §IV-C reports it, for TACIT and TACIT-contact.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        labels = read_labels_store(labels_path(settings, task))
        cov = label_coverage(labels, coverage_config(settings, task))
        cov.insert(0, "task", task)
        out = settings.layout().label_coverage(task)
        atomic_write_bytes(out, cov.to_csv(index_label="variant").encode())
        per_demo = pd.DataFrame([{"episode": x.episode_id, "events": x.n_events, "frames": x.n_frames,
                                  "tacit_frames": int(x.tacit_mask.sum()), "contact_frames": int(x.contact_mask.sum()),
                                  "low_peak": int(x.low_peak_count.sum())} for x in labels])
        t = cov.loc["tacit"]
        return dg.MaterializeResult(metadata={
            "events_per_demo": float(t.events_per_demo), "retained_percent": float(t.retained_percent),
            "demos_covered": int(t.demos_covered), "low_peak_frames": int(t.low_peak_frames),
            "coverage": dg.MetadataValue.md(cov.to_markdown()),
            "per_demonstration": dg.MetadataValue.md(per_demo.to_markdown(index=False)),
            "path": dg.MetadataValue.path(str(out)),
        })

    return _asset


def training_set_asset(task: str) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "training_set"], deps=[dg.AssetKey([task, "labels"])], group_name=task, kinds={"zarr"},
              description="Policy clouds, state, action, targets and masks in the DP3 replay-buffer layout.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        labels = read_labels_store(labels_path(settings, task))
        # the stores of the episode set the labels asset read (the manifest's plus the sensor's)
        episodes = episode_set(context.instance, settings, task, read_raw_manifest(settings, task)["episodes"])
        truth = read_object_truth(episodes, [lb.episode_id for lb in labels])
        path = write_training_set(training_set_path(settings, task), labels,
                                  meta={"source_labels": str(labels_path(settings, task))},
                                  observation=read_observation_record(labels_path(settings, task)),
                                  object_positions=truth)
        import zarr

        g = zarr.open_group(str(path), mode="r")
        shapes = {k: str(tuple(g["data"][k].shape)) for k in g["data"].array_keys()}
        return dg.MaterializeResult(metadata={
            "episodes": len(labels), "frames": int(g["meta/episode_ends"][-1]),
            "arrays": dg.MetadataValue.md(pd.Series(shapes, name="shape").to_frame().to_markdown()),
            "path": dg.MetadataValue.path(str(path)),
        })

    return _asset

