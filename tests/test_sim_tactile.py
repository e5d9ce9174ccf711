"""Gel tactile sensor: patch geometry, force sharing, dropout statistics, calibration."""
import mujoco
import numpy as np
import pytest

from tacit_pipeline.sim.tactile import (
    DropoutChain,
    TactileConfig,
    TactileSensor,
    dropout_transition_probs,
    share_force,
    taxel_grid,
    taxels_to_world,
)

PAD_Z = 0.1  # world height of the gel surface at qpos0 (pad normal = world +z)
R = 0.015  # pressing sphere radius
RECESS = 0.0015  # collision surface behind the gel surface

# The pad site is turned 90 deg about z: sensor +x (20 rows, 28 mm) runs along world +y.
SCENE = f"""
<mujoco>
  <option gravity="0 0 0"/>
  <worldbody>
    <geom name="decoy" type="box" size="0.003 0.003 0.003" pos="0.006 0.009 {PAD_Z}" group="1"
          contype="0" conaffinity="0"/>
    <body name="finger" pos="0 0 {PAD_Z}">
      <joint name="knuckle" type="hinge" axis="0 1 0" pos="0 0 -0.03"/>
      <geom name="phalanx" type="capsule" size="0.008 0.012" pos="0 0 -0.025" euler="90 0 0" group="1"/>
      <geom name="pad" type="box" size="0.0105 0.014 0.004" pos="0 0 {-RECESS - 0.004}" group="1"/>
      <site name="index_pad" pos="0 0 0" euler="0 0 90"/>
      <site name="index_tip" pos="0.004 0 -0.006" euler="20 10 0"/>
    </body>
    <body name="ball" pos="0 0 0">
      <joint name="ball_x" type="slide" axis="1 0 0"/>
      <joint name="ball_y" type="slide" axis="0 1 0"/>
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="{R}" group="2" mass="0.05"/>
    </body>
  </worldbody>
</mujoco>
"""


def _setup(config=None):
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    sensor = TactileSensor(model, ["index_pad"], ["index_tip"], config or TactileConfig(dropout_rate=0.0))
    return model, data, sensor


def _place_ball(model, data, x, y, intrusion):
    """Ball centre so that its lowest point is ``intrusion`` below the gel surface."""
    data.qpos[:] = 0
    data.qpos[model.joint("ball_x").qposadr[0]] = x
    data.qpos[model.joint("ball_y").qposadr[0]] = y
    data.qpos[model.joint("ball_z").qposadr[0]] = PAD_Z + R - intrusion
    mujoco.mj_forward(model, data)
    return np.array([x, y, PAD_Z + R - intrusion])


def _pad_normal_force(model, data):
    pad = model.geom("pad").id
    total, f = 0.0, np.zeros(6)
    for i in range(data.ncon):
        if pad in (data.contact.geom1[i], data.contact.geom2[i]):
            mujoco.mj_contactForce(model, data, i, f)
            total += f[0]
    return total


def test_taxel_grid_layout():
    g = taxel_grid(TactileConfig())
    assert g.shape == (20, 15, 3)
    np.testing.assert_allclose(np.diff(g[:, 0, 0]), 0.0014)  # rows along x, 28 mm / 20
    np.testing.assert_allclose(np.diff(g[0, :, 1]), 0.0014)  # cols along y, 21 mm / 15
    np.testing.assert_allclose(g.reshape(-1, 3).mean(axis=0), 0.0, atol=1e-15)
    assert g[-1, 0, 0] == pytest.approx(0.014 - 0.0007) and np.all(g[..., 2] == 0)


def test_finds_recessed_pad_geom_not_phalanx():
    model, _, sensor = _setup()
    assert sensor.pad_geom_ids == [model.geom("pad").id]


def test_sphere_patch_matches_analytic_contact_patch():
    model, data, sensor = _setup()
    c = sensor.config
    intrusion = 0.003
    centre = _place_ball(model, data, 0.0, 0.0, intrusion)
    depth, force, valid = sensor.read(data)
    assert depth.shape == (1, 20, 15) and depth.dtype == np.float32 and force.dtype == np.float32
    assert valid.tolist() == [True]
    # exact gel depth: height of the sphere's lower surface above the gel back face
    world = taxels_to_world(np.eye(4), sensor.pad_poses(data)[0], sensor.taxel_positions)
    r2 = np.sum((world[..., :2] - centre[:2]) ** 2, axis=-1)
    surface = centre[2] - np.sqrt(np.clip(R**2 - r2, 0, None))
    expected = np.where(r2 < R**2, np.minimum(surface - (PAD_Z - c.rest_depth), c.rest_depth), c.rest_depth)
    np.testing.assert_allclose(depth[0], expected, atol=1e-6)
    # active count vs the analytic patch: disk where the sphere is deeper than rest - active
    active = depth[0] < c.active_depth
    a2 = R**2 - (R - intrusion + (c.rest_depth - c.active_depth)) ** 2
    pitch_area = (c.pad_length / c.rows) * (c.pad_width / c.cols)
    assert active.sum() == pytest.approx(np.pi * a2 / pitch_area, rel=0.1)
    # centroid of active taxels lies on (within 10 mm of) the sphere surface
    centroid = world[active].mean(axis=0)
    assert abs(np.linalg.norm(centroid - centre) - R) < 0.01
    np.testing.assert_allclose(centroid[:2], centre[:2], atol=1e-4)


def test_patch_moves_along_sensor_x_with_world_y():
    model, data, sensor = _setup()
    _place_ball(model, data, 0.0, 0.005, 0.003)
    depth, _, _ = sensor.read(data)
    active = depth[0] < sensor.config.active_depth
    local = sensor.taxel_positions[active].mean(axis=0)
    np.testing.assert_allclose(local[:2], [0.005, 0.0], atol=7e-4)  # site x = world y


def test_forces_sum_to_mujoco_normal_force_and_follow_indentation():
    model, data, sensor = _setup()
    _place_ball(model, data, 0.002, -0.001, 0.003)
    depth, force, _ = sensor.read(data)
    fn = _pad_normal_force(model, data)
    assert fn > 0
    assert force.sum() == pytest.approx(fn, rel=1e-5)
    indent = sensor.config.rest_depth - depth[0].astype(np.float64)
    pressed = indent > 1e-4
    ratio = force[0][pressed] / indent[pressed]
    np.testing.assert_allclose(ratio, ratio.mean(), rtol=1e-3)
    assert np.all(force[0][indent == 0] == 0)


def test_no_contact_reads_rest_and_zero_force():
    model, data, sensor = _setup()
    _place_ball(model, data, 0.0, 0.0, -0.02)  # 2 cm above the gel
    depth, force, valid = sensor.read(data)
    # the robot-group decoy intruding into the gel is never sensed
    assert np.all(depth == np.float32(sensor.config.rest_depth))
    assert np.all(force == 0) and valid.all()
    # touching the gel surface without passing the activation depth: no active taxel
    _place_ball(model, data, 0.0, 0.0, 0.0003)
    depth, _, _ = sensor.read(data)
    assert not np.any(depth < sensor.config.active_depth) and np.any(depth < sensor.config.rest_depth)


def test_share_force_conserves_total_and_falls_back_to_contact_taxel():
    ind = np.zeros((20, 15))
    ind[3, 4], ind[3, 5] = 1e-3, 3e-3
    f = share_force(2.0, ind, fallback_index=0)
    assert f.sum() == pytest.approx(2.0) and f[3, 5] == pytest.approx(1.5)
    f = share_force(2.0, np.zeros((20, 15)), fallback_index=17)
    assert f.flat[17] == 2.0 and f.sum() == 2.0
    assert np.all(share_force(0.0, ind, 0) == 0)


def test_dropout_chain_statistics_match_config():
    for rate, burst, steps in ((0.01, 3.0, 60000), (0.1, 5.0, 20000)):
        chain = DropoutChain(3, rate, burst, np.random.default_rng(11))
        invalid = ~np.array([chain.step() for _ in range(steps)])  # (T, S)
        assert invalid.mean() == pytest.approx(rate, rel=0.2)
        lengths = []
        for s in range(3):
            x = np.concatenate([[0], invalid[:, s].astype(int), [0]])
            starts, ends = np.flatnonzero(np.diff(x) == 1), np.flatnonzero(np.diff(x) == -1)
            lengths.extend(ends - starts)
        assert np.mean(lengths) == pytest.approx(burst, rel=0.15)


def test_dropout_probabilities_and_bad_config():
    p_enter, p_exit = dropout_transition_probs(0.01, 3.0)
    assert p_exit == pytest.approx(1 / 3)
    assert p_enter / (p_enter + p_exit) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="dropout_rate"):
        dropout_transition_probs(1.0, 3.0)
    with pytest.raises(ValueError, match="mean_burst"):
        dropout_transition_probs(0.01, 0.5)


def test_invalid_frames_hold_last_values_and_are_seeded():
    model, data, sensor = _setup(TactileConfig(dropout_rate=0.3, mean_burst=2.0))
    runs = []
    for _ in range(2):
        sensor.reset(np.random.default_rng(5))
        frames = []
        for k in range(60):
            _place_ball(model, data, 0.0, 0.0, 0.0005 + 0.00005 * k)  # pressing deeper every frame
            frames.append(sensor.read(data))
        runs.append(frames)
    valid = np.array([f[2][0] for f in runs[0]])
    assert np.array_equal(valid, [f[2][0] for f in runs[1]])
    assert 5 < (~valid).sum() < 40
    last_depth, last_force = np.full((20, 15), sensor.config.rest_depth, np.float32), np.zeros((20, 15), np.float32)
    for depth, force, ok in runs[0]:
        if ok[0]:
            assert not np.array_equal(depth[0], last_depth)  # the press deepened: a fresh reading
        else:
            np.testing.assert_array_equal(depth[0], last_depth)
            np.testing.assert_array_equal(force[0], last_force)
        last_depth, last_force = depth[0], force[0]


def test_sensor_to_fingertip_reproduces_pad_pose():
    model, data, sensor = _setup()
    data.qpos[model.joint("knuckle").qposadr[0]] = 0.7
    mujoco.mj_forward(model, data)
    tip = np.eye(4)
    tip[:3, :3] = data.site("index_tip").xmat.reshape(3, 3)
    tip[:3, 3] = data.site("index_tip").xpos
    assert sensor.sensor_to_fingertip.shape == (1, 4, 4)
    np.testing.assert_allclose(tip @ sensor.sensor_to_fingertip[0], sensor.pad_poses(data)[0], atol=1e-12)
    world = taxels_to_world(tip, sensor.sensor_to_fingertip[0], sensor.taxel_positions)
    pad = sensor.pad_poses(data)[0]
    np.testing.assert_allclose(world, sensor.taxel_positions @ pad[:3, :3].T + pad[:3, 3], atol=1e-12)


def test_bad_sites_raise():
    model = mujoco.MjModel.from_xml_string(SCENE)
    with pytest.raises(ValueError, match="site"):
        TactileSensor(model, ["thumb_pad"], ["thumb_tip"])
    with pytest.raises(ValueError, match="pad_sites/tip_sites"):
        TactileSensor(model, ["index_pad"], [])


def test_table_under_the_pad_is_sensed_only_when_reached():
    xml = SCENE.replace('<worldbody>', '<worldbody><geom name="table" type="box" size="0.3 0.3 0.02" '
                        'pos="0.1 0.05 0.2" euler="0 180 0" group="0" contype="0" conaffinity="0"/>')
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    sensor = TactileSensor(model, ["index_pad"], ["index_tip"], TactileConfig(dropout_rate=0.0))
    table = model.geom("table").id
    c = sensor.config
    for gap in (0.01, -0.002):  # table underside 1 cm above the gel, then 2 mm into it
        model.geom_pos[table, 2] = PAD_Z + gap + 0.02
        _place_ball(model, data, 0.0, 0.0, -0.05)
        depth, _, _ = sensor.read(data)
        expected = c.rest_depth if gap > 0 else c.rest_depth + gap
        np.testing.assert_allclose(depth[0], expected, atol=1e-6)
