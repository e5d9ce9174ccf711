"""The simulated peg insertion "peg_grid" (Paper §IV-B "a paired 3 x 3 peg/hole grid over
12 x 16 cm", §IV-D held-out pairs 50.0 mm from the nearest demonstrated pair, Table V "peg moved"):
grid and held-out geometry, the success rule against a moved fixture, the stage metric, the
rate and θ_on owners, and one scripted demonstration."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from tacit_pipeline.common.tasks import PAPER_SIM_THETA_ON
from tacit_pipeline.evaluation.metrics import EvalConfig, object_moved
from tacit_pipeline.labels.contact import task_event_config
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.cli import demo_schedule
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import generate_demo
from tacit_pipeline.sim.tasks import (
    GRID_TASKS,
    HELDOUT,
    OBJECT_NAMES,
    PLACEMENTS,
    TASKS,
    endpoint_ok,
    grid_heldout,
    grid_positions,
    scene_xml,
    stage_metrics,
    success_over,
    target_xy,
)

CFG = SimConfig().task
UP = [1.0, 0.0, 0.0, 0.0]


def small_config() -> SimConfig:
    return SimConfig(camera=CameraConfig(width=64, height=36))


def test_grid_is_three_by_three_over_12_by_16_cm_with_the_hole_translated_along():
    assert "peg_grid" in TASKS and "peg_grid" in GRID_TASKS and OBJECT_NAMES["peg_grid"] == ["peg"]
    p = PLACEMENTS["peg_grid"]
    assert p.shape == (9, 2, 2) and len(np.unique(p.reshape(9, 4), axis=0)) == 9
    peg, hole = p[:, 0], p[:, 1]
    assert np.allclose(peg.max(0) - peg.min(0), [0.12, 0.16])  # the paper's 12 x 16 cm
    assert [len(np.unique(np.round(peg[:, k], 9))) for k in (0, 1)] == [3, 3]
    assert np.allclose(hole - peg, hole[4] - peg[4])  # peg and hole translate together
    assert np.allclose(peg[4], CFG.support_center) and np.allclose(hole[4], CFG.fixture_center_xy)
    assert np.allclose(peg[5], peg[3] + [0.0, 0.16]) and np.allclose(peg[7], peg[1] + [0.12, 0.0])  # (i // 3, i % 3)
    # 18 demonstrations: every pair twice
    assert sorted(pl for pl, _ in demo_schedule("peg_grid", 18, 0)) == sorted(list(range(9)) * 2)


def test_heldout_pairs_are_cell_centres_50_mm_from_the_nearest_pair_inside_the_hull():
    h, p = HELDOUT["peg_grid"], PLACEMENTS["peg_grid"]
    assert h.shape == (4, 2, 2) and len(np.unique(h.reshape(4, 4), axis=0)) == 4
    assert np.allclose(h[:, 1] - h[:, 0], p[0, 1] - p[0, 0])  # the held-out hole moves with its peg too
    for k in (0, 1):  # peg and hole: inside their grid's hull, 50.0 mm from the nearest grid point
        assert np.all(Delaunay(p[:, k]).find_simplex(h[:, k]) >= 0)
        nearest = np.min(np.linalg.norm(h[:, k, None] - p[None, :, k], axis=-1), axis=1)
        assert np.allclose(1000 * nearest, 50.0, atol=1e-6)
    # pair distance (the pair moves rigidly: the same as either object's)
    pair = np.min(np.linalg.norm((h[:, None] - p[None]).reshape(4, 9, 4), axis=-1), axis=1)
    assert np.allclose(1000 * pair / np.sqrt(2), 50.0)
    # a 6 x 8 cm cell's centre is the point of the hull farthest from the grid: 50 mm is the largest feasible
    g = grid_positions(CFG.support_center, CFG.support_half)
    xs, ys = np.meshgrid(np.linspace(-0.06, 0.06, 61), np.linspace(-0.08, 0.08, 81))
    pts = np.stack([xs.ravel(), ys.ravel()], 1) + np.asarray(CFG.support_center)
    assert np.max(np.min(np.linalg.norm(pts[:, None] - g[None], axis=-1), axis=1)) == pytest.approx(0.05)
    assert np.allclose(grid_heldout(CFG.support_center, CFG.support_half), h[:, 0])


def test_success_is_relative_to_the_moved_fixture():
    hole = PLACEMENTS["peg_grid"][0, 1]  # a corner configuration: the hole 10 cm from its centre-configuration place
    hz = CFG.peg_half[2]
    inserted = np.array([hole[0], hole[1], hz, *UP])
    assert endpoint_ok("peg_grid", inserted, CFG, fixture_xy=hole)
    assert endpoint_ok("peg_grid", inserted[None], CFG, fixture_xy=hole)  # (K, 7) poses too
    assert not endpoint_ok("peg_grid", inserted, CFG, fixture_xy=target_xy("peg_grid", CFG))  # not the centre hole
    assert not endpoint_ok("peg", inserted, CFG)  # the peg task's fixed fixture is elsewhere
    beside = inserted + [CFG.fixture_hole_half + 0.005, 0, 0, 0, 0, 0, 0]
    assert not endpoint_ok("peg_grid", beside, CFG, fixture_xy=hole)
    above = inserted + [0, 0, CFG.fixture_height + 0.01, 0, 0, 0, 0]
    assert not endpoint_ok("peg_grid", above, CFG, fixture_xy=hole)
    with pytest.raises(ValueError, match="fixture_xy"):
        endpoint_ok("peg_grid", inserted, CFG)
    n = CFG.success_hold_steps
    traj = np.repeat(inserted[None, None], n + 2, axis=0)
    assert success_over("peg_grid", traj[:n], np.zeros(n), CFG, fixture_xy=hole)
    assert not success_over("peg_grid", traj[:n - 1], np.zeros(n - 1), CFG, fixture_xy=hole)
    moving = np.full(n + 2, 2 * CFG.quasi_static_speed)
    moving[::3] = 0.0
    assert not success_over("peg_grid", traj, moving, CFG, fixture_xy=hole)  # never quasi-static 10 steps


def test_stage_metric_peg_moved_uses_the_evaluation_threshold():
    thr = EvalConfig().moved_threshold
    start = np.array([0.52, 0.04, CFG.peg_half[2], *UP])
    traj = np.repeat(start[None, None], 5, axis=0)
    assert stage_metrics("peg_grid", traj, CFG) == {"peg_moved": False}
    nudged, moved = traj.copy(), traj.copy()
    nudged[3, 0, 0] += 0.5 * thr
    moved[3, 0, 2] += 1.5 * thr
    assert stage_metrics("peg_grid", nudged, CFG) == {"peg_moved": False}
    assert stage_metrics("peg_grid", moved, CFG) == {"peg_moved": True}
    for t in (traj, nudged, moved):  # the trial summary's ``moved`` column, the same rule
        assert stage_metrics("peg_grid", t, CFG)["peg_moved"] == object_moved(t[:, 0, :3], EvalConfig())


def test_rate_theta_on_and_the_moved_fixture_at_reset():
    sim = SimConfig()
    assert sim.for_task("peg_grid").fps == 30.0 and sim.for_task("peg").fps == 20.0
    assert task_event_config("peg_grid").theta_on == PAPER_SIM_THETA_ON == 20
    assert task_event_config("peg").theta_on == 5
    assert 'mocap="true"' in scene_xml("peg_grid", sim) and "mocap" not in scene_xml("peg", sim)
    env = SimEnv("peg_grid", small_config())
    assert env.fps == 30.0
    frame = env.reset(6, seed=3)
    peg, hole = PLACEMENTS["peg_grid"][6]
    xy = frame["truth/objects"][0, :2]
    assert np.all(np.abs(xy - peg) <= CFG.jitter + 1e-3)
    # the pair is jittered together: the hole keeps its offset from the (resting) peg
    assert np.allclose(env.receptacle_xy() - xy, hole - peg, atol=1e-3)
    assert np.all(np.abs(env.fixture_xy() - hole) <= CFG.jitter)
    geom = env.model.geom("fixture_xn").id
    assert env.data.geom_xpos[geom][0] == pytest.approx(env.fixture_xy()[0] - CFG.fixture_hole_half
                                                        - CFG.fixture_wall / 2)
    env.reset(HELDOUT["peg_grid"][2], seed=0)
    assert env.placement == -1
    assert np.all(np.abs(env.fixture_xy() - HELDOUT["peg_grid"][2, 1]) <= CFG.jitter)
    with pytest.raises(ValueError, match="placement"):
        env.reset(9, seed=0)


@pytest.mark.slow
def test_demo_inserts_the_peg_into_the_moved_hole():
    """One scripted demonstration at a corner configuration: success at 30 Hz, the recorded hole
    xy is the configuration's, the offline rule agrees, and the peg moved."""
    ep = generate_demo("peg_grid", 2, 5, small_config())
    assert ep.attrs["success"] is True and ep.fps == 30.0 and ep.placement == 2
    hole = np.asarray(ep.attrs["fixture_xy"])
    assert np.all(np.abs(hole - PLACEMENTS["peg_grid"][2, 1]) <= CFG.jitter)
    assert ep.objects.shape == (ep.n_frames, 1, 7) and ep.n_frames / ep.fps < SimConfig().max_time
    assert success_over("peg_grid", ep.objects, np.zeros(ep.n_frames), CFG, fixture_xy=hole)
    assert np.all(np.abs(ep.objects[-1, 0, :2] - hole) < CFG.fixture_hole_half)
    assert stage_metrics("peg_grid", ep.objects, CFG) == {"peg_moved": True}


@pytest.mark.slow
def test_heldout_pair_demo_replays():
    """A demonstration at a held-out pair (placement -1) replays from its (2, 2) pair and seed."""
    from tacit_pipeline.sim.replay import replay_episode, reset_target

    pair = HELDOUT["peg_grid"][1]
    ep = generate_demo("peg_grid", pair, 1, small_config())
    assert ep.placement == -1 and ep.attrs["success"] is True
    assert np.allclose(reset_target(ep, pair), pair)
    with pytest.raises(ValueError, match="placement"):
        reset_target(ep, pair[0])  # a peg xy alone is not a peg_grid placement
    res = replay_episode(ep, small_config(), xy=pair)
    assert res.outcome_matches and res.object_error_final_mm < 1.0
