"""The two-object simulation tasks fruit and cube (Paper §IV-B, §IV-D, Tables IV-V):
placement and held-out sets, success rules and stage metrics on hand-built poses, the
per-task control rate and θ_on owners, and one scripted demonstration per task."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from tacit_pipeline.common.tasks import PAPER_SIM_THETA_ON
from tacit_pipeline.labels.contact import EventConfig, task_event_config
from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.cli import demo_schedule
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import generate_demo
from tacit_pipeline.sim.tasks import (
    HELDOUT,
    OBJECT_HELDOUT,
    OBJECT_NAMES,
    OBJECT_POSITIONS,
    PAIR_TASKS,
    PLACEMENTS,
    TASKS,
    cube_base_pose,
    cube_stages,
    endpoint_ok,
    fruit_stages,
    nearest_surface_distance,
    rest_heights,
    stacked,
    success_over,
    surface_distance,
)

CFG = SimConfig().task
UP = [1.0, 0.0, 0.0, 0.0]
SUPPORT = {"fruit": (0.04, 0.10), "cube": (0.06, 0.08)}  # x, y extent: the paper's 10 x 4 and 8 x 6 cm supports
HELDOUT_MM = {"fruit": 28.3, "cube": 31.6}  # Paper §IV-D


def small_config() -> SimConfig:
    return SimConfig(camera=CameraConfig(width=64, height=36))


def inside_closed_hull(points: np.ndarray, hull_of: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    eq = ConvexHull(hull_of).equations  # a . x + b <= 0 inside
    return np.all(points @ eq[:, :2].T + eq[:, 2] <= tol, axis=1)


@pytest.mark.parametrize("task", PAIR_TASKS)
def test_placements_are_five_by_five_joint_configurations(task):
    assert task in TASKS and len(OBJECT_NAMES[task]) == 2
    pos = OBJECT_POSITIONS[task]
    assert pos.shape == (2, 5, 2)
    for k in range(2):
        assert len(np.unique(pos[k], axis=0)) == 5
        assert np.allclose(pos[k].max(0) - pos[k].min(0), SUPPORT[task])
    joint = PLACEMENTS[task]
    assert joint.shape == (25, 2, 2) and len(np.unique(joint.reshape(25, 4), axis=0)) == 25
    for i in range(25):
        assert np.array_equal(joint[i, 0], pos[0, i // 5]) and np.array_equal(joint[i, 1], pos[1, i % 5])
    # the open hand grasping one object clears the other: supports far apart along x
    gap = np.min(np.abs(joint[:, 1, 0] - joint[:, 0, 0]))
    assert gap > 0.09
    # 50 demonstrations: every joint configuration twice (Paper §IV-B)
    sched = demo_schedule(task, 50, seed=0)
    assert sorted(p for p, _ in sched) == sorted(list(range(25)) * 2)


@pytest.mark.parametrize("task", PAIR_TASKS)
def test_heldout_cases_lie_in_each_hull_at_the_papers_distance(task):
    held, pos = OBJECT_HELDOUT[task], OBJECT_POSITIONS[task]
    assert held.shape == (2, 4, 2) and HELDOUT[task].shape == (16, 2, 2)
    for k in range(2):
        assert inside_closed_hull(held[k], pos[k]).all()
        nearest = np.min(np.linalg.norm(held[k][:, None] - pos[k][None], axis=-1), axis=1)
        assert np.allclose(1000 * nearest, HELDOUT_MM[task], atol=0.05)
    # 16 joint cases = 4 x 4, none a demonstrated configuration
    assert len(np.unique(HELDOUT[task].reshape(16, 4), axis=0)) == 16


def test_fruit_containment_needs_both_fruits_in_the_basket():
    bx, by = CFG.basket_center_xy
    inside = np.array([[bx - 0.04, by, 0.045, *UP], [bx + 0.04, by, 0.04, *UP]])
    assert endpoint_ok("fruit", inside, CFG)
    out = inside.copy()
    out[1, 0] = bx + CFG.basket_inner_half[0] + 0.01  # the lime beside the basket
    assert not endpoint_ok("fruit", out, CFG)
    above = inside.copy()
    above[0, 2] = CFG.basket_wall_height + 0.05  # the orange still above it
    assert not endpoint_ok("fruit", above, CFG)


def test_cube_relative_pose_and_tower():
    base = cube_base_pose(CFG)
    e = 2 * CFG.cube_half
    c1 = np.array([base[0], base[1], 2 * CFG.cube_base_half + CFG.cube_half, *UP])
    c2 = c1 + np.array([0.003, -0.004, e, 0, 0, 0, 0])
    assert stacked(base, c1, CFG, CFG.cube_base_half) and stacked(c1, c2, CFG)
    assert endpoint_ok("cube", np.stack([c1, c2]), CFG)
    assert not stacked(c1, c1 + np.array([CFG.stack_xy_tolerance + 0.002, 0, e, 0, 0, 0, 0]), CFG)  # overhangs
    assert not stacked(c1, c1 + np.array([0, 0, e + 0.02, 0, 0, 0, 0]), CFG)  # still in the air
    tilt = 2 * CFG.stack_tilt_tolerance
    tilted = np.concatenate([c2[:3], [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]])
    assert not stacked(c1, tilted, CFG)
    table = np.array([0.5, 0.1, CFG.cube_half, *UP])
    assert not endpoint_ok("cube", np.stack([table, c2]), CFG)  # cube 1 on the table, not on the base


def test_success_needs_ten_consecutive_quasi_static_steps():
    bx, by = CFG.basket_center_xy
    poses = np.array([[bx - 0.04, by, 0.045, *UP], [bx + 0.04, by, 0.04, *UP]])
    n = CFG.success_hold_steps
    traj = np.repeat(poses[None], 2 * n, axis=0)
    still = np.zeros(2 * n)
    assert success_over("fruit", traj[:n], still[:n], CFG)
    assert not success_over("fruit", traj[:n - 1], still[:n - 1], CFG)
    moving = still.copy()
    moving[n // 2::n // 2] = 2 * CFG.quasi_static_speed  # a fruit still rolling every few steps
    assert not success_over("fruit", traj, moving, CFG)


def test_fruit_lifts_count_in_either_order():
    rest = np.array([[0.45, 0.06, CFG.orange_radius, *UP], [0.61, 0.06, CFG.lime_radius, *UP]])
    traj = np.repeat(rest[None], 6, axis=0)
    assert fruit_stages(traj, CFG) == {"orange_lifted": False, "lime_lifted": False}
    lime_first = traj.copy()
    lime_first[1:3, 1, 2] += CFG.fruit_lift_height + 0.01  # the lime lifted first, then put back
    lime_first[4:, 0, 2] += CFG.fruit_lift_height + 0.01
    assert fruit_stages(lime_first, CFG) == {"orange_lifted": True, "lime_lifted": True}
    only_lime = traj.copy()
    only_lime[3:, 1, 2] += CFG.fruit_lift_height + 0.01
    assert fruit_stages(only_lime, CFG) == {"orange_lifted": False, "lime_lifted": True}


def test_cube_stages_are_sequential():
    base = cube_base_pose(CFG)
    rest = np.array([[0.45, 0.07, CFG.cube_half, *UP], [0.62, 0.07, CFG.cube_half, *UP]])
    on_base = np.array([base[0], base[1], 2 * CFG.cube_base_half + CFG.cube_half, *UP])
    on_c1 = on_base + np.array([0, 0, 2 * CFG.cube_half, 0, 0, 0, 0])
    lifted = CFG.cube_lift_height + 0.01
    t = np.repeat(rest[None], 5, axis=0)
    assert not any(cube_stages(t, CFG).values())
    only_lift1 = t.copy()
    only_lift1[2, 0, 2] += lifted  # cube 1 lifted, dropped back: stage 1 only
    assert cube_stages(only_lift1, CFG) == {"cube1_lift_or_stack": True, "cube1_stack": False,
                                            "cube2_lift_or_stack": False}
    lift2_first = t.copy()
    lift2_first[1, 1, 2] += lifted  # cube 2 lifted before any stack: the second stage needs the first stack
    lift2_first[3:, 0] = on_base
    assert cube_stages(lift2_first, CFG) == {"cube1_lift_or_stack": True, "cube1_stack": True,
                                             "cube2_lift_or_stack": False}
    full = t.copy()
    full[2:, 0] = on_base
    full[4, 1] = on_c1
    assert all(cube_stages(full, CFG).values())


def test_surface_distance_to_the_nearest_object():
    poses = np.array([[0.45, 0.06, CFG.orange_radius, *UP], [0.61, 0.06, CFG.lime_radius, *UP]])
    pts = np.array([[0.45, 0.06, 2 * CFG.orange_radius], [0.61, 0.06 + CFG.lime_radius + 0.004, CFG.lime_radius]])
    assert np.allclose(nearest_surface_distance("fruit", poses, pts, CFG), [0.0, 0.004])
    assert surface_distance("fruit", poses[1], pts[1], CFG, obj=1)[0] == pytest.approx(0.004)
    cubes = np.array([[0.45, 0.07, CFG.cube_half, *UP], [0.62, 0.07, CFG.cube_half, *UP]])
    assert nearest_surface_distance("cube", cubes, [[0.62 + CFG.cube_half + 0.002, 0.07, 0.02]], CFG)[0] == \
        pytest.approx(0.002)


def test_control_rate_and_theta_on_are_per_task_settings():
    sim = SimConfig()
    assert sim.for_task("ball") is sim and sim.for_task("peg").fps == 20.0  # robot-like 20 Hz, unchanged
    for task in PAIR_TASKS:
        cfg = sim.for_task(task)
        assert cfg.fps == 30.0 and cfg.timestep == pytest.approx(1 / 510)  # the paper's 30 Hz simulation
        assert task_event_config(task).theta_on == PAPER_SIM_THETA_ON == 20
        assert task_event_config(task).off_threshold == 10
    for task in ("ball", "peg"):
        assert task_event_config(task) == EventConfig() and task_event_config(task).theta_on == EventConfig.theta_on
    env = SimEnv("cube", small_config())
    assert env.fps == 30.0
    frame = env.reset(7, seed=2)
    assert frame["truth/objects"].shape == (2, 7)
    xy = PLACEMENTS["cube"][7]
    assert np.all(np.abs(frame["truth/objects"][:, :2] - xy) <= CFG.jitter + 1e-3)
    assert np.allclose(frame["truth/objects"][:, 2], rest_heights("cube", CFG), atol=2e-3)
    env.reset(HELDOUT["cube"][5], seed=0)
    assert env.placement == -1
    with pytest.raises(ValueError, match="placement"):
        env.reset(25, seed=0)


@pytest.fixture(scope="module", params=[("fruit", 13, 4), ("cube", 19, 6)], ids=lambda p: p[0])
def demo(request):
    task, placement, seed = request.param
    return task, generate_demo(task, placement, seed, small_config())


@pytest.mark.slow
def test_demo_makes_two_grasps_and_succeeds(demo):
    """One scripted demonstration: success latched at 30 Hz, both objects carried, and the label
    chain (the task's θ_on) finds an event per grasp whose onset centroid lies on the surface of
    the object touched (within 10 mm)."""
    task, ep = demo
    assert ep.attrs["success"] is True
    assert ep.fps == 30.0 and ep.objects.shape == (ep.n_frames, 2, 7) and ep.object_names == OBJECT_NAMES[task]
    assert ep.n_frames / ep.fps < SimConfig().max_time
    rise = ep.objects[:, :, 2].max(axis=0) - ep.objects[0, :, 2]
    assert np.all(rise > 0.1)
    assert success_over(task, ep.objects, np.zeros(ep.n_frames), CFG)  # the final tower / basket holds
    cfg = ObservationConfig()
    labels = episode_labels(ep, type(cfg)(**{**cfg.__dict__, "events": task_event_config(task)}))
    assert labels.n_events >= 2
    starts = [e.start for e in labels.events[0]]
    touched = [int(np.argmin([surface_distance(task, ep.objects[s, k], m[None], CFG, k)[0] for k in range(2)]))
               for s, m in zip(starts, labels.onset_centroids[0])]
    assert set(touched) == {0, 1}  # one grasp of each object
    for s, m in zip(starts, labels.onset_centroids[0]):
        assert nearest_surface_distance(task, ep.objects[s], m[None], CFG)[0] < 0.010
