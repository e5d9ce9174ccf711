"""Expert replay and closed loop from a demonstration's start, on one
scripted demonstration per task (Paper §IV-B scripted experts)."""

from __future__ import annotations

import numpy as np
import pytest

from tacit_pipeline.episodes.format import read_episode, write_episode
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.expert import generate_demo
from tacit_pipeline.sim.replay import REPLAY_ARRAYS, replay_episode, small_camera

# Tolerances of a replay from the stored episode. MuJoCo is bit-exact given the same float64
# actions (test_replay_is_deterministic_and_camera_free), but the format stores actions as
# float32 (rounding ~6e-8 relative) while the expert drove the env with float64 targets, and
# contact amplifies that. Measured on the 20 demonstrations of the make-run schedule
# (benchmarks.expert_replay): joints <= 3.9e-3 rad (peg, fingers on the peg), palm <= 0.05 mm,
# final object <= 1.2 mm, every outcome reproduced. The tolerances below sit 2.5-20x above
# that and far below what a wrong start gives (another seed: object 2-11 mm off at frame 0,
# joints 0.01-1 rad off) or what the task resolves (150 mm reach radius, 180 mm basket).
JOINT_TOL_RAD = 1e-2
PALM_TOL_MM = 1.0
OBJECT_TOL_MM = 5.0


def small_config() -> SimConfig:
    return SimConfig(camera=CameraConfig(width=64, height=36))


@pytest.fixture(scope="module", params=[("ball", 0, 11), ("peg", 1, 13)], ids=lambda p: p[0])
def stored_demo(request, tmp_path_factory):
    """A scripted demonstration written and read back (float32 actions and state, as stored)."""
    task, placement, seed = request.param
    ep = generate_demo(task, placement, seed, small_config())
    path = write_episode(tmp_path_factory.mktemp(task), ep)
    return read_episode(path, arrays=REPLAY_ARRAYS | {"camera/depth"})


@pytest.mark.slow
def test_replay_reproduces_outcome_joints_palm_and_object(stored_demo):
    ep = stored_demo
    r = replay_episode(ep)
    assert r.recorded_success is True and r.replayed_success is True and r.outcome_matches
    assert r.n_frames == ep.n_frames and r.joint_error.shape == r.palm_error_mm.shape == (ep.n_frames,)
    # frame 0 is the reset frame: same placement, seed and settling, stored as float32
    assert r.joint_error[0] == 0.0
    assert r.joint_error_max_rad < JOINT_TOL_RAD
    assert r.palm_error_max_mm < PALM_TOL_MM and r.object_error_final_mm < OBJECT_TOL_MM
    assert r.object_error_mm.shape == (ep.n_frames,) and r.object_error_mm[0] < 1e-3  # same settled reset


@pytest.mark.slow
def test_replay_is_deterministic_and_camera_free(stored_demo):
    """Two replays are bit-identical, and the camera resolution does not enter the physics
    (so the benchmark may replay with a small camera)."""
    a = replay_episode(stored_demo)
    b = replay_episode(stored_demo, small_camera(width=16, height=9))
    assert np.array_equal(a.joint_error, b.joint_error) and np.array_equal(a.palm_error_mm, b.palm_error_mm)
    assert np.array_equal(a.object_error_mm, b.object_error_mm)


@pytest.mark.slow
def test_replay_detects_a_wrong_seed(stored_demo):
    """A replay from another seed starts the object elsewhere (seeded placement jitter,
    +-6 mm per axis): the comparison must see it from frame 0."""
    ep = stored_demo
    ep_wrong = type(ep)(**{**ep.__dict__, "attrs": {**ep.attrs, "seed": int(ep.attrs["seed"]) + 1}})
    r = replay_episode(ep_wrong)
    assert r.object_error_mm[0] > 1.0  # 5.6 mm (ball), 5.9 mm (peg) for these demos


@pytest.mark.slow
def test_replay_bad_input_names_episode_and_field(stored_demo):
    ep = stored_demo
    heldout = type(ep)(**{**ep.__dict__, "placement": -1})
    with pytest.raises(ValueError, match=f"episode {ep.episode_id}: field 'placement'"):
        replay_episode(heldout)
    robot = type(ep)(**{**ep.__dict__, "source": "robot"})
    with pytest.raises(ValueError, match=f"episode {ep.episode_id}: attribute 'seed'"):
        replay_episode(robot)


@pytest.mark.slow
def test_replay_of_a_varied_start_takes_the_recordings_jitter(tmp_path):
    """A demonstration recorded with start-pose variation replays from its own reset pose even
    when the caller's config (here the small camera, jitter 0) says nothing about it."""
    cfg = small_config()
    cfg.start_arm_jitter = 0.08
    ep = read_episode(write_episode(tmp_path, generate_demo("ball", 3, 17, cfg)), arrays=REPLAY_ARRAYS)
    assert ep.attrs["start_arm_jitter"] == 0.08
    r = replay_episode(ep, small_camera())
    assert r.joint_error[0] == 0.0 and r.outcome_matches
    assert r.joint_error_max_rad < JOINT_TOL_RAD and r.palm_error_max_mm < PALM_TOL_MM


def test_replay_benchmark_refuses_roots_without_episodes(tmp_path):
    from benchmarks.expert_replay import run

    with pytest.raises(ValueError, match="found none"):
        run([tmp_path])
