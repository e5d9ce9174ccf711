"""Closed loop from a demonstration's start: hand-built policies whose
answer is known, on one scripted ball demonstration."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tacit_pipeline.episodes.format import write_episode
from tacit_pipeline.evaluation.demo_start import (
    DemoStartConfig,
    deviation_at_times,
    first_exceedance_time,
    palm_deviation_mm,
    plot_demo_start,
    run_from_demo_start,
)
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.expert import generate_demo
from tacit_pipeline.sim.robot import home_q

POSITION_TOL_MM = 1.0  # palm: float32-stored actions replay to <= 0.05 mm (test_sim_replay); 1 mm is far above that


def small_config() -> SimConfig:
    return SimConfig(camera=CameraConfig(width=64, height=36))


@pytest.fixture(scope="module")
def demo():
    return generate_demo("ball", 2, 21, small_config())


class ReplayChunks:
    """Returns the demonstration's own recorded actions as chunks: call k (at step
    k * n_action_steps) gets actions [k * n, k * n + horizon), the last one repeated past the end."""

    def __init__(self, actions: np.ndarray, n_action_steps: int = 10, horizon: int = 20):
        self.actions, self.n, self.h, self.k = np.asarray(actions), n_action_steps, horizon, 0
        self.n_action_steps = n_action_steps  # the rollout executes the policy's own chunk length

    def reset(self):
        self.k = 0

    def __call__(self, obs):
        idx = np.minimum(np.arange(self.k * self.n, self.k * self.n + self.h), len(self.actions) - 1)
        self.k += 1
        return {"action": torch.as_tensor(self.actions[idx][None])}


def hold_home(obs):
    """Commands the home pose (where every reset starts) for the whole chunk."""
    return {"action": torch.as_tensor(np.tile(home_q(SimConfig().robot), (1, 20, 1)))}


hold_home.n_action_steps = 10  # executed actions per call, as a policy names them


def no_obs(frame, calib):
    return {}


@pytest.mark.slow
def test_policy_replaying_the_demo_actions_tracks_the_demo(demo):
    r = run_from_demo_start(SimEnv("ball", small_config()), ReplayChunks(demo.action), no_obs, demo)
    assert r.deviation_mm.shape == (demo.n_frames,) and r.deviation_mm[0] == 0.0
    assert r.max_deviation_mm < POSITION_TOL_MM and r.first_exceed_s is None
    assert r.success is True and r.demo_success is True and r.reach is True


@pytest.mark.slow
def test_policy_holding_home_deviates_by_the_demo_palm_displacement(demo):
    cfg = DemoStartConfig(deviation_threshold_mm=100.0)
    r = run_from_demo_start(SimEnv("ball", small_config()), hold_home, no_obs, demo, cfg)
    palm = demo.palm_pose[:, 0, :3, 3]
    displacement = 1e3 * np.linalg.norm(palm - palm[0], axis=1)
    # holding the home targets keeps the palm where the reset settled it (MuJoCo holds it to ~1e-16 m)
    assert np.allclose(r.deviation_mm, displacement, atol=1e-3)
    assert r.max_deviation_mm > 200.0  # the demo carries the ball to the basket: the home hold is far from it
    assert r.first_exceed_s == pytest.approx(demo.time[np.flatnonzero(displacement > 100.0)[0]], abs=1.5 / demo.fps)
    assert r.success is False and r.reach is False
    png = plot_demo_start(r, title="hold home")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_horizon_shortens_the_run(demo):
    cfg = DemoStartConfig(horizon_s=1.0, report_times_s=(0.5, 5.0))
    r = run_from_demo_start(SimEnv("ball", small_config()), hold_home, no_obs, demo, cfg)
    assert len(r.time) == 21 and r.time[-1] == pytest.approx(1.0)
    assert np.isfinite(r.deviation_at_s[0.5]) and np.isnan(r.deviation_at_s[5.0])


def test_trajectory_comparison_functions_with_known_answers():
    t = np.arange(5) / 20.0
    demo = np.zeros((5, 3))
    run = np.array([[0, 0, 0], [0.003, 0.004, 0], [0, 0.06, 0], [0, 0, 0.01], [0.1, 0, 0]], float)
    d = palm_deviation_mm(demo, run)
    assert np.allclose(d, [0.0, 5.0, 60.0, 10.0, 100.0])
    assert first_exceedance_time(t, d, 50.0) == pytest.approx(0.10)
    assert first_exceedance_time(t, d, 100.0) is None  # strictly above
    at = deviation_at_times(t, d, (0.0, 0.12, 1.0))
    assert at[0.0] == 0.0 and at[0.12] == pytest.approx(10.0) and np.isnan(at[1.0])
    with pytest.raises(ValueError, match="palm trajectories"):
        palm_deviation_mm(demo, run[:4])


@pytest.mark.slow
def test_demo_start_diagnostic_loads_a_checkpoint_and_runs_from_the_demo(demo, tmp_path):
    from policies import make_policy
    from policies.checkpoint import CHECKPOINT_FORMAT
    from policies.config import to_dict
    from policies.diagnostics import demo_start_diagnostic
    from policies.normalizer import fit_stats

    torch.manual_seed(0)
    policy = make_policy("a1_dp3", "cpu")
    state = demo.state.astype(np.float32)
    policy.set_normalizer(
        fit_stats(
            {
                "agent_pos": state,
                "action": demo.action,
                "point_xyz": np.array([[0.2, -0.4, 0.0], [1.0, 0.4, 0.6]]),
                "force": np.array([[0.0], [1.0]]),
                "dp3_xyz": np.array([[0.2, -0.4, 0.0], [1.0, 0.4, 0.6]]),
            }
        )
    )
    ckpt = tmp_path / "checkpoint.pt"
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "policy_config": to_dict(policy.config),
            "model": policy.state_dict(),
            "ema": None,
        },
        ckpt,
    )
    path = write_episode(tmp_path / "raw", demo)
    r = demo_start_diagnostic(ckpt, path, DemoStartConfig(horizon_s=0.5))
    assert len(r.time) == 11 and r.deviation_mm[0] == 0.0  # both start from the recorded reset
    assert np.all(np.isfinite(r.deviation_mm)) and r.log["policy"].iloc[0] == "a1_dp3"
    assert int(r.log["replan"].sum()) == 1  # 10 executed actions per replan
    assert set(r.summary()) >= {"first_exceed_s", "deviation_at_1s_mm", "reach", "success"}
