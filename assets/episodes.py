"""Per-episode partitions: each episode of a task is a dynamic partition.

- ``<task>_episodes`` (a ``DynamicPartitionsDefinition``) holds one key per episode store name.
  ``<task>/raw_demonstrations`` sets it to the episodes that passed its gate (the simulator's
  set, or the recorded directory's listing); the sensor ``<task>_new_recorded_episodes`` adds
  every store that appears in ``settings.recorded_dirs[task]`` afterwards and requests the label
  run of that partition alone.
- ``<task>/episode_labels`` is the label chain of one episode (§III-A) in its own store
  (``DataLayout.episode_labels``), with the content fingerprint of the raw store it was built
  from and its observation record. ``BackfillPolicy.single_run``: a backfill of every partition
  (``make run``: ``--partition-range first...last``) is one run.
- ``<task>/labels`` (assets/labels.py) gathers the episodes of the task: it reuses each
  partition whose fingerprint and observation record still match, and labels the others in
  memory, so the training set and coverage are those of a from-scratch run.

The episode set of the task is the last raw manifest's episodes plus those the sensor has
registered since, sorted by name (``episode_set``).
"""
import dataclasses
import functools
import warnings
from pathlib import Path

import dagster as dg
import pandas as pd

from tacit_pipeline.common.integrity import store_digest
from tacit_pipeline.common.tasks import task_spec
from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.episodes.validate import gate_episodes
from tacit_pipeline.labels.observation import (
    EpisodeLabels,
    ObservationConfig,
    episode_calibration,
    episode_labels,
    observation_record,
    record_difference,
    with_calibration_workspace,
)
from tacit_pipeline.labels.plots import plot_area_events
from tacit_pipeline.labels.training_set import read_labels_attrs, read_labels_store, write_labels_store

from .plots import figure_markdown
from .resources import TacitSettings


@functools.cache
def episode_partitions(task: str) -> dg.DynamicPartitionsDefinition:
    """The dynamic partitions ``<task>_episodes`` of ``task``'s episodes (one definition per task)."""
    return dg.DynamicPartitionsDefinition(name=f"{task}_episodes")


SENSOR_INTERVAL_S = 30  # how often the sensor lists a recorded directory


def observation_config(settings: TacitSettings, task: str) -> ObservationConfig:
    """Label-chain config of ``task`` in this run (θ_on: the settings' override, else the task's default;
    an explicit crop from settings; everything else the documented defaults (docs/method.md); crop None: each
    episode's workspace box; A1's camera-only cloud: the policy config's points for the task's arms, 1,500 or,
    for the two-arm handover, 2,400)."""
    from policies.config import policy_config

    cfg = ObservationConfig()
    crop = {} if settings.crop_min is None or settings.crop_max is None else \
        {"crop_min": tuple(settings.crop_min), "crop_max": tuple(settings.crop_max)}
    n_dp3 = policy_config("a1_dp3", arms=task_spec(task).arms).n_points
    return dataclasses.replace(cfg, events=dataclasses.replace(cfg.events, theta_on=settings.task_theta_on(task)),
                               cloud=dataclasses.replace(cfg.cloud, n_dp3=n_dp3, **crop))


def episode_fault_line(name: str, exc: BaseException) -> str:
    """One line naming the episode for any exception of the label chain (its own ValueErrors
    already name episode and field; anything else is an internal error of that episode)."""
    text = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, ValueError) and text.startswith(f"episode {name}"):
        return text
    return f"episode {name}: label chain: expected labels, got {type(exc).__name__}: {text}"


def source_dir(settings: TacitSettings, task: str) -> Path:
    """Where the episode stores of ``task`` live, in the raw asset's order of sources: its recorded
    directory, else its LeRobot import, else the simulator's."""
    recorded = settings.recorded_dirs.get(task)
    if recorded:
        return Path(recorded)
    if settings.lerobot_dirs.get(task):
        return settings.layout().lerobot_import_dir(task)
    return settings.sim_raw_dir(task)


def episode_name(path: str | Path) -> str:
    return Path(path).name.removesuffix(".zarr")


def registered_episodes(instance: dg.DagsterInstance, task: str) -> list[str]:
    return list(instance.get_dynamic_partitions(episode_partitions(task).name))


def sync_registry(instance: dg.DagsterInstance, task: str, names: list[str]) -> tuple[list[str], list[str]]:
    """Make the partitions of ``task`` exactly ``names`` (the raw asset's passed episodes);
    returns (added, removed). Label stores of removed partitions stay on disk."""
    known = registered_episodes(instance, task)
    added = [n for n in names if n not in known]
    removed = [n for n in known if n not in set(names)]
    part = episode_partitions(task).name
    if added:
        instance.add_dynamic_partitions(part, added)
    for n in removed:
        instance.delete_dynamic_partition(part, n)
    return added, removed


def episode_set(instance: dg.DagsterInstance, settings: TacitSettings, task: str, manifest: list) -> list[Path]:
    """The episode stores of ``task``: the raw manifest's plus any partition registered since (the
    sensor's), sorted by name, so an incremental set is ordered as a from-scratch listing."""
    by_name = {episode_name(p): Path(p) for p in manifest}
    for name in registered_episodes(instance, task):
        by_name.setdefault(name, fmt.episode_path(source_dir(settings, task), name))
    return [by_name[n] for n in sorted(by_name)]


def label_episode(settings: TacitSettings, task: str, path: Path) -> tuple[EpisodeLabels, dict]:
    """The label chain of one episode store with the run's config and the episode's own crop
    box (settings' crop, else its calibration workspace); returns (labels, observation record)."""
    ep = fmt.read_episode(path)
    calib = episode_calibration(ep)
    cfg = with_calibration_workspace(observation_config(settings, task), calib, ep.episode_id)
    return episode_labels(ep, cfg), observation_record(cfg, calib)


def expected_record(settings: TacitSettings, task: str, path: Path) -> dict:
    """The observation record ``label_episode`` would store for ``path`` (calibration only read)."""
    ep = fmt.read_episode(path, arrays=set())
    calib = episode_calibration(ep)
    cfg = with_calibration_workspace(observation_config(settings, task), calib, ep.episode_id)
    return observation_record(cfg, calib)


def stored_labels(settings: TacitSettings, task: str, path: Path, digest: str) -> "tuple[EpisodeLabels | None, str]":
    """The partition's labels of ``path`` when they were built from these bytes with this config;
    else (None, why not)."""
    store = settings.layout().episode_labels(task, episode_name(path))
    if not store.exists():
        return None, "its partition is not materialised"
    attrs = read_labels_attrs(store)
    if attrs.get("source_digest") != digest:
        return None, "its partition was built from other bytes of the raw store"
    diff = record_difference(attrs.get("observation") or {}, expected_record(settings, task, path))
    if diff is not None:
        return None, f"its partition was built with another observation config ({diff})"
    return read_labels_store(store)[0], "reused"


def episode_labels_asset(task: str) -> dg.AssetsDefinition:
    part = episode_partitions(task)

    # Dagster 1.13 marks the asset decorator's backfill_policy parameter as beta and warns once per task on every
    # load of the definitions (each CLI step, each run worker); the single-run backfill is what make run relies on,
    # so that one warning is silenced here and only here
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=dg.BetaWarning, message=".*backfill_policy.*")
        return _episode_labels_asset(task, part)


def _episode_labels_asset(task: str, part: dg.DynamicPartitionsDefinition) -> dg.AssetsDefinition:
    @dg.asset(key=[task, "episode_labels"], deps=[dg.AssetKey([task, "raw_demonstrations"])], group_name=task,
              partitions_def=part, backfill_policy=dg.BackfillPolicy.single_run(), kinds={"zarr"},
              description="The TACIT label chain (§III-A) of one episode, one partition per episode store "
                          f"(dynamic partitions '{part.name}'): validated, labelled, written with the raw "
                          "store's fingerprint. A backfill of every partition runs as one run.")
    def _asset(context: dg.AssetExecutionContext, settings: TacitSettings) -> dg.MaterializeResult:
        names = list(context.partition_keys)
        written, skipped, rows = 0, [], []
        for i, name in enumerate(names):
            path = fmt.episode_path(source_dir(settings, task), name)
            gate = gate_episodes([path], task)
            try:
                if gate.rejected:
                    raise ValueError(gate.fault_lines()[0])
                digest = store_digest(path)
                lb, record = label_episode(settings, task, path)
            except Exception as exc:  # noqa: BLE001 - any per-episode failure is named, then raised or skipped
                line = episode_fault_line(name, exc)
                if not settings.skip_bad_episodes:
                    raise ValueError(line) from exc
                skipped.append(line)
                context.log.warning(f"skipped: {line}")
                continue
            out = write_labels_store(settings.layout().episode_labels(task, name), [lb], observation=record,
                                     attrs={"source": str(path.resolve()), "source_digest": digest})
            written += 1
            rows.append({"episode": name, "events": lb.n_events, "frames": lb.n_frames,
                         "supervised_frames": int(lb.tacit_mask.sum()), "contact_frames": int(lb.contact_mask.sum())})
            md = {"events": lb.n_events, "frames": lb.n_frames, "supervised_frames": int(lb.tacit_mask.sum()),
                  "contact_frames": int(lb.contact_mask.sum()), "source_digest": digest,
                  "path": dg.MetadataValue.path(str(out))}
            if len(names) > 1:  # a backfill: each partition's own figures as an observation of it
                context.log_event(dg.AssetObservation(asset_key=context.asset_key, partition=name, metadata=md))
            else:
                md["area_events_plot"] = figure_markdown(
                    plot_area_events(lb, observation_config(settings, task).events), f"ã_t and events, {name}")
            context.log.info(f"{task}: episode labels {i + 1}/{len(names)} {name}: {lb.n_events} events, "
                             f"{int(lb.tacit_mask.sum())}/{lb.n_frames} supervised frames")
        # one result for every partition of the run: each partition's page shows the run's table (its own
        # figures are also an observation of that partition)
        summary = {"partitions": len(names), "written": written, "skipped": len(skipped),
                   "skipped_list": dg.MetadataValue.md("\n".join(f"- {s}" for s in skipped) or "none"),
                   "episodes_of_this_run": dg.MetadataValue.md(pd.DataFrame(rows).to_markdown(index=False)
                                                               if rows else "none")}
        return dg.MaterializeResult(metadata={**summary, **(md if len(names) == 1 and written else {})})

    return _asset


def new_episodes_sensor(task: str) -> dg.SensorDefinition:
    part = episode_partitions(task)
    key = dg.AssetKey([task, "episode_labels"])

    @dg.sensor(name=f"{task}_new_recorded_episodes", asset_selection=[key], minimum_interval_seconds=SENSOR_INTERVAL_S,
               description=f"Registers every episode store that appears in settings.recorded_dirs['{task}'] as a "
                           f"partition of '{part.name}' and requests {task}/episode_labels for it alone.")
    def _sensor(context: dg.SensorEvaluationContext, settings: TacitSettings):
        root = settings.recorded_dirs.get(task)
        if not root:
            return dg.SkipReason(f"task {task}: no recorded directory (settings.recorded_dirs); the simulator "
                                 "asset registers simulated episodes")
        known = set(registered_episodes(context.instance, task))
        new = [n for n in map(episode_name, fmt.list_episodes(root)) if n not in known and fmt.is_safe_episode_id(n)]
        if not new:
            return dg.SkipReason(f"task {task}: no new episode store in {root}")
        context.log.info(f"task {task}: {len(new)} new episode(s) in {root}: {', '.join(new)}")
        return dg.SensorResult(
            run_requests=[dg.RunRequest(run_key=f"{task}:{n}", partition_key=n, asset_selection=[key]) for n in new],
            dynamic_partitions_requests=[part.build_add_request(new)],
        )

    return _sensor

