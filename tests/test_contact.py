"""Contact events (paper §III-A, Eq. 1): hand-built signals with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from tacit_pipeline.labels.contact import (
    ContactEvent,
    EventConfig,
    active_cells,
    contact_area,
    detect_events,
    filter_area,
    frame_validity,
    onset_centroid,
)

# θ_on = 5, θ_off = 2.5, debounce 3/3, min run 3, merge gap 8
CFG = EventConfig()


def spans(events):
    return [(e.start, e.stop) for e in events]


def ones(n):
    return np.ones(n, dtype=bool)


def test_defaults_match_spec():
    assert (CFG.theta_on, CFG.theta_off, CFG.n_on, CFG.n_off, CFG.min_frames, CFG.merge_gap, CFG.median_window) == (
        5, None, 3, 3, 3, 8, 5)
    assert CFG.off_threshold == 2.5


def test_hysteresis_band_keeps_state():
    # opens on 6s, values 3..4 (between θ_off and θ_on) keep it on, closes on three values < 2.5
    a = np.array([0, 0, 6, 6, 6, 4, 3, 4, 3, 4, 2, 2, 2, 0, 0], dtype=float)
    assert spans(detect_events(a, ones(a.size), CFG)) == [(2, 10)]
    # band values never open an event from the off state
    b = np.array([0, 4, 4, 4, 4, 4, 4, 0], dtype=float)
    assert detect_events(b, ones(b.size), CFG) == []


def test_off_threshold_is_strict_and_on_threshold_inclusive():
    a = np.array([5, 5, 5, 2.5, 2.5, 2.5, 2.5, 5], dtype=float)  # 2.5 is not < θ_off
    assert spans(detect_events(a, ones(a.size), CFG)) == [(0, 8)]


def test_debounce_two_on_frames_do_not_open_three_do():
    two = np.array([0, 6, 6, 0, 0, 0, 0, 0], dtype=float)
    three = np.array([0, 6, 6, 6, 0, 0, 0, 0], dtype=float)
    assert detect_events(two, ones(8), CFG) == []
    assert spans(detect_events(three, ones(8), CFG)) == [(1, 4)]


def test_two_off_frames_do_not_close():
    a = np.array([6, 6, 6, 0, 0, 6, 6, 0, 0, 0, 6], dtype=float)
    assert spans(detect_events(a, ones(a.size), CFG)) == [(0, 7)]


def test_invalid_frames_force_off_and_block_opening():
    a = np.full(12, 9.0)
    valid = ones(12)
    valid[3:6] = False  # three invalid frames close the event although ã_t is high
    assert spans(detect_events(a, valid, CFG)) == [(0, 12)]  # gap 3 <= 8: merged
    events = detect_events(a, valid, EventConfig(merge_gap=0))
    assert spans(events) == [(0, 3), (6, 12)]
    # an invalid frame inside the on-run blocks opening: on-frames 0,1 | invalid 2 | 3,4 | invalid 5
    valid2 = np.array([1, 1, 0, 1, 1, 0, 1, 1, 1, 1, 1, 1], dtype=bool)
    assert spans(detect_events(a, valid2, CFG)) == [(6, 12)]


def test_unclosed_event_stops_at_T():
    a = np.array([0, 0, 7, 7, 7, 7], dtype=float)
    assert spans(detect_events(a, ones(6), CFG)) == [(2, 6)]


def test_short_runs_are_dropped():
    cfg = EventConfig(n_on=1, n_off=1, merge_gap=0)
    a = np.array([0, 6, 6, 0, 0, 6, 6, 6, 0, 6, 0], dtype=float)
    assert spans(detect_events(a, ones(a.size), cfg)) == [(5, 8)]
    assert spans(detect_events(a, ones(a.size), EventConfig(n_on=1, n_off=1, merge_gap=0, min_frames=1))) == [
        (1, 3), (5, 8), (9, 10)]


def test_merge_at_gap_8_not_at_9():
    def signal(gap):
        a = np.zeros(40)
        a[2:8] = 6  # event (2, 8)
        a[8 + gap : 8 + gap + 6] = 6
        return a

    assert spans(detect_events(signal(8), ones(40), CFG)) == [(2, 22)]
    assert spans(detect_events(signal(9), ones(40), CFG)) == [(2, 8), (17, 23)]


def test_drop_happens_before_merge():
    # a 2-frame run (dropped) sits between two events 12 frames apart: no bridge
    cfg = EventConfig(n_on=1, n_off=1)
    a = np.zeros(40)
    a[0:4] = 6
    a[9:11] = 6
    a[16:20] = 6
    assert spans(detect_events(a, ones(40), cfg)) == [(0, 4), (16, 20)]


def test_median_filter_window_5_nearest_edges():
    # the lone spike at 5 is removed, the 3-frame run kept; nearest edges keep the leading 9s
    # (zero padding would give frame 0 the window [0, 0, 9, 9, 0] -> 0)
    a = np.array([9, 9, 0, 0, 0, 9, 0, 0, 0, 9, 9, 9, 0, 0], dtype=float)
    np.testing.assert_array_equal(filter_area(a, 5), [9, 9, 0, 0, 0, 0, 0, 0, 0, 9, 9, 9, 0, 0])


def test_active_cells_strictly_below_depth():
    d = np.array([0.0084, 0.0085, 0.0090])
    np.testing.assert_array_equal(active_cells(d, 0.0085), [True, False, False])


def test_frame_validity_per_hand():
    valid = np.array([[1, 1, 1, 1, 0, 1], [1, 0, 1, 1, 1, 1]], dtype=bool)
    arm = np.array([0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(frame_validity(valid, arm, 0), [True, False])
    np.testing.assert_array_equal(frame_validity(valid, arm, 1), [False, True])


def test_contact_area_selects_most_active_finger_ties_first_and_zero_on_invalid():
    T, S = 3, 3
    active = np.zeros((T, S, 20, 15), dtype=bool)
    active[0, 1].flat[:4] = True  # stream 1: 4 cells
    active[0, 2].flat[:3] = True
    active[1, 0].flat[:5] = True  # tie 5/5 -> stream 0
    active[1, 2].flat[10:15] = True
    active[2, 2].flat[:9] = True  # invalid frame
    world = np.zeros((T, S, 300, 3))
    world[..., 0] = np.arange(300)[None, None, :]
    world[..., 1] = np.arange(S)[None, :, None]
    counts, selected, centroid = contact_area(active, np.array([True, True, False]), world, [0, 1, 2])
    np.testing.assert_array_equal(counts, [4, 5, 0])
    np.testing.assert_array_equal(selected, [1, 0, -1])
    np.testing.assert_allclose(centroid[0], [1.5, 1.0, 0.0])
    np.testing.assert_allclose(centroid[1], [2.0, 0.0, 0.0])
    assert np.all(np.isnan(centroid[2]))


def test_onset_centroid_percentile_selection_over_first_eight_valid_frames():
    counts = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80, 100, 100, 0])
    valid = np.ones(12, dtype=bool)
    valid[3] = False  # skipped: first eight valid frames are 1, 2, 4, 5, 6, 7, 8, 9
    centroids = np.zeros((12, 3))
    centroids[:, 0] = np.arange(12)
    event = ContactEvent(1, 11)
    # counts of those frames: 10 20 40 50 60 70 80 100 -> 80th pct (linear) = 76 -> keep 80 (t=8), 100 (t=9)
    assert np.percentile([10, 20, 40, 50, 60, 70, 80, 100], 80) == pytest.approx(76.0)
    m = onset_centroid(counts, centroids, valid, event, 8, 80.0)
    np.testing.assert_allclose(m, [(8 * 80 + 9 * 100) / 180.0, 0, 0])


def test_onset_centroid_all_equal_keeps_all_and_nan_without_contact():
    counts = np.array([5, 5, 5, 5])
    centroids = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    np.testing.assert_allclose(onset_centroid(counts, centroids, np.ones(4, bool), ContactEvent(0, 4), 8, 80.0), [1.5,
                                                                                                                  0, 0])
    assert np.all(np.isnan(onset_centroid(np.zeros(4), centroids, np.ones(4, bool), ContactEvent(0, 4), 8, 80.0)))


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="equal shape"):
        detect_events(np.zeros(5), np.ones(4, bool), CFG)


def test_event_config_fields_are_exactly_the_spec_rules():
    import dataclasses

    from tacit_pipeline.labels.contact import ContactConfig

    assert [f.name for f in dataclasses.fields(EventConfig)] == [
        "theta_on", "theta_off", "n_on", "n_off", "min_frames", "merge_gap", "median_window"]
    assert EventConfig(theta_on=20).off_threshold == 10 and EventConfig(theta_off=1).off_threshold == 1
    c = ContactConfig()
    assert (c.active_depth, c.onset_frames, c.onset_percentile) == (0.0085, 8, 80.0)
