"""Supervised frames and targets (paper §III-A, Eqs. 2-4), TACIT-contact, bimanual, coverage."""
from __future__ import annotations

import numpy as np
import pytest

from tacit_pipeline.labels.contact import ContactEvent
from tacit_pipeline.labels.coverage import label_coverage
from tacit_pipeline.labels.observation import ObservationConfig, balance_contact_budget, episode_labels
from tacit_pipeline.labels.targets import (
    LabelConfig,
    budget_subsample,
    contact_targets,
    gaussian_target,
    supervised_mask,
    supervising_events,
    support_score,
    tacit_targets,
)
from tests.label_factories import default_fingertips, make_episode, pressed_centroid, schedule


def test_defaults_match_spec():
    c = LabelConfig()
    assert (c.horizon, c.min_lead, c.sigma, c.eta, c.contact_budget_tolerance) == (120, 5, 0.025, 0.1, 0.10)


def test_earliest_onset_in_horizon_is_selected():
    onsets = np.array([30, 10, 200])  # unsorted on purpose
    index, lead = supervising_events(onsets, 220, horizon=120)
    assert (index[0], lead[0]) == (1, 10)  # 10 is earlier than 30
    assert (index[9], lead[9]) == (1, 1)
    assert (index[10], lead[10]) == (0, 20)  # s - t = 0 does not count: next onset 30
    assert (index[29], lead[29]) == (0, 1)
    assert (index[30], lead[30]) == (-1, 0)  # next onset 200 is 170 ahead > L
    assert (index[80], lead[80]) == (2, 120)  # exactly L ahead is in the horizon
    assert (index[79], lead[79]) == (-1, 0)  # L + 1 ahead is not
    assert (index[205], lead[205]) == (-1, 0)
    i0, l0 = supervising_events(np.array([], dtype=np.int64), 5, 120)
    np.testing.assert_array_equal(i0, -1)
    np.testing.assert_array_equal(l0, 0)


def test_gaussian_and_support_score():
    m = np.array([0.1, 0.0, 0.0])
    pts = np.array([[0.1, 0.0, 0.0], [0.1, 0.025, 0.0], [0.1, 0.0, 0.05]])
    np.testing.assert_allclose(gaussian_target(pts, m, 0.025), [1.0, np.exp(-0.5), np.exp(-2.0)])
    assert support_score(pts[1:], m, 0.025) == pytest.approx(np.exp(-0.5))
    assert support_score(np.zeros((0, 3)), m, 0.025) == 0.0
    assert support_score(pts, np.full(3, np.nan), 0.025) == 0.0


def test_min_lead_edge_4_vs_5():
    lead = np.array([0, 3, 4, 5, 6, 120])
    kappa = np.ones(6)
    np.testing.assert_array_equal(supervised_mask(lead, kappa, 5, 0.1), [False, False, False, True, True, True])
    # lead 0 (no event) is never supervised even with δ = 0
    assert not supervised_mask(np.array([0]), np.array([1.0]), 0, 0.1)[0]


def test_eta_edge():
    lead = np.full(3, 10)
    kappa = np.array([0.0999, 0.1, 0.5])
    np.testing.assert_array_equal(supervised_mask(lead, kappa, 5, 0.1), [False, True, True])


def _distance_for(value, sigma=0.025):
    """Distance at which the Gaussian equals ``value``."""
    return sigma * np.sqrt(-2.0 * np.log(value))


def test_tacit_targets_kappa_on_label_cloud_and_low_aligned_peak_count():
    m = np.zeros(3)
    T = 4
    index = np.array([0, 0, 0, -1])
    lead = np.array([10, 10, 4, 0])
    d_ok = _distance_for(0.2)
    label = [np.array([[d_ok, 0, 0]]), np.array([[_distance_for(0.05), 0, 0]]), np.array([[0, 0, 0]]), np.zeros((1, 3))]
    # policy points of frame 0 are farther than the label-cloud support: peak 0.05 < η stays supervised
    cam = np.zeros((T, 2, 3))
    cam[0, :, 0] = [_distance_for(0.05), 1.0]
    tt = tacit_targets(index, lead, m[None], label, cam, LabelConfig())
    np.testing.assert_allclose(tt.kappa, [0.2, 0.05, 1.0, 0.0])
    np.testing.assert_array_equal(tt.mask, [True, False, False, False])  # frame 2: lead 4 < δ
    np.testing.assert_allclose(tt.targets[0], [0.05, np.exp(-1.0 / (2 * 0.025**2))], rtol=1e-6)
    assert np.all(tt.targets[1:] == 0)
    assert tt.low_peak_count == 1


def test_budget_subsample_keeps_within_tolerance_and_cuts_to_budget():
    rng = np.random.default_rng(0)
    mask = np.zeros(100, dtype=bool)
    mask[:55] = True
    # 55 <= 50 * 1.1: kept whole, no subsampling
    np.testing.assert_array_equal(budget_subsample(mask, 50, 0.10, rng), mask)
    mask[:56] = True
    out = budget_subsample(mask, 50, 0.10, np.random.default_rng(0))
    assert out.sum() == 50 and np.all(mask[out])
    np.testing.assert_array_equal(out, budget_subsample(mask, 50, 0.10, np.random.default_rng(0)))  # seeded
    np.testing.assert_array_equal(budget_subsample(mask, None, 0.10, rng), mask)


def test_contact_targets_use_the_containing_events_centroid():
    events = [ContactEvent(2, 5), ContactEvent(8, 10)]
    centroids = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    cam = np.zeros((12, 1, 3))
    cam[:, 0, 0] = 1.0
    mask, target, idx = contact_targets(events, centroids, cam, None, LabelConfig())
    np.testing.assert_array_equal(np.flatnonzero(mask), [2, 3, 4, 8, 9])
    np.testing.assert_array_equal(idx[[2, 8, 0]], [0, 1, -1])
    assert target[8, 0] == pytest.approx(1.0)
    assert target[3, 0] == pytest.approx(np.exp(-1.0 / (2 * 0.025**2)))
    mask2, target2, idx2 = contact_targets(events, centroids, cam, 2, LabelConfig(seed=1))
    assert mask2.sum() == 2 and np.all(mask[mask2]) and np.all(target2[~mask2] == 0) and np.all(idx2[~mask2] == -1)


def test_single_arm_chain_end_to_end_known_centroid():
    counts = schedule(200, 3, [(100, 130, 0, 40)])
    lb = episode_labels(make_episode(counts))
    assert [(e.start, e.stop) for e in lb.events[0]] == [(100, 130)]
    np.testing.assert_allclose(lb.onset_centroids[0][0], pressed_centroid(default_fingertips(1)[0], 40), atol=1e-12)
    # frames 0..95 have lead 100..5; the thumb sits on the sphere, so κ ≈ 1
    np.testing.assert_array_equal(np.flatnonzero(lb.tacit_mask[0]), np.arange(96))
    assert lb.kappa[0, 0] > 0.9
    np.testing.assert_array_equal(np.flatnonzero(lb.contact_mask[0]), np.arange(100, 130))
    assert lb.tacit_target.shape == (1, 200, 600)


def test_episode_without_events_is_legal():
    lb = episode_labels(make_episode(np.zeros((20, 3), dtype=np.int64)))
    assert lb.n_events == 0 and not lb.tacit_mask.any() and not lb.contact_mask.any()
    assert np.all(lb.tacit_target == 0)


def test_support_gate_drops_frames_when_contact_is_far_from_the_camera_cloud():
    far = default_fingertips(1) + np.array([0.0, 0.0, 0.5])  # 0.5 m above the scene
    lb = episode_labels(make_episode(schedule(60, 3, [(30, 50, 1, 40)]), fingertip_positions=far))
    assert lb.n_events == 1
    assert lb.kappa[0, 10] < 1e-6 and not lb.tacit_mask.any()


def test_bimanual_each_hand_supervised_only_by_its_own_contact():
    # hand 0 (streams 0-2) touches at 40; hand 1 (streams 3-5) at 150
    one = default_fingertips(1)
    tips = np.concatenate([one, one])  # both hands over the sphere
    counts = schedule(200, 6, [(40, 60, 0, 30), (150, 170, 3, 30)])
    lb = episode_labels(make_episode(counts, arms=2, fingertip_positions=tips))
    assert [(e.start, e.stop) for e in lb.events[0]] == [(40, 60)]
    assert [(e.start, e.stop) for e in lb.events[1]] == [(150, 170)]
    np.testing.assert_array_equal(np.flatnonzero(lb.tacit_mask[0]), np.arange(0, 36))
    np.testing.assert_array_equal(np.flatnonzero(lb.tacit_mask[1]), np.arange(30, 146))
    np.testing.assert_array_equal(lb.lead[1, 30:146], 150 - np.arange(30, 146))
    np.testing.assert_allclose(lb.onset_centroids[1][0], pressed_centroid(tips[4], 30), atol=1e-12)
    # hand 1's invalid tactile stream does not affect hand 0
    valid = np.ones((200, 6), dtype=bool)
    valid[:, 5] = False
    lb2 = episode_labels(make_episode(counts, valid=valid, arms=2, fingertip_positions=tips))
    assert lb2.n_events == 1 and len(lb2.events[0]) == 1 and lb2.events[1] == []
    assert lb2.point_cloud.shape == (200, 600 + 1800, 6)


def test_dataset_contact_budget_and_coverage():
    a = episode_labels(make_episode(schedule(150, 3, [(120, 150, 0, 40)]), episode_id="a"))  # 30 contact, 116 tacit
    b = episode_labels(make_episode(schedule(150, 3, [(3, 145, 0, 40)]), episode_id="b"))  # 142 contact, 0 tacit
    tacit = int(a.tacit_mask.sum() + b.tacit_mask.sum())
    assert tacit == 116
    balanced = balance_contact_budget([a, b], ObservationConfig())
    total = int(sum(lb.contact_mask.sum() for lb in balanced))
    assert total == tacit  # 172 > 1.1 * 116 -> exactly TACIT's count
    assert a.contact_mask.sum() == 30  # inputs untouched
    cov = label_coverage(balanced)
    assert cov.loc["tacit", "events_total"] == 2 and cov.loc["tacit", "events_per_demo"] == 1.0
    assert cov.loc["tacit", "frames_retained"] == 116 and cov.loc["tacit", "frames_total"] == 300
    assert cov.loc["tacit", "retained_percent"] == pytest.approx(100 * 116 / 300)
    assert cov.loc["tacit", "demos_covered"] == 1 and cov.loc["tacit_contact", "frames_retained"] == 116
    assert cov.loc["tacit", "low_peak_frames"] == 0
