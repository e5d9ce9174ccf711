"""One episode as a Rerun recording (``.rrd``): the label chain in 3-D, on the episode's timeline.

``write_episode_recording(ep, labels, path)`` writes what the TACIT label chain saw and built for
one episode, in the world (robot base) frame, z up, metres:

- the camera: its pose from the stored extrinsic and its frustum from the stored intrinsics
  (``world/camera``, ``world/camera/image``; the RGB frames there when ``ViewConfig.rgb``);
- the policy's camera cloud of every logged frame (``world/cloud``, the ``n_camera`` points that
  targets and attention weights are defined over);
- per hand k (``world/hand<k>/...``): the sensed taxels in the world frame coloured by force
  (``tactile``, with each taxel's force as the component ``force``), the fingertip and palm frames
  (``fingertips/<name>``, ``palm``), the active-taxel centroid (``contact/centroid``), the onset
  centroids m(e) of the events (``contact/onsets``, static), the Gaussian TACIT target on the
  supervised frames (``target``: the camera points with h_i >= ``ViewConfig.target_floor``,
  coloured by h_i and carrying it as ``target``; ``target/centre`` = m(e(t))), and, given
  attention weights of a trained policy, every camera point coloured by its weight relative to
  the frame's largest (``attention``, the weights themselves as ``weight``;
  ``attention/centroid`` = their weighted mean);
- time series of every frame (``plots/hand<k>/...``): active cells a_t (``area_raw``), the filtered
  area ã_t (``area``), κ_t (``kappa``), the supervised flag v_t (``supervised``) and, given the
  event config, θ_on and θ_off as flat lines;
- the contact events as log lines at their onset and release frames (``events/hand<k>``) and a
  static Markdown summary of the episode (``episode``).

Timelines: ``frame`` (the frame index) and ``time`` (the episode's recorded time, a duration).
3-D entities are logged every ``ViewConfig.stride``-th frame; time series and events at every
frame. The file is written aside and renamed into place (``common.atomic.atomic_path``).

``rerun-sdk`` is the optional extra ``viewer``: this module imports it only inside
``write_episode_recording``, so the library imports without it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tacit_pipeline.common.atomic import atomic_path
from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.contact import EventConfig
from tacit_pipeline.labels.observation import EpisodeLabels

APPLICATION_ID = "tacit"
VIEWER_EXTRA = "viewer"
MISSING_RERUN = (f"the 3-D episode viewer needs rerun-sdk, the optional extra '{VIEWER_EXTRA}': "
                 f"pip install 'tacit-pipeline[{VIEWER_EXTRA}]'")

# entity paths (``hand`` is the hand index k of the labels: 0 giver / single arm, 1 receiver)
CAMERA = "world/camera"
IMAGE = "world/camera/image"
CLOUD = "world/cloud"
INFO = "episode"


def hand_path(hand: int, leaf: str) -> str:
    """``world/hand<k>/<leaf>``: the 3-D entities of one hand."""
    return f"world/hand{hand}/{leaf}"


def plot_path(hand: int, leaf: str) -> str:
    """``plots/hand<k>/<leaf>``: the time series of one hand."""
    return f"plots/hand{hand}/{leaf}"


def events_path(hand: int) -> str:
    return f"events/hand{hand}"


# colours: a ramp from ``low`` (value 0) to ``high`` (value 1); each channel is monotone in the value
CLOUD_COLOR = (150, 160, 175)
FORCE_LOW, FORCE_HIGH = (70, 70, 80), (255, 40, 0)
TARGET_LOW, TARGET_HIGH = (30, 90, 40), (60, 255, 60)
ATTENTION_LOW, ATTENTION_HIGH = (40, 30, 90), (255, 0, 220)


class ViewerUnavailable(ImportError):
    """rerun-sdk is not installed (the message names the extra that brings it)."""


def import_rerun():
    """The ``rerun`` module, or ``ViewerUnavailable`` in one line naming the extra."""
    try:
        import rerun
    except ImportError:
        raise ViewerUnavailable(MISSING_RERUN) from None
    return rerun


@dataclass(frozen=True)
class ViewConfig:
    """What the recording holds and how it is drawn (sizes in metres)."""

    stride: int = 1  # 3-D entities every stride-th frame (time series and events: every frame)
    rgb: bool = True  # the RGB frames on the image plane (JPEG; about 15 % of a simulated episode's file)
    cloud_radius: float = 0.003
    taxel_radius: float = 0.0008
    overlay_radius: float = 0.0045  # target and attention points (drawn over the cloud)
    marker_radius: float = 0.008  # centroids, onsets, target centre
    axis_length: float = 0.03  # fingertip and palm frames
    image_plane_distance: float = 0.1  # drawn depth of the camera frustum
    target_floor: float = 0.01  # target points drawn where h_i >= this (the Gaussian's visible support)

    def validate(self) -> "ViewConfig":
        if int(self.stride) < 1:
            raise ValueError(f"view config: stride {self.stride}: expected >= 1 frames")
        return self


@dataclass(frozen=True)
class AttentionWeights:
    """A trained policy's attention weights w (Eq. 8) over the camera points of some frames."""

    frames: np.ndarray  # (F,) frame indices into the episode
    weights: np.ndarray  # (F, arms, n_camera): w over ``labels.camera_points[frame]``, per hand
    source: str  # what computed them (checkpoint path, policy name, step)


@dataclass(frozen=True)
class EpisodeRecording:
    """What ``write_episode_recording`` wrote."""

    path: Path
    episode_id: str
    entities: tuple[str, ...]  # every entity path, sorted
    frames: tuple[int, ...]  # frames of the 3-D entities
    attention_frames: tuple[int, ...]
    n_bytes: int

    def open_command(self) -> str:
        return f"rerun {self.path}"


def ramp(values: np.ndarray, low: tuple[int, int, int], high: tuple[int, int, int]) -> np.ndarray:
    """(N, 3) uint8 colours: ``low`` at 0, ``high`` at 1, linear between (values clipped to [0, 1])."""
    v = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0), 0.0, 1.0)[..., None]
    lo, hi = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    return np.round(lo + v * (hi - lo)).astype(np.uint8)


def force_colors(force: np.ndarray, max_force: float) -> np.ndarray:
    """Taxel colours by force: dark grey at 0 N, red-orange at ``max_force`` (red rises with force)."""
    return ramp(np.asarray(force, dtype=np.float64) / max(float(max_force), 1e-12), FORCE_LOW, FORCE_HIGH)


def hand_streams(ep: fmt.Episode, hand: int) -> np.ndarray:
    """Sensed-stream indices s of one hand (the tactile slots s * 300 ... of the six-channel cloud)."""
    return np.flatnonzero(ep.sensor_arm() == hand)


def _image_size(ep: fmt.Episode) -> tuple[int, int]:
    """(width, height) of the camera: the depth or RGB frames, else twice the principal point."""
    for img in (ep.depth, ep.rgb):
        if img.ndim >= 3 and img.shape[1] > 0 and img.shape[2] > 0:
            return int(img.shape[2]), int(img.shape[1])
    return int(round(2 * ep.intrinsics[0, 2])), int(round(2 * ep.intrinsics[1, 2]))


def _check_inputs(ep: fmt.Episode, labels: EpisodeLabels, attention: AttentionWeights | None) -> None:
    where = f"episode {ep.episode_id}"
    if labels.episode_id != ep.episode_id:
        raise ValueError(f"{where}: labels: expected the labels of this episode, got {labels.episode_id!r}")
    if labels.n_frames != ep.n_frames:
        raise ValueError(f"{where}: labels: expected {ep.n_frames} frames, got {labels.n_frames}")
    if ep.fingertip_poses.shape[:1] != (ep.n_frames,):
        raise ValueError(f"{where}: field 'robot/fingertip_poses': expected {ep.n_frames} frames, got shape "
                         f"{ep.fingertip_poses.shape}")
    if attention is None:
        return
    frames, w = np.asarray(attention.frames), np.asarray(attention.weights)
    n_camera = labels.camera_points.shape[1]
    if w.shape != (frames.shape[0], labels.arms, n_camera):
        raise ValueError(f"{where}: attention weights: expected ({frames.shape[0]}, {labels.arms}, {n_camera}) "
                         f"(frames, hands, camera points), got {w.shape}")
    if frames.size and (frames.min() < 0 or frames.max() >= labels.n_frames):
        raise ValueError(f"{where}: attention frames: expected indices in [0, {labels.n_frames}), got "
                         f"[{frames.min()}, {frames.max()}]")


def _summary(ep: fmt.Episode, labels: EpisodeLabels, attention: AttentionWeights | None, n_logged: int,
             stride: int) -> str:
    lines = [f"# Episode {ep.episode_id}", "",
             f"task **{ep.task}**, source {ep.source}, placement {ep.placement}, {labels.n_frames} frames at "
             f"{labels.fps:g} fps; {n_logged} frames in 3-D (every {stride}).", "",
             "World frame = robot base, z up, metres. Camera cloud: the policy's "
             f"{labels.camera_points.shape[1]} camera points.", ""]
    for k in range(labels.arms):
        ev = ", ".join(f"[{e.start}, {e.stop})" for e in labels.events[k]) or "none"
        lines.append(f"- hand {k}: events {ev}; {int(labels.tacit_mask[k].sum())} supervised frames")
    lines += ["", f"Attention weights: {attention.source} ({len(attention.frames)} frames)" if attention is not None
              else "Attention weights: none (no trained TACIT checkpoint given)."]
    return "\n".join(lines)


def write_episode_recording(ep: fmt.Episode, labels: EpisodeLabels, path: str | os.PathLike,
                            attention: AttentionWeights | None = None, config: ViewConfig = ViewConfig(),
                            events: EventConfig | None = None) -> EpisodeRecording:
    """Write the ``.rrd`` recording of ``ep`` and its ``labels`` (module docstring) to ``path``.

    ``labels`` must be the label chain of this episode (``observation.episode_labels`` or a label
    store); ``attention`` adds a trained policy's weights over the same camera points;
    ``events`` (the label store's ``EventConfig``) adds θ_on / θ_off to the area plots.
    """
    config = config.validate()
    _check_inputs(ep, labels, attention)
    rr = import_rerun()
    T, n_camera = labels.n_frames, labels.camera_points.shape[1]
    frames = np.arange(0, T, int(config.stride))
    times = np.asarray(ep.time, dtype=np.float64)
    entities: set[str] = set()

    with atomic_path(path) as tmp:
        # a fresh recording id per file: two recordings of one episode opened together stay apart in the viewer
        rec = rr.RecordingStream(APPLICATION_ID, send_properties=False)
        rr.set_log_time_enabled(False, recording=rec)  # only the episode's own timelines
        rec.save(tmp)

        def log(entity: str, *parts, static: bool = False) -> None:
            rec.log(entity, *parts, static=static)
            entities.add(entity)

        def at(t: int) -> None:
            rec.set_time("frame", sequence=int(t))
            rec.set_time("time", duration=float(times[t]))

        # static: frames, camera, onsets, summary
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        E = np.asarray(ep.extrinsic, dtype=np.float64)  # camera-to-base, OpenCV axes
        log(CAMERA, rr.Transform3D(translation=E[:3, 3], mat3x3=E[:3, :3]), static=True)
        log(IMAGE, rr.Pinhole(image_from_camera=np.asarray(ep.intrinsics, dtype=np.float64),
                              resolution=list(_image_size(ep)), camera_xyz=rr.ViewCoordinates.RDF,
                              image_plane_distance=config.image_plane_distance), static=True)
        log(INFO, rr.TextDocument(_summary(ep, labels, attention, len(frames), config.stride),
                                  media_type="text/markdown"), static=True)
        for k in range(labels.arms):
            m = np.asarray(labels.onset_centroids[k], dtype=np.float64).reshape(-1, 3)
            ok = np.all(np.isfinite(m), axis=1)
            names = [f"event {i} onset {e.start}" for i, e in enumerate(labels.events[k])]
            log(hand_path(k, "contact/onsets"),
                rr.Points3D(m[ok], radii=config.marker_radius, colors=(255, 200, 0),
                            labels=[n for n, keep in zip(names, ok) if keep]), static=True)
            names_k = ep.fingertips[k] if ep.fingertips is not None else list(fmt.FINGERTIPS)
            for name in names_k:
                log(hand_path(k, f"fingertips/{name}"), rr.TransformAxes3D(config.axis_length), static=True)
            log(hand_path(k, "palm"), rr.TransformAxes3D(config.axis_length * 2), static=True)

        # time series and events: every frame, one column each
        index = [rr.TimeColumn("frame", sequence=np.arange(T)), rr.TimeColumn("time", duration=times)]

        def series(entity: str, values: np.ndarray) -> None:
            rec.send_columns(entity, indexes=index,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))
            entities.add(entity)

        for k in range(labels.arms):
            series(plot_path(k, "area_raw"), labels.counts[k])
            series(plot_path(k, "area"), labels.area[k])
            series(plot_path(k, "kappa"), labels.kappa[k])
            series(plot_path(k, "supervised"), labels.tacit_mask[k].astype(np.float64))
            if events is not None:
                series(plot_path(k, "theta_on"), np.full(T, float(events.theta_on)))
                series(plot_path(k, "theta_off"), np.full(T, float(events.off_threshold)))
            for i, e in enumerate(labels.events[k]):
                m = np.asarray(labels.onset_centroids[k], dtype=np.float64).reshape(-1, 3)[i]
                at(e.start)
                log(events_path(k), rr.TextLog(f"hand {k}: contact event {i} onset (frames [{e.start}, {e.stop}), "
                                               f"m(e) = {np.round(m, 4).tolist()} m)", level="INFO"))
                at(min(e.stop, T - 1))
                log(events_path(k), rr.TextLog(f"hand {k}: contact event {i} release", level="DEBUG"))

        # 3-D entities, every stride-th frame
        max_force = float(labels.point_cloud[:, n_camera:, 3].max()) if labels.point_cloud.shape[1] > n_camera else 0.0
        att_rows = {} if attention is None else {int(f): i for i, f in enumerate(np.asarray(attention.frames))}
        for t in frames:
            at(t)
            cam = labels.camera_points[t]
            log(CLOUD, rr.Points3D(cam, radii=config.cloud_radius, colors=CLOUD_COLOR))
            if config.rgb and ep.rgb.ndim == 4 and ep.rgb.shape[0] == T:
                log(IMAGE, rr.Image(np.ascontiguousarray(ep.rgb[t])).compress(jpeg_quality=80))
            for k in range(labels.arms):
                slots = np.concatenate([np.arange(s * 300, (s + 1) * 300) for s in hand_streams(ep, k)]) + n_camera
                tac = labels.point_cloud[t, slots]
                log(hand_path(k, "tactile"), rr.Points3D(tac[:, :3], radii=config.taxel_radius,
                                                         colors=force_colors(tac[:, 3], max_force)),
                    rr.AnyValues(force=tac[:, 3].astype(np.float64)))
                names_k = ep.fingertips[k] if ep.fingertips is not None else list(fmt.FINGERTIPS)
                for j, name in enumerate(names_k):
                    P = ep.fingertip_poses[t, k * len(names_k) + j]  # format: arm * fingertips + index
                    log(hand_path(k, f"fingertips/{name}"), rr.Transform3D(translation=P[:3, 3], mat3x3=P[:3, :3]))
                if ep.palm_pose.ndim == 4 and ep.palm_pose.shape[0] == T:
                    P = ep.palm_pose[t, k]
                    log(hand_path(k, "palm"), rr.Transform3D(translation=P[:3, 3], mat3x3=P[:3, :3]))
                c = labels.centroids[k, t]
                log(hand_path(k, "contact/centroid"), rr.Points3D(
                    c[None] if np.all(np.isfinite(c)) else np.zeros((0, 3)), radii=config.marker_radius,
                    colors=(255, 120, 0)))
                if labels.tacit_mask[k, t]:
                    h = labels.tacit_target[k, t].astype(np.float64)
                    keep = h >= config.target_floor
                    log(hand_path(k, "target"), rr.Points3D(cam[keep], radii=config.overlay_radius,
                                                            colors=ramp(h[keep], TARGET_LOW, TARGET_HIGH)),
                        rr.AnyValues(target=h[keep]))
                    centre = np.asarray(labels.onset_centroids[k])[int(labels.index[k, t])]
                    log(hand_path(k, "target/centre"), rr.Points3D(
                        centre[None], radii=config.marker_radius, colors=TARGET_HIGH,
                        labels=[f"m(e{int(labels.index[k, t])}), lead {int(labels.lead[k, t])}, "
                                f"kappa {labels.kappa[k, t]:.2f}"]))
                else:
                    log(hand_path(k, "target"), rr.Clear(recursive=True))
                if t in att_rows:
                    w = np.asarray(attention.weights[att_rows[t], k], dtype=np.float64)
                    log(hand_path(k, "attention"), rr.Points3D(
                        cam, radii=config.overlay_radius,
                        colors=ramp(w / max(float(w.max()), 1e-12), ATTENTION_LOW, ATTENTION_HIGH)),
                        rr.AnyValues(weight=w))
                    log(hand_path(k, "attention/centroid"), rr.Points3D(
                        (w[:, None] * cam).sum(axis=0)[None] / max(float(w.sum()), 1e-12),
                        radii=config.marker_radius, colors=ATTENTION_HIGH))
        rec.flush()
        rec.disconnect()  # closes the file sink: the recording is whole before it is renamed into place
    out = Path(path)
    return EpisodeRecording(path=out, episode_id=ep.episode_id, entities=tuple(sorted(entities)),
                            frames=tuple(int(t) for t in frames),
                            attention_frames=tuple(sorted(att_rows)), n_bytes=out.stat().st_size)


def recording_entities(path: str | os.PathLike) -> dict[str, list]:
    """``{entity path: [its chunks]}`` of an ``.rrd`` (read back with rerun's ``RrdReader``; the
    viewer's own ``__properties`` entities left out). Each chunk: ``rerun.chunk.Chunk``."""
    import_rerun()
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream():
        name = chunk.entity_path.lstrip("/")
        if name.startswith("__"):
            continue
        out.setdefault(name, []).append(chunk)
    return out


__all__ = ["ViewConfig", "AttentionWeights", "EpisodeRecording", "write_episode_recording", "recording_entities",
           "import_rerun", "ViewerUnavailable", "force_colors", "ramp", "hand_path", "plot_path", "events_path",
           "CAMERA", "IMAGE", "CLOUD", "INFO", "MISSING_RERUN"]
