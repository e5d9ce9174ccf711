"""Ray-cast RGB-D camera: geometry, noise model, edge dropout, determinism, static cache."""
import mujoco
import numpy as np
import pytest

from tacit_pipeline.labels.camera_points import transform_points, unproject_depth
from tacit_pipeline.sim.camera import (
    CameraConfig,
    RayCamera,
    depth_edges,
    look_at_extrinsic,
    pinhole_intrinsics,
)

SPHERE_C = np.array([0.55, 0.05, 0.10])
SPHERE_R = 0.05

SCENE = f"""
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.2 0.2 0.8 1" group="0"/>
    <geom name="table" type="box" size="0.3 0.4 0.025" pos="0.5 0 0.025" rgba="0.6 0.5 0.3 1" group="0"/>
    <geom name="ghost" type="box" size="0.05 0.05 0.05" pos="0.9 0.025 0.425" rgba="1 1 1 1" group="3"/>
    <body name="ball" pos="{SPHERE_C[0]} {SPHERE_C[1]} {SPHERE_C[2]}">
      <freejoint/>
      <geom name="ball" type="sphere" size="{SPHERE_R}" rgba="1 0 0 1" group="2"/>
    </body>
    <body name="cube" pos="0.45 -0.15 0.09">
      <freejoint/>
      <geom name="cube" type="box" size="0.04 0.04 0.04" rgba="0 1 0 1" group="2"/>
    </body>
    <body name="arm" pos="0.75 -0.3 0.3">
      <geom name="arm" type="capsule" size="0.03 0.1" euler="90 0 0" rgba="0.9 0.9 0.9 1" group="1"/>
    </body>
  </worldbody>
</mujoco>
"""

WALL = """
<mujoco>
  <worldbody>
    <geom name="wall" type="box" size="0.05 5 5" pos="{x} 0 0" rgba="0.7 0.7 0.7 1" group="0"/>
  </worldbody>
</mujoco>
"""

SMALL = dict(width=160, height=100)


def _scene():
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_look_at_is_opencv_rigid_frame():
    pose = look_at_extrinsic((1.25, 0.0, 0.75), (0.55, 0.0, 0.05))
    r = pose[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    forward = np.array([0.55 - 1.25, 0.0, 0.05 - 0.75])
    np.testing.assert_allclose(r[:, 2], forward / np.linalg.norm(forward), atol=1e-12)
    assert r[2, 1] < 0  # image y (down) points down in the world
    # camera on +x looking towards -x: image right is world +y
    assert r[1, 0] == pytest.approx(1.0)


def test_intrinsics_match_field_of_view():
    k = pinhole_intrinsics(424, 240, 87.0)
    # the outermost pixel edges subtend the horizontal field of view
    half = np.degrees(np.arctan((k[0, 2] + 0.5) / k[0, 0]))
    assert 2 * half == pytest.approx(87.0, abs=1e-9)
    assert k[0, 0] == k[1, 1]
    with pytest.raises(ValueError, match="hfov_deg"):
        pinhole_intrinsics(424, 240, 190.0)


def test_noise_free_points_lie_on_true_surfaces():
    model, data = _scene()
    cam = RayCamera(model, CameraConfig(noise=False))
    depth, rgb = cam.render(data)
    assert depth.shape == (240, 424) and depth.dtype == np.uint16
    assert rgb.shape == (240, 424, 3) and rgb.dtype == np.uint8
    _, gid, _ = cam.cast(data)
    # unprojected by the label chain's own functions (stored K and extrinsic), as the issue asks
    pts = np.full(depth.shape + (3,), np.nan)
    pts[depth > 0] = transform_points(cam.extrinsic, unproject_depth(depth, cam.depth_scale, cam.intrinsics))
    ball = gid == model.geom("ball").id
    assert ball.sum() > 200
    err = np.abs(np.linalg.norm(pts[ball] - SPHERE_C, axis=1) - SPHERE_R)
    assert err.max() < 0.002
    floor = gid == model.geom("floor").id
    assert floor.sum() > 1000 and np.abs(pts[floor][:, 2]).max() < 0.002
    table_top = (gid == model.geom("table").id) & (np.abs(pts[..., 2] - 0.05) < 0.003)
    assert table_top.sum() > 1000
    # the group-3 helper in front of the ball is never seen
    assert not np.any(gid == model.geom("ghost").id)
    # colour is registered to depth: ball pixels are red, cube pixels green
    assert np.all(rgb[ball][:, 0] > rgb[ball][:, 1])
    cube = gid == model.geom("cube").id
    assert cube.sum() > 50 and np.all(rgb[cube][:, 1] > rgb[cube][:, 0])
    # z-depth is along the optical axis, and no-return pixels are 0 (none here: floor everywhere)
    assert np.all(depth > 0)


def test_depth_noise_grows_with_square_of_range():
    sig = {}
    for z in (0.8, 1.6):
        model = mujoco.MjModel.from_xml_string(WALL.format(x=-(z + 0.05)))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        cfg = CameraConfig(eye=(0, 0, 0), target=(-1, 0, 0), noise=True, edge_dropout=0.0, **SMALL)
        cam = RayCamera(model, cfg)
        depth, _ = cam.render(data, rng=np.random.default_rng(3))
        clean, _, _ = cam.cast(data)
        err = depth.astype(np.float64) * cfg.depth_scale - clean
        sig[z] = err.std()
        assert sig[z] == pytest.approx(cfg.depth_noise_coeff * z**2, rel=0.1)
        assert abs(err.mean()) < 0.2 * sig[z]
    assert sig[1.6] / sig[0.8] == pytest.approx(4.0, rel=0.15)


def test_edge_dropout_hits_only_depth_discontinuities():
    model, data = _scene()
    base = dict(depth_noise_coeff=0.0)
    cam_off = RayCamera(model, CameraConfig(noise=False))
    clean = cam_off.render(data)[0]
    z, _, _ = cam_off.cast(data)
    edges = depth_edges(z, CameraConfig().edge_threshold)
    assert 200 < edges.sum() < 0.05 * edges.size
    all_drop = RayCamera(model, CameraConfig(noise=True, edge_dropout=1.0, **base)).render(data, rng=1)[0]
    assert np.all(all_drop[edges] == 0)
    np.testing.assert_array_equal(all_drop[~edges], clean[~edges])
    half = RayCamera(model, CameraConfig(noise=True, edge_dropout=0.5, **base)).render(data, rng=2)[0]
    frac = np.mean(half[edges] == 0)
    assert 0.4 < frac < 0.6
    np.testing.assert_array_equal(half[~edges], clean[~edges])


def test_depth_edges_marks_both_sides_of_a_step():
    z = np.ones((4, 6))
    z[:, 3:] = 2.0
    z[0, 0] = np.nan
    e = depth_edges(z, 0.05)
    assert e[1:, 2].all() and e[1:, 3].all()
    assert not e[1:, [1, 4]].any()
    assert e[0, 1] and e[1, 0] and not e[0, 0]  # beside a no-return pixel; no-return itself is not a hit


def test_noise_is_deterministic_with_seed():
    model, data = _scene()
    cam = RayCamera(model, CameraConfig(**SMALL))
    a = cam.render(data, rng=np.random.default_rng(7))
    b = cam.render(data, rng=np.random.default_rng(7))
    c = cam.render(data, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.any(a[0] != c[0])
    np.testing.assert_array_equal(a[1], c[1])  # colour carries no noise


def test_cached_static_cast_equals_full_cast_as_objects_move():
    model, data = _scene()
    fast = RayCamera(model, CameraConfig(noise=False, cache_static=True))
    full = RayCamera(model, CameraConfig(noise=False, cache_static=False))
    ball_q = model.jnt_qposadr[model.body("ball").jntadr[0]]
    for dx in (0.0, -0.12, 0.2):
        data.qpos[ball_q] = SPHERE_C[0] + dx
        mujoco.mj_forward(model, data)
        d_fast, rgb_fast = fast.render(data)
        d_full, rgb_full = full.render(data)
        np.testing.assert_array_equal(d_fast, d_full)
        np.testing.assert_array_equal(rgb_fast, rgb_full)
    # a moved static geom invalidates the cache
    model.geom_pos[model.geom("table").id, 1] += 0.1
    mujoco.mj_forward(model, data)
    moved = fast.render(data)[0]
    assert np.any(moved != d_fast)
    np.testing.assert_array_equal(moved, full.render(data)[0])
    assert fast._cache is not None and full._cache is None
    assert 0 < fast.dynamic_pixels(data).size < 0.5 * 424 * 240


def test_out_of_range_is_no_return():
    model = mujoco.MjModel.from_xml_string(WALL.format(x=-3.5))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = RayCamera(model, CameraConfig(eye=(0, 0, 0), target=(-1, 0, 0), noise=False, **SMALL))
    depth, rgb = cam.render(data)
    assert np.all(depth == 0)
    assert rgb.max() > 0  # the colour stream still sees the wall


def test_bad_config_raises():
    model, _ = _scene()
    with pytest.raises(ValueError, match="min_range"):
        RayCamera(model, CameraConfig(min_range=2.0, max_range=1.0))
    with pytest.raises(ValueError, match="depth_scale"):
        RayCamera(model, CameraConfig(depth_scale=1e-5))
