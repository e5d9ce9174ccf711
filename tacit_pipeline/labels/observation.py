"""Policy observations and the whole TACIT label chain of one episode (paper §III-A, §IV-C).

``observation_from_frame`` builds the live policy inputs from one frame dict;
``episode_labels`` builds the same inputs for every frame of a recorded episode with the
same functions (``episode_clouds``, whose one-frame case is ``frame_clouds``,
``tactile_world_points``, ``six_channel_cloud``), plus every per-frame array of the label
chain, per hand. ``balance_contact_budget`` applies the TACIT-contact count budget over a
whole training set (the paper's count is per data set).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import numpy as np

from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.clouds import CloudConfig, episode_clouds, frame_clouds, with_workspace
from tacit_pipeline.labels.contact import (
    ContactConfig,
    ContactEvent,
    EventConfig,
    active_cells,
    contact_area,
    detect_events,
    filter_area,
    frame_validity,
    onset_centroid,
)
from tacit_pipeline.labels.targets import (
    LabelConfig,
    budget_subsample,
    contact_targets,
    supervising_events,
    tacit_targets,
)
from tacit_pipeline.labels.taxels import CHANNELS, six_channel_cloud, tactile_world_points

CALIBRATION_KEYS = ("intrinsics", "extrinsic", "depth_scale", "taxel_positions", "sensor_to_fingertip")


@dataclass(frozen=True)
class ObservationConfig:
    """Everything the observation and label chain needs, one dataclass per stage."""

    cloud: CloudConfig = field(default_factory=CloudConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    events: EventConfig = field(default_factory=EventConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)


def with_calibration_workspace(config: ObservationConfig, calib: dict,
                               episode_id: str | None = None) -> ObservationConfig:
    """``config`` with a concrete crop box: its own, else the calibration's workspace box
    (``workspace_min``/``workspace_max``, from the episode attributes or the simulator), else
    the room box (``clouds.with_workspace``)."""
    try:
        cloud = with_workspace(config.cloud, calib.get("workspace_min"), calib.get("workspace_max"))
    except ValueError as exc:
        raise ValueError(f"episode {episode_id}: {exc}" if episode_id is not None else str(exc)) from None
    return dataclasses.replace(config, cloud=cloud)


def observation_record(config: ObservationConfig, calib: dict | None = None) -> dict:
    """The observation config as JSON-ready data, stored with the label store, the training
    set and each checkpoint: every stage's parameters (crop box, voxel size, point counts,
    activation depth, θ_on, every label parameter), the channel order of the point cloud
    (camera points first, then tactile) and, given a calibration, its sensed-fingertip index."""
    record = {"config": json.loads(json.dumps(dataclasses.asdict(config))), "channels": list(CHANNELS),
              "camera_first": True}
    if calib is not None:
        record["fingertip_index"] = [int(i) for i in check_calibration(calib)["fingertip_index"]]
    return record


def config_from_record(record: dict) -> ObservationConfig:
    """The ``ObservationConfig`` of an ``observation_record``."""
    c = record["config"]

    def build(cls, d):
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    return ObservationConfig(cloud=build(CloudConfig, c["cloud"]), contact=build(ContactConfig, c["contact"]),
                             events=build(EventConfig, c["events"]), labels=build(LabelConfig, c["labels"]))


def record_difference(stored: dict, given: dict, prefix: str = "") -> str | None:
    """The first field where two observation records differ, as ``"field: stored X, given Y"``
    (None when they agree; a field only one of them names is ignored)."""
    for key in stored:
        if key not in given:
            continue
        a, b = stored[key], given[key]
        if isinstance(a, dict) and isinstance(b, dict):
            diff = record_difference(a, b, f"{prefix}{key}.")
            if diff is not None:
                return diff
        elif not _same_value(a, b):
            return f"{prefix}{key}: stored {a}, given {b}"
    return None


def _same_value(a, b) -> bool:
    """Equal as JSON data, numbers compared by value (5 == 5.0), sequences element-wise."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b))
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        return float(a) == float(b)
    return a == b


@dataclass
class EpisodeLabels:
    """Every per-frame array of the label chain of one episode. Per-hand arrays have a
    leading ``arms`` axis (hand 0 = giver / single arm, hand 1 = receiver)."""

    episode_id: str
    task: str
    fps: float
    arms: int
    n_frames: int
    # policy inputs
    camera_points: np.ndarray  # (T, n_camera, 3) float32
    dp3_points: np.ndarray  # (T, n_dp3, 3) float32
    point_cloud: np.ndarray  # (T, n_camera + 300 * S, 6) float32
    agent_pos: np.ndarray  # (T, 23 * arms) float32
    action: np.ndarray  # (T, 23 * arms) float32
    label_cloud_size: np.ndarray  # (T,) points in Q_t
    # contact chain, per hand
    valid: np.ndarray  # (arms, T) bool
    counts: np.ndarray  # (arms, T) int64, a_t
    area: np.ndarray  # (arms, T) float64, ã_t
    selected: np.ndarray  # (arms, T) int64 sensed stream, -1 none
    centroids: np.ndarray  # (arms, T, 3) active-taxel centroid, NaN none
    events: list[list[ContactEvent]]  # per hand
    onset_centroids: list[np.ndarray]  # per hand (E, 3)
    # TACIT, per hand
    index: np.ndarray  # (arms, T) supervising event, -1 none
    lead: np.ndarray  # (arms, T) Δ(t), 0 none
    kappa: np.ndarray  # (arms, T)
    tacit_mask: np.ndarray  # (arms, T) bool
    tacit_target: np.ndarray  # (arms, T, n_camera) float32
    aligned_peak: np.ndarray  # (arms, T)
    low_peak_count: np.ndarray  # (arms,)
    # TACIT-contact, per hand (before the data-set budget unless balanced)
    contact_mask: np.ndarray  # (arms, T) bool
    contact_target: np.ndarray  # (arms, T, n_camera) float32
    contact_index: np.ndarray  # (arms, T) containing event, -1 none

    @property
    def n_events(self) -> int:
        return sum(len(e) for e in self.events)


def _default_fingertip_index(n_streams: int) -> np.ndarray:
    arms = n_streams // len(fmt.SENSED)
    per_arm = [fmt.FINGERTIPS.index(name) for name in fmt.SENSED]
    return np.asarray([a * len(fmt.FINGERTIPS) + i for a in range(arms) for i in per_arm], dtype=np.int64)


def episode_calibration(ep: fmt.Episode) -> dict:
    """The calibration dict of an episode (the keys of ``SimEnv.calibration()`` plus the
    sensed-fingertip index)."""
    return {
        "intrinsics": ep.intrinsics,
        "extrinsic": ep.extrinsic,
        "depth_scale": ep.depth_scale,
        "taxel_positions": ep.taxel_positions,
        "sensor_to_fingertip": ep.sensor_to_fingertip,
        "fingertip_index": ep.sensed_fingertip_index(),
        "workspace_min": ep.attrs.get("workspace_min"),
        "workspace_max": ep.attrs.get("workspace_max"),
    }


def check_calibration(calib: dict, episode_id: str | None = None) -> dict:
    """Validate a calibration dict; ValueError naming the episode and field otherwise."""
    where = f"episode {episode_id}: " if episode_id is not None else ""
    expected = {"intrinsics": (3, 3), "extrinsic": (4, 4), "taxel_positions": tuple(fmt.TAXEL_GRID) + (3,)}
    out = {}
    for key in CALIBRATION_KEYS:
        if key not in calib or calib[key] is None:
            raise ValueError(f"{where}calibration '{key}': missing")
    for key, shape in expected.items():
        value = np.asarray(calib[key], dtype=np.float64)
        if value.shape != shape or not np.all(np.isfinite(value)):
            raise ValueError(f"{where}calibration '{key}': expected a finite {shape} array, got shape {value.shape}")
        out[key] = value
    s2f = np.asarray(calib["sensor_to_fingertip"], dtype=np.float64)
    if s2f.ndim != 3 or s2f.shape[0] == 0 or s2f.shape[1:] != (4, 4) or not np.all(np.isfinite(s2f)):
        raise ValueError(f"{where}calibration 'sensor_to_fingertip': expected a finite (S, 4, 4) array, got shape "
                         f"{s2f.shape}")
    out["sensor_to_fingertip"] = s2f
    scale = float(calib["depth_scale"])
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"{where}calibration 'depth_scale': expected a positive number of metres per unit, "
                         f"got {scale}")
    out["depth_scale"] = scale
    fidx = calib.get("fingertip_index")
    out["fingertip_index"] = _default_fingertip_index(s2f.shape[0]) if fidx is None else np.asarray(fidx,
                                                                                                    dtype=np.int64)
    return out


def observation_from_frame(frame: dict, calib: dict, config: ObservationConfig = ObservationConfig()) -> dict:
    """Live policy inputs of one frame (docs/INTERFACES.md): ``point_cloud`` (n_camera + 300 S,
    6) float32 camera first then tactile, ``dp3_point_cloud`` (n_dp3, 3) float32 and
    ``agent_pos`` (23 * arms,) float32. ``frame`` is keyed by the format's array paths."""
    cal = check_calibration(calib)
    config = with_calibration_workspace(config, calib)
    for key in ("camera/depth", "tactile/force", "robot/fingertip_poses", "robot/state"):
        if key not in frame:
            raise ValueError(f"frame '{key}': missing")
    _, camera, dp3 = frame_clouds(frame["camera/depth"], cal["depth_scale"], cal["intrinsics"], cal["extrinsic"],
                                  config.cloud)
    taxels = tactile_world_points(
        np.asarray(frame["robot/fingertip_poses"])[None], cal["sensor_to_fingertip"], cal["taxel_positions"],
                                  cal["fingertip_index"]
    )[0]
    force = np.asarray(frame["tactile/force"]).reshape(taxels.shape[0] * taxels.shape[1])
    return {
        "point_cloud": six_channel_cloud(camera, taxels.reshape(-1, 3), force),
        "dp3_point_cloud": dp3.astype(np.float32),
        "agent_pos": np.asarray(frame["robot/state"], dtype=np.float32).reshape(-1),
    }


def episode_labels(ep: fmt.Episode, config: ObservationConfig = ObservationConfig()) -> EpisodeLabels:
    """The whole TACIT label chain of one episode (paper §III-A), per hand, plus the policy
    inputs of every frame built with the functions ``observation_from_frame`` uses."""
    cal = check_calibration(episode_calibration(ep), ep.episode_id)
    config = with_calibration_workspace(config, episode_calibration(ep), ep.episode_id)
    T = ep.n_frames
    if ep.depth.ndim != 3 or ep.depth.shape[0] != T:
        raise ValueError(f"episode {ep.episode_id}: field 'camera/depth': expected ({T}, H, W), got shape "
                         f"{ep.depth.shape}")
    S = cal["sensor_to_fingertip"].shape[0]
    if ep.tactile_depth.shape != (T, S) + tuple(fmt.TAXEL_GRID):
        raise ValueError(
            f"episode {ep.episode_id}: field 'tactile/depth': expected {(T, S) + tuple(fmt.TAXEL_GRID)}, got "
            f"{ep.tactile_depth.shape}"
        )

    clouds = episode_clouds(ep.depth, cal["depth_scale"], cal["intrinsics"], cal["extrinsic"], config.cloud,
                            ep.episode_id)
    label_clouds = clouds.label_clouds()
    camera, dp3 = clouds.camera, clouds.dp3
    taxel_world = tactile_world_points(ep.fingertip_poses, cal["sensor_to_fingertip"], cal["taxel_positions"],
                                       cal["fingertip_index"])
    point_cloud = six_channel_cloud(camera, taxel_world.reshape(T, -1, 3), np.asarray(ep.tactile_force).reshape(T, -1))

    active = active_cells(ep.tactile_depth, config.contact.active_depth)
    sensor_arm = ep.sensor_arm()
    per_hand: dict[str, list] = {k: [] for k in (
        "valid", "counts", "area", "selected", "centroids", "events", "onsets_m", "index", "lead", "kappa",
        "tacit_mask", "tacit_target", "aligned_peak", "low", "contact_mask", "contact_target", "contact_index")}
    for arm in range(ep.arms):
        streams = np.flatnonzero(sensor_arm == arm)
        valid = frame_validity(ep.tactile_valid, sensor_arm, arm)
        counts, selected, centroids = contact_area(active, valid, taxel_world, streams)
        area = filter_area(counts, config.events.median_window)
        events = detect_events(area, valid, config.events)
        m = np.asarray(
            [onset_centroid(counts, centroids, valid, e, config.contact.onset_frames,
                            config.contact.onset_percentile) for e in events],
            dtype=np.float64,
        ).reshape(-1, 3)
        index, lead = supervising_events(np.asarray([e.start for e in events], dtype=np.int64), T,
                                         config.labels.horizon)
        tt = tacit_targets(index, lead, m, label_clouds, camera, config.labels)
        c_mask, c_target, c_index = contact_targets(events, m, camera, None, config.labels)
        for key, value in (
            ("valid", valid), ("counts", counts), ("area", area), ("selected", selected), ("centroids", centroids),
            ("events", events), ("onsets_m", m), ("index", index), ("lead", lead), ("kappa", tt.kappa),
            ("tacit_mask", tt.mask), ("tacit_target", tt.targets), ("aligned_peak", tt.aligned_peak),
            ("low", tt.low_peak_count), ("contact_mask", c_mask), ("contact_target", c_target), ("contact_index",
                                                                                                 c_index),
        ):
            per_hand[key].append(value)

    def stack(key):
        return np.stack(per_hand[key])

    return EpisodeLabels(
        episode_id=ep.episode_id, task=ep.task, fps=float(ep.fps), arms=int(ep.arms), n_frames=T,
        camera_points=camera.astype(np.float32), dp3_points=dp3.astype(np.float32), point_cloud=point_cloud,
        agent_pos=np.asarray(ep.state, dtype=np.float32), action=np.asarray(ep.action, dtype=np.float32),
        label_cloud_size=clouds.label_sizes.astype(np.int64),
        valid=stack("valid"), counts=stack("counts"), area=stack("area"), selected=stack("selected"),
        centroids=stack("centroids"), events=per_hand["events"], onset_centroids=per_hand["onsets_m"],
        index=stack("index"), lead=stack("lead"), kappa=stack("kappa"), tacit_mask=stack("tacit_mask"),
        tacit_target=stack("tacit_target"), aligned_peak=stack("aligned_peak"),
        low_peak_count=np.asarray(per_hand["low"], dtype=np.int64), contact_mask=stack("contact_mask"),
        contact_target=stack("contact_target"), contact_index=stack("contact_index"),
    )


def balance_contact_budget(labels: list[EpisodeLabels],
                           config: ObservationConfig = ObservationConfig()) -> list[EpisodeLabels]:
    """TACIT-contact budget over a training set (§IV-C), per hand: when the contact-interval
    frames of hand k over all episodes exceed TACIT's supervised count of hand k by more than
    the tolerance, keep exactly TACIT's count, drawn with ``config.labels.seed``. Returns new
    EpisodeLabels (inputs are not modified); targets of dropped frames are zeroed."""
    if not labels:
        return []
    arms = labels[0].arms
    out = [dataclasses.replace(lb, contact_mask=lb.contact_mask.copy(), contact_target=lb.contact_target.copy(),
                               contact_index=lb.contact_index.copy()) for lb in labels]
    for arm in range(arms):
        budget = int(sum(int(lb.tacit_mask[arm].sum()) for lb in labels))
        joined = np.concatenate([lb.contact_mask[arm] for lb in labels])
        rng = np.random.default_rng([config.labels.seed, arm])
        kept = budget_subsample(joined, budget, config.labels.contact_budget_tolerance, rng)
        offset = 0
        for lb in out:
            T = lb.n_frames
            k = kept[offset : offset + T]
            offset += T
            lb.contact_mask[arm] = k
            lb.contact_target[arm][~k] = 0.0
            lb.contact_index[arm][~k] = -1
    return out


__all__ = [
    "ObservationConfig", "EpisodeLabels", "episode_labels", "observation_from_frame", "episode_calibration",
    "check_calibration", "balance_contact_budget", "with_calibration_workspace", "observation_record",
    "config_from_record", "record_difference",
]
