"""The simulator's pure task rules without MuJoCo: the quaternion conversion they use is MuJoCo's bit for bit,
and the "moved" rule has one threshold shared by the stage metrics and the evaluation (Paper §IV-D)."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.sim.rules import peg_bottom_z, quat_to_mat, stacked
from tacit_pipeline.sim.stages import displaced_frames, peg_grid_stages, stage_metrics
from tacit_pipeline.sim.task_config import TaskConfig

CFG = TaskConfig()


def _mujoco(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)


def test_quat_to_mat_is_mujocos_conversion_bit_for_bit():
    rng = np.random.default_rng(0)
    quats = [rng.normal(size=4) for _ in range(20000)]
    quats += [q / np.linalg.norm(q) for q in quats[:5000]]  # unit quaternions, as the simulator's
    quats += [np.array([1.0, 0, 0, 0]) + rng.normal(size=4) * 1e-9 for _ in range(1000)]  # near the identity
    quats += [np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, -0.0, 0.0, -0.0]), np.array([0.0, 1.0, 0, 0]),
              np.array([np.cos(0.3), 0, 0, np.sin(0.3)]), np.round(rng.normal(size=4), 2)]
    bad = [i for i, q in enumerate(quats) if not np.array_equal(quat_to_mat(q), _mujoco(q))]
    assert bad == []
    assert np.array_equal(quat_to_mat([1.0, 0, 0, 0]), np.eye(3))


def test_rules_read_orientation_as_known():
    """A peg (half height 80 mm) lying on its side: its lowest corner is its half width (20 mm) below the centre;
    a cube tilted 0.3 rad about x is beyond the 0.2 rad stacking tolerance."""
    side = np.array([0.5, 0.0, 0.1, np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
    assert peg_bottom_z(side, CFG) == pytest.approx(0.1 - CFG.peg_half[0])
    base = np.array([0.4, 0.0, CFG.cube_half, 1.0, 0, 0, 0])
    up = np.array([0.4, 0.0, 3 * CFG.cube_half, 1.0, 0, 0, 0])
    tilted = np.array([0.4, 0.0, 3 * CFG.cube_half, np.cos(0.15), np.sin(0.15), 0, 0])
    assert stacked(base, up, CFG) and not stacked(base, tilted, CFG)


def test_moved_has_one_threshold_for_stages_and_summary():
    assert ev.EvalConfig().moved_threshold == CFG.moved_threshold == 0.020
    t = np.zeros((5, 3))
    t[:, 0] = [0.0, 0.005, 0.019, 0.021, 0.0]  # over 20 mm at frame 3 only
    assert displaced_frames(t, CFG.moved_threshold).tolist() == [False, False, False, True, False]
    assert np.array_equal(ev.moved_frames(t), displaced_frames(t, CFG.moved_threshold))
    poses = np.zeros((5, 1, 7))
    poses[:, 0, :3], poses[:, 0, 3] = t, 1.0
    assert peg_grid_stages(poses, CFG) == {"peg_moved": True} == stage_metrics("peg_grid", poses, CFG)
    assert peg_grid_stages(poses[:3], CFG) == {"peg_moved": False}
    with pytest.raises(ValueError, match=r"field 'obj': expected a non-empty \(T, 3\) array"):
        displaced_frames(np.zeros((0, 3)), CFG.moved_threshold)
