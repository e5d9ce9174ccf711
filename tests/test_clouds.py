"""Camera clouds and taxels: unprojection, crop, voxel filter, FPS, six-channel cloud."""
from __future__ import annotations

import numpy as np
import pytest

from tacit_pipeline.labels.camera_points import crop_box, cropped_world_points, transform_points, unproject_depth
from tacit_pipeline.labels.clouds import CloudConfig, episode_clouds, frame_clouds
from tacit_pipeline.labels.downsample import farthest_point_sample, voxel_filter
from tacit_pipeline.labels.taxels import six_channel_cloud, tactile_world_points
from tests.label_factories import (
    DEPTH_SCALE,
    EXTRINSIC,
    SPHERE_CENTRE,
    SPHERE_RADIUS,
    K,
    make_episode,
    render_depth,
    schedule,
)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_unprojection_round_trip_with_known_K_and_extrinsic():
    Kx = np.array([[500.0, 0.0, 4.0], [0.0, 400.0, 3.0], [0.0, 0.0, 1.0]])
    depth = np.zeros((6, 8), dtype=np.uint16)
    pixels = [(0, 0, 1000), (5, 7, 2000), (3, 4, 1500)]  # (v, u, depth units)
    for v, u, d in pixels:
        depth[v, u] = d
    cam = unproject_depth(depth, 0.001, Kx)
    expected_cam = np.array([[(u - 4.0) * d / 1000 / 500.0, (v - 3.0) * d / 1000 / 400.0, d / 1000]
                             for v, u, d in sorted(pixels)])
    np.testing.assert_allclose(cam, expected_cam, atol=1e-12)  # row-major order, zeros dropped

    T = np.eye(4)
    T[:3, :3] = _rot_z(np.pi / 2)
    T[:3, 3] = [0.1, -0.2, 0.3]
    world = transform_points(T, cam)
    np.testing.assert_allclose(world, expected_cam @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    # and back: projecting the world points with the inverse extrinsic and K gives the pixels
    back = transform_points(np.linalg.inv(T), world)
    uvw = back @ Kx.T
    np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], [[u, v] for v, u, _ in sorted(pixels)], atol=1e-9)


def test_rendered_scene_unprojects_onto_table_and_sphere():
    world = transform_points(EXTRINSIC, unproject_depth(render_depth(), DEPTH_SCALE, K))
    on_table = np.abs(world[:, 2]) < 1e-3
    on_sphere = np.abs(np.linalg.norm(world - SPHERE_CENTRE, axis=1) - SPHERE_RADIUS) < 2e-3
    assert world.shape == (48 * 64, 3)
    assert np.all(on_table | on_sphere)
    assert on_sphere.sum() > 20


def test_crop_box_is_closed_and_axis_aligned():
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0001, 0.5, 0.5], [0.5, -0.1, 0.5]])
    np.testing.assert_array_equal(crop_box(pts, (0, 0, 0), (1, 1, 1)), pts[:2])


def test_voxel_filter_means_per_voxel_in_sorted_order():
    pts = np.array([[0.012, 0.001, 0.001], [0.0005, 0.0005, 0.0005], [0.0045, 0.0045, 0.0045], [0.014, 0.003, 0.001]])
    out = voxel_filter(pts, 0.005)
    np.testing.assert_allclose(out, [[0.0025, 0.0025, 0.0025], [0.013, 0.002, 0.001]])
    np.testing.assert_array_equal(voxel_filter(pts[::-1], 0.005), out)  # input order does not matter


def test_fps_is_deterministic_spreads_and_pads():
    rng = np.random.default_rng(3)
    cluster = rng.normal(0.0, 0.001, size=(200, 3))
    corners = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    pts = np.concatenate([cluster, corners])
    a = farthest_point_sample(pts, 5, start_idx=0, height=3)
    b = farthest_point_sample(pts, 5, start_idx=0, height=3)
    np.testing.assert_array_equal(a, b)
    assert set(range(200, 204)) <= set(a.tolist())
    assert len(set(a.tolist())) == 5
    three = farthest_point_sample(pts[:3], 3)
    assert sorted(three.tolist()) == [0, 1, 2]
    np.testing.assert_array_equal(farthest_point_sample(pts[:3], 7), np.resize(three, 7))  # cyclic padding
    # a smaller sample is the prefix of a larger one from the same start (exact FPS)
    np.testing.assert_array_equal(farthest_point_sample(pts, 3, 0, 3), farthest_point_sample(pts, 50, 0, 3)[:3])


def test_frame_clouds_shapes_and_policy_points_belong_to_label_cloud():
    cfg = CloudConfig(n_camera=600, n_dp3=1500)
    q, cam, dp3 = frame_clouds(render_depth(), DEPTH_SCALE, K, EXTRINSIC, cfg)
    assert cam.shape == (600, 3) and dp3.shape == (1500, 3)
    assert q.shape[0] > 1500
    qset = {tuple(p) for p in q.tolist()}
    assert all(tuple(p) in qset for p in cam.tolist())
    q2, cam2, dp32 = frame_clouds(render_depth(), DEPTH_SCALE, K, EXTRINSIC, cfg)
    np.testing.assert_array_equal(cam, cam2)
    np.testing.assert_array_equal(dp3, dp32)


def test_empty_cloud_after_crop_names_episode_and_frame():
    cfg = CloudConfig(crop_min=(5.0, 5.0, 5.0), crop_max=(6.0, 6.0, 6.0))
    with pytest.raises(ValueError, match=r"episode ep-7, frame 3: .*empty cloud"):
        frame_clouds(render_depth(), DEPTH_SCALE, K, EXTRINSIC, cfg, episode_id="ep-7", frame=3)
    with pytest.raises(ValueError, match="episode ep-7, frame 0"):
        frame_clouds(np.zeros((4, 4), np.uint16), DEPTH_SCALE, K, EXTRINSIC, CloudConfig(), "ep-7", 0)


def test_tactile_world_points_compose_pose_calibration_and_grid():
    poses = np.tile(np.eye(4), (2, 4, 1, 1))
    poses[1, 2, :3, :3] = _rot_z(np.pi / 2)
    poses[1, 2, :3, 3] = [0.5, 0.0, 0.2]
    s2f = np.tile(np.eye(4), (3, 1, 1))
    s2f[:, :3, 3] = [0.0, 0.0, 0.01]
    grid = np.zeros((20, 15, 3))
    grid[0, 1] = [0.001, 0.002, 0.0]
    pts = tactile_world_points(poses, s2f, grid, np.array([0, 1, 2]))
    assert pts.shape == (2, 3, 300, 3)
    # frame 1, stream 2 (fingertip 2), taxel (0, 1): R (x + offset) + t
    np.testing.assert_allclose(pts[1, 2, 1], [0.5 - 0.002, 0.001, 0.21], atol=1e-12)
    np.testing.assert_allclose(pts[0, 0, 1], [0.001, 0.002, 0.01], atol=1e-12)


def test_six_channel_cloud_layout():
    cam = np.ones((4, 3))
    tac = np.full((2, 3), 2.0)
    out = six_channel_cloud(cam, tac, np.array([0.3, 0.7]))
    assert out.dtype == np.float32 and out.shape == (6, 6)
    np.testing.assert_array_equal(out[:4, 3:], [[0, 1, 0]] * 4)
    np.testing.assert_allclose(out[4:, 3:], [[0.3, 0, 1], [0.7, 0, 1]])
    np.testing.assert_array_equal(out[:4, :3], cam)
    with pytest.raises(ValueError, match="tactile/force"):
        six_channel_cloud(cam, tac, np.zeros(3))


def test_observation_from_frame_equals_episode_labels_frame():
    from tacit_pipeline.episodes.format import ARRAYS
    from tacit_pipeline.labels.observation import episode_calibration, episode_labels, observation_from_frame

    ep = make_episode(schedule(12, 3, [(4, 9, 1, 30)]))
    lb = episode_labels(ep)
    t = 6
    frame = {path: getattr(ep, attr)[t] for path, attr in ARRAYS.items()
             if path.split("/")[0] in ("camera", "tactile", "robot")
             and getattr(ep, attr).ndim and getattr(ep, attr).shape[0] == ep.n_frames}
    obs = observation_from_frame(frame, episode_calibration(ep))
    np.testing.assert_array_equal(obs["point_cloud"], lb.point_cloud[t])
    np.testing.assert_array_equal(obs["dp3_point_cloud"], lb.dp3_points[t])
    np.testing.assert_array_equal(obs["agent_pos"], lb.agent_pos[t])
    assert obs["point_cloud"].shape == (600 + 900, 6)
    assert obs["point_cloud"][600:, 3].sum() == pytest.approx(30 * 0.5)


def test_fused_world_points_equal_the_composition():
    depth = render_depth(scale=2)
    depth[::7, ::5] = 0  # holes
    K2 = K.copy()
    K2[:2] *= 2
    box = ((0.0, -0.2, -0.01), (0.3, 0.2, 0.05))
    fused = cropped_world_points(depth, DEPTH_SCALE, K2, EXTRINSIC, *box)
    composed = crop_box(transform_points(EXTRINSIC, unproject_depth(depth, DEPTH_SCALE, K2)), *box)
    assert fused.shape == composed.shape and fused.shape[0] > 100
    np.testing.assert_allclose(fused, composed, atol=1e-12)
    with pytest.raises(ValueError, match="camera/extrinsic"):
        cropped_world_points(depth, DEPTH_SCALE, K2, np.eye(3), *box)


def test_optional_outlier_removal_drops_an_isolated_return():
    depth = render_depth()
    depth[2, 2] = 300  # a lone return 0.3 m above the table
    plain, _, _ = frame_clouds(depth, DEPTH_SCALE, K, EXTRINSIC, CloudConfig())
    cleaned, _, _ = frame_clouds(depth, DEPTH_SCALE, K, EXTRINSIC, CloudConfig(outlier_removal=True))
    assert np.any(plain[:, 2] > 0.25)
    assert not np.any(cleaned[:, 2] > 0.25)
    assert cleaned.shape[0] >= plain.shape[0] - 50


def _per_frame_clouds(depth, scale, Kx, E, cfg):
    """The per-frame reference composition: fused unprojection + crop, voxel filter, FPS."""
    q = voxel_filter(cropped_world_points(depth, scale, Kx, E, cfg.crop_min, cfg.crop_max), cfg.voxel_size)
    idx = farthest_point_sample(q, max(cfg.n_camera, cfg.n_dp3), cfg.fps_start_idx, cfg.fps_height)
    return q, q[idx[: cfg.n_camera]], q[idx[: cfg.n_dp3]]


def _moving_sphere_frames(n: int = 5) -> np.ndarray:
    frames = []
    for t in range(n):
        d = render_depth(centre=SPHERE_CENTRE + np.array([0.01 * t, -0.005 * t, 0.0]), scale=2)
        d[(3 * t) % 7 :: 7, ::5] = 0  # holes, different per frame
        frames.append(d)
    return np.stack(frames)


def test_episode_clouds_equal_the_per_frame_composition_bit_for_bit():
    depth = _moving_sphere_frames()
    K2 = K.copy()
    K2[:2] *= 2
    tilt = np.eye(4)
    tilt[:3, :3] = _rot_z(0.3) @ np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.2), -np.sin(0.2)],
                                           [0.0, np.sin(0.2), np.cos(0.2)]])
    tilt[:3, 3] = [0.02, -0.01, 0.0]
    for E in (EXTRINSIC, tilt @ EXTRINSIC):  # straight down (rays with exact zero components) and tilted
        # a box whose faces pass exactly through recorded points (the closed box keeps them)
        w = cropped_world_points(depth[0], DEPTH_SCALE, K2, E, (-9.0,) * 3, (9.0,) * 3)
        core = w[np.all(np.abs(w[:, :2] - np.median(w[:, :2], axis=0)) < 0.06, axis=1)]
        lo, hi = tuple(core.min(axis=0).tolist()), tuple(core.max(axis=0).tolist())
        kept = crop_box(w, lo, hi)
        # points on every face
        assert all(np.any(kept[:, d] == lo[d]) and np.any(kept[:, d] == hi[d]) for d in range(3))
        boxes = [(lo, hi), ((-0.2, -0.2, 0.003), (0.3, 0.2, 0.1))]
        for (bmin, bmax), voxel, dtype in [(b, 0.005, np.uint16) for b in boxes] + [(boxes[0], 1e-7, np.uint16),
                                                                                    (boxes[1], 0.005, np.float64)]:
            # voxel 1e-7 m: the joint voxel key would overflow int64 (per-frame fallback);
            # float depth: no uint16 depth window (every return is unprojected)
            cfg = CloudConfig(crop_min=bmin, crop_max=bmax, voxel_size=voxel, n_camera=40, n_dp3=90,
                              batch_pixels=2 * depth.shape[1] * depth.shape[2])  # chunks of 2 frames, last one short
            frames = depth.astype(dtype)
            got = episode_clouds(frames, DEPTH_SCALE, K2, E, cfg)
            clouds = got.label_clouds()
            assert len(clouds) == depth.shape[0] and got.camera.shape == (depth.shape[0], 40, 3)
            for t in range(depth.shape[0]):
                q, cam, dp3 = _per_frame_clouds(frames[t], DEPTH_SCALE, K2, E, cfg)
                assert q.shape[0] > 90 and got.label_sizes[t] == q.shape[0]
                assert clouds[t].tobytes() == q.tobytes()
                assert got.camera[t].tobytes() == cam.tobytes() and got.dp3[t].tobytes() == dp3.tobytes()
        one = frame_clouds(depth[3], DEPTH_SCALE, K2, E, cfg)  # the live path is the one-frame case
        ref = _per_frame_clouds(depth[3].astype(np.float64), DEPTH_SCALE, K2, E, cfg)
        assert all(a.tobytes() == b.tobytes() for a, b in zip(one, ref))


def test_episode_clouds_name_the_first_empty_frame():
    depth = _moving_sphere_frames(4)
    depth[2] = 0
    depth[3] = 0
    K2 = K.copy()
    K2[:2] *= 2
    with pytest.raises(ValueError, match=r"episode ep-9, frame 2: field 'camera/depth'.*empty cloud"):
        episode_clouds(depth, DEPTH_SCALE, K2, EXTRINSIC, CloudConfig(batch_pixels=1), episode_id="ep-9")
