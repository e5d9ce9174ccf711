"""Contact event extraction from tactile grids (paper §III-A "Contact event extraction").

Chain per hand: active cells (gel depth below the activation depth) -> per-frame area a_t
of the finger with most active cells (0 on invalid frames) -> median filter -> ã_t ->
hysteresis + debounce -> events -> drop short runs -> merge close runs -> onset centroid
m(e) from the first eight valid frames of each event.

``ContactConfig`` holds what defines contact evidence (the activation depth and the
onset-centroid rule); ``EventConfig`` holds the event-detection rules of Eq. 1.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import is_task, task_spec


@dataclass(frozen=True)
class ContactConfig:
    """Active-cell definition (docs/method.md: 8.5 mm; the simulated gel rests at 9.0 mm)."""

    active_depth: float = PROTOCOL.active_depth  # m; a taxel is active when its gel depth is strictly below this
    onset_frames: int = 8  # first valid frames of an event used for m(e)
    onset_percentile: float = 80.0  # of those, keep frames with count >= this percentile


@dataclass(frozen=True)
class EventConfig:
    """Event-detection rules (paper §III-A, Eq. 1; docs/method.md)."""

    theta_on: float = 5  # cells: 5 robot-like data; the paper's simulation tasks take 20 (task_event_config)
    theta_off: float | None = None  # None means theta_on / 2
    n_on: int = 3  # consecutive on-frames to open
    n_off: int = 3  # consecutive off-frames to close
    min_frames: int = 3  # events shorter than this are dropped
    merge_gap: int = 8  # events with next.start - prev.stop <= merge_gap are merged
    median_window: int = 5  # median-filter window of a_t

    @property
    def off_threshold(self) -> float:
        return self.theta_on / 2 if self.theta_off is None else self.theta_off


def task_event_config(task: str, base: EventConfig | None = None) -> EventConfig:
    """``base`` (default ``EventConfig()``) with the task's θ_on from the task registry (``TaskSpec.theta_on``:
    the paper's simulation value ``PAPER_SIM_THETA_ON`` for fruit, cube, peg_grid and handover, Paper §III-A);
    a task whose spec sets none (ball, peg) or that is not registered (recorded data) keeps ``base``."""
    base = EventConfig() if base is None else base
    theta_on = task_spec(task).theta_on if is_task(task) else None
    return base if theta_on is None else dataclasses.replace(base, theta_on=theta_on)


@dataclass(frozen=True)
class ContactEvent:
    """A contact event: frames [start, stop); its onset s(e) is ``start``."""

    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def active_cells(tactile_depth: np.ndarray, active_depth: float) -> np.ndarray:
    """Active cells (paper §III-A): gel depth strictly below ``active_depth`` (bool, same shape)."""
    return np.asarray(tactile_depth) < active_depth


def frame_validity(tactile_valid: np.ndarray, sensor_arm: np.ndarray, arm: int) -> np.ndarray:
    """Contact validity of one hand (T,): valid when every sensed stream of that hand is valid."""
    tactile_valid = np.asarray(tactile_valid, dtype=bool)
    streams = np.flatnonzero(np.asarray(sensor_arm) == arm)
    if streams.size == 0:
        raise ValueError(f"field 'sensor_arm': expected sensed streams for arm {arm}, found none")
    return np.all(tactile_valid[:, streams], axis=1)


def contact_area(
    active: np.ndarray, valid: np.ndarray, taxel_world: np.ndarray, streams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Selected-finger area a_t, selected stream and taxel centroid (paper §III-A).

    active (T, S, 20, 15) bool; valid (T,) bool; taxel_world (T, S, 300, 3) (or
    (T, S, 20, 15, 3)); streams: indices of the sensed streams of one hand, in sensed order.
    Returns counts (T,) int64 (0 on invalid frames), selected (T,) int64 global stream index
    (ties: first in sensed order; -1 where invalid or no active cell) and the mean world
    position of the selected finger's active taxels (T, 3) (NaN where none).
    """
    streams = np.asarray(streams, dtype=np.int64)
    T = active.shape[0]
    act = np.asarray(active, dtype=bool)[:, streams].reshape(T, streams.size, -1)  # (T, F, 300)
    world = np.asarray(taxel_world, dtype=np.float64)[:, streams].reshape(T, streams.size, -1, 3)
    per_finger = act.sum(axis=2)  # (T, F)
    best = np.argmax(per_finger, axis=1)  # first maximum = first in sensed order
    rows = np.arange(T)
    counts = per_finger[rows, best].astype(np.int64)
    counts[~np.asarray(valid, dtype=bool)] = 0
    sel_act = act[rows, best]  # (T, 300)
    sel_world = world[rows, best]  # (T, 300, 3)
    sums = np.einsum("tn,tnd->td", sel_act.astype(np.float64), sel_world)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroids = sums / counts[:, None]
    none = counts == 0
    centroids[none] = np.nan
    selected = streams[best]
    selected[none] = -1
    return counts, selected, centroids


def filter_area(a: np.ndarray, window: int) -> np.ndarray:
    """ã_t: median filter of a_t (paper §III-A), window ``window``, edges by nearest value."""
    return ndimage.median_filter(np.asarray(a, dtype=np.float64), size=window, mode="nearest")


def _raw_events(on: np.ndarray, off: np.ndarray, n_on: int, n_off: int) -> list[ContactEvent]:
    events: list[ContactEvent] = []
    T = on.shape[0]
    state = False
    run = 0
    start = 0
    for t in range(T):
        if not state:
            run = run + 1 if on[t] else 0
            if run >= n_on:
                state, start, run = True, t - n_on + 1, 0
        else:
            run = run + 1 if off[t] else 0
            if run >= n_off:
                events.append(ContactEvent(start, t - n_off + 1))
                state, run = False, 0
    if state:
        events.append(ContactEvent(start, T))
    return events


def detect_events(area: np.ndarray, valid: np.ndarray, config: EventConfig = EventConfig()) -> list[ContactEvent]:
    """Contact events from the filtered area ã_t (T,) and validity (T,) (paper §III-A, Eq. 1).

    on-frame: valid and ã_t >= θ_on; off-frame: ã_t < θ_off or invalid; other frames keep
    the state (hysteresis). An event opens at the first frame of ``n_on`` consecutive
    on-frames (onset s(e) = start) and closes at the first frame of ``n_off`` consecutive
    off-frames (stop, exclusive); an event still open at the end stops at T. Events shorter
    than ``min_frames`` are then dropped, and events with next.start - prev.stop <=
    ``merge_gap`` are merged.
    """
    area = np.asarray(area, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if area.shape != valid.shape or area.ndim != 1:
        raise ValueError(f"detect_events: expected area and valid of equal shape (T,), got {area.shape} and "
                         f"{valid.shape}")
    if config.off_threshold > config.theta_on:
        raise ValueError(f"field 'theta_off': expected <= theta_on ({config.theta_on}), got {config.off_threshold}")
    on = valid & (area >= config.theta_on)
    off = (~valid) | (area < config.off_threshold)
    events = [e for e in _raw_events(on, off, config.n_on, config.n_off) if e.length >= config.min_frames]
    merged: list[ContactEvent] = []
    for e in events:
        if merged and e.start - merged[-1].stop <= config.merge_gap:
            merged[-1] = ContactEvent(merged[-1].start, e.stop)
        else:
            merged.append(e)
    return merged


def onset_centroid(
    counts: np.ndarray,
    centroids: np.ndarray,
    valid: np.ndarray,
    event: ContactEvent,
    n_first: int,
    percentile: float,
) -> np.ndarray:
    """Onset centroid m(e) (3,) (paper §III-A): of the first ``n_first`` valid frames of the
    event, keep those whose active count is >= the ``percentile``-th percentile (linear) of
    their counts, and average their taxel centroids weighted by count. NaN when the event
    has no valid frame with an active cell.
    """
    counts = np.asarray(counts)
    frames = np.arange(event.start, event.stop)
    frames = frames[np.asarray(valid, dtype=bool)[frames]][:n_first]
    if frames.size == 0:
        return np.full(3, np.nan)
    c = counts[frames].astype(np.float64)
    keep = (c >= np.percentile(c, percentile)) & (c > 0)  # zero-count frames carry no weight
    if not keep.any():
        return np.full(3, np.nan)
    w = c[keep]
    return (np.asarray(centroids, dtype=np.float64)[frames[keep]] * w[:, None]).sum(axis=0) / w.sum()
