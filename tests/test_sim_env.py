"""SimEnv, scenes, placements and the success criterion (docs/INTERFACES.md, Paper §IV-D)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial import Delaunay

from tacit_pipeline.episodes.format import DTYPES, TIME_ARRAYS
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.robot import FR3_LIMITS, JOINT_NAMES, N_JOINTS, RobotConfig, ik_model, site_pose
from tacit_pipeline.sim.tasks import HELDOUT, PLACEMENTS, endpoint_ok, surface_distance

SMALL = dict(camera=CameraConfig(width=64, height=36))


def small_config(**kw) -> SimConfig:
    return SimConfig(**{**SMALL, **kw})


@pytest.fixture(scope="module")
def ball_env():
    return SimEnv("ball", small_config())


def test_frame_keys_are_the_format_per_frame_arrays(ball_env):
    frame = ball_env.reset(0, seed=3)
    assert set(frame) == TIME_ARRAYS - {"robot/action"}
    shapes = {
        "camera/depth": (36, 64), "camera/rgb": (36, 64, 3), "tactile/depth": (3, 20, 15),
        "tactile/force": (3, 20, 15), "tactile/valid": (3,), "robot/fingertip_poses": (4, 4, 4),
        "robot/palm_pose": (1, 4, 4), "robot/state": (23,), "truth/objects": (1, 7),
    }
    for key, shape in shapes.items():
        assert np.shape(frame[key]) == shape, key
        assert np.asarray(frame[key]).dtype == DTYPES[key], key
    assert frame["time"] == 0.0
    assert ball_env.fps == 20.0
    # at rest the gel reads its rest depth (no contact at home)
    assert np.allclose(frame["tactile/depth"][frame["tactile/valid"]], 0.009)


def test_calibration_places_taxels_on_the_pad_sites(ball_env):
    ball_env.reset(1, seed=0)
    calib = ball_env.calibration()
    assert calib["intrinsics"].shape == (3, 3) and calib["extrinsic"].shape == (4, 4)
    assert calib["taxel_positions"].shape == (20, 15, 3)
    tips = ball_env.fingertip_poses()
    m, d = ball_env.model, ball_env.data
    for s, (pad, tip_index) in enumerate(zip(("thumb_pad", "index_pad", "middle_pad"), (0, 1, 2))):
        pad_pose = site_pose(d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, pad))
        assert np.allclose(tips[tip_index] @ calib["sensor_to_fingertip"][s], pad_pose, atol=1e-9)
    # the pads of thumb and index/middle face each other (opposed grasp): normals roughly antiparallel
    pads = [site_pose(d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)) for n in ("thumb_pad", "middle_pad")]
    assert pads[0][:3, 2] @ pads[1][:3, 2] < -0.8


def test_reset_is_seeded_and_jitters_inside_the_region(ball_env):
    jitter = ball_env.config.task.jitter
    a = ball_env.reset(2, seed=5)["truth/objects"][0, :3]
    b = ball_env.reset(2, seed=5)["truth/objects"][0, :3]
    c = ball_env.reset(2, seed=6)["truth/objects"][0, :3]
    assert np.allclose(a, b)
    assert not np.allclose(a, c)
    for p in (a, c):
        assert np.all(np.abs(p[:2] - PLACEMENTS["ball"][2]) <= jitter + 1e-3)
        assert p[2] == pytest.approx(ball_env.config.task.ball_radius, abs=2e-3)  # resting on the table


def test_holding_the_home_action_keeps_robot_and_object_still(ball_env):
    frame = ball_env.reset(3, seed=1)
    q0, obj0 = frame["robot/state"].astype(float), frame["truth/objects"][0, :3]
    for _ in range(10):
        frame = ball_env.step(q0)
    assert np.abs(frame["robot/state"] - q0).max() < 2e-3
    assert np.linalg.norm(frame["truth/objects"][0, :3] - obj0) < 1e-3
    assert frame["time"] == pytest.approx(0.5)
    assert not ball_env.success()


def test_step_rejects_a_malformed_action(ball_env):
    ball_env.reset(0, seed=0)
    with pytest.raises(ValueError, match="action"):
        ball_env.step(np.zeros(22))
    with pytest.raises(ValueError, match="action"):
        ball_env.step(np.full(23, np.nan))


def test_unknown_task_and_placement_raise():
    with pytest.raises(ValueError, match="task"):
        SimEnv("drawer", small_config())  # not a task of the simulator ("handover" is one now)
    env = SimEnv("peg", small_config())
    with pytest.raises(ValueError, match="placement"):
        env.reset(5, seed=0)


def test_success_needs_ten_consecutive_quasi_static_steps_in_the_basket(ball_env):
    frame = ball_env.reset(0, seed=0)
    hold = frame["robot/state"].astype(float)
    cfg = ball_env.config.task
    a = ball_env._obj_qpos[0]
    ball_env.data.qpos[a:a + 3] = [*cfg.basket_center_xy, cfg.basket_wall_thickness + cfg.ball_radius]
    ball_env.data.qvel[ball_env._obj_dof[0]:ball_env._obj_dof[0] + 6] = 0.0
    mujoco.mj_forward(ball_env.model, ball_env.data)
    for _ in range(cfg.success_hold_steps - 1):
        ball_env.step(hold)
    assert not ball_env.success()
    ball_env.step(hold)
    assert ball_env.success()


def test_endpoint_geometry_of_both_tasks():
    cfg = SimConfig().task
    q = [1.0, 0.0, 0.0, 0.0]
    bx, by = cfg.basket_center_xy
    assert endpoint_ok("ball", np.array([bx, by, 0.045, *q]), cfg)
    assert not endpoint_ok("ball", np.array([bx + cfg.basket_inner_half[0] + 0.01, by, 0.045, *q]), cfg)
    assert not endpoint_ok("ball", np.array([bx, by, cfg.basket_wall_height + 0.05, *q]), cfg)  # still above the basket
    fx, fy = cfg.fixture_center_xy
    hz = cfg.peg_half[2]
    assert endpoint_ok("peg", np.array([fx, fy, hz, *q]), cfg)  # resting on the hole bottom
    assert not endpoint_ok("peg", np.array([fx, fy, cfg.fixture_height + hz + 0.01, *q]), cfg)  # above the top
    assert not endpoint_ok("peg", np.array([fx + cfg.fixture_hole_half + 0.01, fy, hz, *q]), cfg)  # beside the hole


def test_placements_and_heldout_inside_the_hull():
    for task in ("ball", "peg"):
        p, h = PLACEMENTS[task], HELDOUT[task]
        assert p.shape == (5, 2) and len(np.unique(p, axis=0)) == 5
        extent = p.max(0) - p.min(0)
        assert np.allclose(extent, [0.12, 0.16])  # the paper's 12 x 16 cm support
        assert np.all(Delaunay(p).find_simplex(h) >= 0)
        nearest = np.min(np.linalg.norm(h[:, None] - p[None], axis=-1), axis=1)
        assert np.allclose(nearest, 0.05)  # 50 mm from the nearest demonstrated placement, as §IV-D


def test_surface_distance_of_ball_and_peg():
    cfg = SimConfig().task
    pose = np.array([0.5, 0.0, 0.035, 1.0, 0.0, 0.0, 0.0])
    pts = np.array([[0.5, 0.0, 0.035 + cfg.ball_radius], [0.5, 0.0, 0.035], [0.6, 0.0, 0.035]])
    assert np.allclose(surface_distance("ball", pose, pts, cfg), [0.0, cfg.ball_radius, 0.1 - cfg.ball_radius])
    peg = np.array([0.4, 0.0, 0.08, 1.0, 0.0, 0.0, 0.0])
    hx = cfg.peg_half[0]
    pts = np.array([[0.4 + hx, 0.0, 0.08], [0.4 + hx + 0.01, 0.0, 0.08], [0.4, 0.0, 0.08]])
    assert np.allclose(surface_distance("peg", peg, pts, cfg), [0.0, 0.01, hx])


def test_robot_model_has_fr3_kinematics_and_23_position_actuators(ball_env):
    m = ball_env.model
    assert m.nu == N_JOINTS == 23
    assert [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)] == list(JOINT_NAMES)
    assert m.neq == 0  # no welds: the grasp is by contact only
    for i, (lo, hi) in enumerate(FR3_LIMITS):
        assert np.allclose(m.jnt_range[m.joint(f"joint{i + 1}").id], [lo, hi])
    # zero configuration of the FR3 (modified DH): flange at x = a4 - a5 + a7 ... known closed form
    ik = ik_model(RobotConfig())
    d = mujoco.MjData(ik)
    mujoco.mj_kinematics(ik, d)
    flange = d.xpos[ik.body("flange").id]
    assert np.allclose(flange, [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-9)


def test_noise_switch_turns_off_depth_noise_and_tactile_dropout():
    env = SimEnv("peg", small_config(noise=False))
    assert env.camera.config.noise is False and env.tactile.config.dropout_rate == 0.0
    frame = env.reset(4, seed=9)
    hold = frame["robot/state"].astype(float)
    depth0 = frame["camera/depth"]
    for _ in range(5):
        frame = env.step(hold)
        assert frame["tactile/valid"].all()
    # a still scene renders the same noise-free depth image again
    assert np.array_equal(frame["camera/depth"], depth0)
