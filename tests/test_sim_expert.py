"""Scripted expert demonstrations (Paper §IV-A tasks, §IV-B scripted experts, docs/data-format.md, docs/method.md)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tacit_pipeline.episodes.format import list_episodes, read_episode
from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.cli import demo_schedule, generate_dataset, main
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import ScriptedExpert, bezier, generate_demo, min_jerk
from tacit_pipeline.sim.tactile import taxels_to_world
from tacit_pipeline.sim.tasks import PLACEMENTS, surface_distance

ACTIVE_DEPTH = 0.0085  # Paper §IV-D activation depth


BALL_DEMOS = [("ball", 0, 11), ("ball", 4, 12)]


def label_config() -> ObservationConfig:
    """Label chain with the cloud crop of the simulated workspace (table top cut at 12 mm)."""
    cfg = ObservationConfig()
    return replace(cfg, cloud=replace(cfg.cloud, crop_min=(0.15, -0.45, 0.012), crop_max=(1.0, 0.45, 0.7)))


def small_config() -> SimConfig:
    return SimConfig(camera=CameraConfig(width=64, height=36))


@pytest.fixture(scope="module", params=BALL_DEMOS + [("peg", 1, 13), ("peg", 3, 14)],
                ids=lambda p: f"{p[0]}-p{p[1]}")
def demo(request):
    task, placement, seed = request.param
    return task, generate_demo(task, placement, seed, small_config())


@pytest.mark.slow
def test_demo_succeeds_physically(demo):
    task, ep = demo
    assert ep.attrs["success"] is True
    assert ep.source == "sim" and ep.fps == 20.0 and ep.arms == 1 and ep.task == task
    assert 15.0 <= ep.n_frames / ep.fps <= 21.0  # demonstrations of 15-20 s
    assert ep.objects.shape == (ep.n_frames, 1, 7) and ep.object_names == [task]
    assert ep.state.shape == ep.action.shape == (ep.n_frames, 23)
    assert np.all(np.diff(ep.time) > 0)
    # the object was carried: it rose well above its resting height and ended at the receptacle
    z = ep.objects[:, 0, 2]
    assert z.max() > z[0] + 0.1
    start, end = ep.objects[0, 0, :2], ep.objects[-1, 0, :2]
    assert np.linalg.norm(end - start) > 0.15


@pytest.mark.slow
def test_grasp_contact_is_sensed_on_the_object_surface(demo):
    """>= 5 active cells on a sensed tip at the grasp; the active-taxel centroid in world
    (fingertip_pose @ sensor_to_fingertip @ taxel) lies within 10 mm of the object surface."""
    task, ep = demo
    active = (ep.tactile_depth < ACTIVE_DEPTH) & ep.tactile_valid[:, :, None, None]
    counts = active.sum(axis=(2, 3))
    contact = np.flatnonzero(counts.max(axis=1) >= 5)
    assert contact.size > 20
    # the first contact is the grasp: the object is still near its start then
    t0 = contact[0]
    assert np.linalg.norm(ep.objects[t0, 0, :3] - ep.objects[0, 0, :3]) < 0.03
    fidx = ep.sensed_fingertip_index()
    cfg = SimConfig().task
    for t in contact[:10]:
        s = int(np.argmax(counts[t]))
        world = taxels_to_world(ep.fingertip_poses[t, fidx[s]], ep.sensor_to_fingertip[s], ep.taxel_positions[active[t,
                                                                                                                     s]])
        assert surface_distance(task, ep.objects[t, 0], world.mean(axis=0), cfg)[0] < 0.010


@pytest.mark.slow
def test_onset_centroids_lie_on_the_object_surface(demo):
    """Paper §III-A on simulator data: the label chain finds the grasp event, and every onset
    centroid m(e) lies within 10 mm of the true object surface at its onset frame."""
    task, ep = demo
    labels = episode_labels(ep, label_config())
    assert labels.n_events >= 1
    cfg = SimConfig().task
    for event, m in zip(labels.events[0], labels.onset_centroids[0]):
        assert np.all(np.isfinite(m))
        assert surface_distance(task, ep.objects[event.start, 0], m[None], cfg)[0] < 0.010


@pytest.mark.slow
@pytest.mark.parametrize("demo", BALL_DEMOS, indirect=True, ids=lambda p: f"{p[0]}-p{p[1]}")
def test_ball_grasp_is_settled_and_its_contact_patch_local(demo):
    """The ball grasp closes around a resting ball (no scoop): over the first eight frames of
    the grasp event the ball moves < 5 mm, and the gel patch is local (>= 5 cells, far below
    the 300-cell pad) once the grip has settled."""
    task, ep = demo
    labels = episode_labels(ep, label_config())
    first = labels.events[0][0]
    onset = ep.objects[first.start:first.start + 8, 0, :3]
    assert np.linalg.norm(onset - onset[0], axis=1).max() < 0.005
    assert 5 <= labels.counts[0][first.start + 10] < 150


def test_demonstrations_vary_with_the_seed_and_repeat_with_it():
    cfg = small_config()
    env = SimEnv("ball", cfg)

    def plan(seed):
        env.reset(2, seed)
        ex = ScriptedExpert("ball", env, np.random.default_rng([seed, 3]), cfg)
        return np.array([p.duration for p in ex.phases]), ex.phases[0].via

    d1, v1 = plan(1)
    d1b, v1b = plan(1)
    d2, v2 = plan(2)
    assert np.array_equal(d1, d1b) and np.array_equal(v1, v1b)
    assert not np.allclose(d1, d2) and not np.allclose(v1, v2)


def test_min_jerk_and_bezier():
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    eps = 1e-4
    assert min_jerk(eps) / eps < 1e-6 and (1 - min_jerk(1 - eps)) / eps < 1e-6  # zero velocity at both ends
    a, b, c = np.zeros(3), np.array([1.0, 1.0, 0.0]), np.array([2.0, 0.0, 0.0])
    assert np.allclose(bezier(a, b, c, 0.0), a) and np.allclose(bezier(a, b, c, 1.0), c)
    assert np.allclose(bezier(a, b, c, 0.5), [1.0, 0.5, 0.0])


def test_schedule_is_two_per_region():
    sched = demo_schedule("peg", 10, seed=7)
    placements = [p for p, _ in sched]
    assert sorted(placements) == sorted(list(range(len(PLACEMENTS["peg"]))) * 2)
    assert [s for _, s in sched] == list(range(7, 17))
    with pytest.raises(ValueError, match="n"):
        demo_schedule("peg", 0, seed=0)


@pytest.mark.slow
def test_generate_dataset_and_cli_write_readable_episodes(tmp_path):
    paths = generate_dataset("ball", tmp_path / "a", n=1, seed=3, config=small_config(), progress=False)
    ep = read_episode(paths[0])
    assert ep.task == "ball" and ep.source == "sim" and ep.placement == 0
    assert ep.objects.shape[1:] == (1, 7) and isinstance(ep.attrs["success"], bool)
    assert main(["generate", "--task", "peg", "--n", "1", "--out", str(tmp_path / "b"), "--seed", "2", "--quiet"]) == 0
    eps = list_episodes(tmp_path / "b")
    assert len(eps) == 1 and read_episode(eps[0]).depth.shape[1:] == (240, 424)
