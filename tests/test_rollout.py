"""Closed-loop rollout loop against a fake env and fake policies with known behaviour."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trial, run_trials, trial_seed, write_parquet_atomic

D = 23
REST, PRESSED = 0.0090, 0.0080


class FakeEnv:
    """Object sits at a placement-dependent point (plus seeded jitter); the palm goes to
    action[:3]; tactile activates at ``touch_step``; success from ``success_step`` on."""

    fps = 20

    def __init__(self, touch_step=None, success_step=None):
        self.touch_step, self.success_step = touch_step, success_step
        self.actions: list[np.ndarray] = []
        self.resets: list[tuple[int, int]] = []

    def calibration(self):
        return {"intrinsics": np.eye(3), "extrinsic": np.eye(4)}

    def reset(self, placement, seed):
        self.resets.append((placement, seed))
        jitter = np.random.default_rng(seed).normal(0, 0.005, 3)
        self.obj = np.array([0.5 + 0.05 * placement, -0.1 + 0.02 * placement, 0.05]) + jitter
        self.palm = np.array([0.3, 0.0, 0.3])
        self.k = 0
        return self._frame()

    def step(self, action):
        assert action.shape == (D,)
        self.actions.append(action.copy())
        self.palm = action[:3].copy()
        self.k += 1
        return self._frame()

    def success(self):
        return self.success_step is not None and self.k >= self.success_step

    def object_position(self):
        return self.obj.copy()

    def _frame(self):
        depth = np.full((3, 20, 15), REST, np.float32)
        if self.touch_step is not None and self.k == self.touch_step:
            depth[1, 4, 4] = PRESSED  # one taxel, one frame only
        tips = np.tile(np.eye(4), (4, 1, 1))
        tips[:, :3, 3] = self.palm + np.array([[0.01 * i, 0, 0] for i in range(4)])
        palm = np.eye(4)[None].copy()
        palm[0, :3, 3] = self.palm
        return {"time": self.k / self.fps, "tactile/depth": depth, "tactile/valid": np.ones(3, bool),
                "robot/fingertip_poses": tips, "robot/palm_pose": palm, "robot/state": np.zeros(D, np.float32),
                "palm_seen": self.palm.copy()}


def obs_builder(frame, calib):
    return {"point_cloud": np.zeros((4, 6), np.float32), "agent_pos": np.r_[frame["palm_seen"], np.zeros(D - 3)]}


class FakePolicy:
    """Sends the palm toward the object at 0.2 m per chunk-step target; action[3] encodes
    (call index, position in chunk); draws diffusion noise from the generator. Like a trained
    policy it names its own ``n_action_steps``, which the rollout executes."""

    n_action_steps = 10

    def __init__(self, target, attention=True):
        self.target, self.attention = np.asarray(target, float), attention
        self.calls, self.noise, self.obs = 0, [], []

    def __call__(self, obs, generator=None):
        assert obs["point_cloud"].shape == (1, 4, 6) and obs["point_cloud"].dtype == torch.float32
        self.obs.append(obs["agent_pos"][0, :3].numpy().copy())
        self.noise.append(float(torch.randn(1, generator=generator)))
        a = np.zeros((1, 20, D), np.float32)
        a[0, :, :3] = self.target
        a[0, :, 3] = self.calls * 100 + np.arange(20)
        out = {"action": torch.from_numpy(a)}
        if self.attention:
            out["attention_centroid"] = torch.tensor(self.target, dtype=torch.float32).reshape(1, 1, 3)
            out["attention_peak"] = torch.tensor(self.target + 0.01, dtype=torch.float32).reshape(1, 1, 3)
        self.calls += 1
        return out


META = {"task": "ball", "policy": "tacit", "seed": 1, "trial": 0, "session": 0}


def test_replans_every_ten_actions_and_stops_at_horizon():
    env, pol = FakeEnv(), FakePolicy([0.5, 0.0, 0.05])
    df = run_trial(env, pol, obs_builder, placement=0, seed=7, meta=META)
    assert len(env.actions) == 600 and len(df) == 601  # reset frame + 600 steps
    assert df["time"].iloc[-1] == pytest.approx(30.0) and df["time"].max() <= 30.0
    assert pol.calls == 60
    assert list(df.index[df["replan"]]) == list(range(0, 600, 10))
    executed = np.array([a[3] for a in env.actions])
    expected = np.concatenate([c * 100 + np.arange(10) for c in range(60)])  # first 10 of each chunk
    np.testing.assert_array_equal(executed, expected)
    # each call saw the newest frame: the palm after the previous chunk
    np.testing.assert_allclose(pol.obs[1], [0.5, 0.0, 0.05], atol=1e-6)


def test_noise_redrawn_each_call_and_seeded_per_trial():
    a, b, c = (FakePolicy([0.5, 0, 0.05]) for _ in range(3))
    run_trial(FakeEnv(), a, obs_builder, 0, seed=3, meta=META)
    run_trial(FakeEnv(), b, obs_builder, 0, seed=3, meta=META)
    run_trial(FakeEnv(), c, obs_builder, 0, seed=4, meta=META)
    assert len(set(a.noise)) == len(a.noise) == 60  # a fresh draw at every inference call
    assert a.noise == b.noise  # same trial seed: reproducible
    assert a.noise != c.noise


def test_policy_without_generator_uses_seeded_global_rng_and_restores_it():
    draws = []

    def policy(obs):
        draws.append(float(torch.randn(1)))
        return {"action": np.zeros((1, 20, D), np.float32)}

    torch.manual_seed(123)
    before = torch.get_rng_state().clone()
    cfg = RolloutConfig(horizon_s=2.0, n_action_steps=10)
    run_trial(FakeEnv(), policy, obs_builder, 0, seed=5, meta=META, config=cfg)
    first = list(draws)
    assert torch.equal(torch.get_rng_state(), before)  # caller's RNG untouched
    draws.clear()
    run_trial(FakeEnv(), policy, obs_builder, 0, seed=5, meta=META, config=cfg)
    assert draws == first and len(set(first)) == len(first) == 4


def test_early_stop_on_success_and_trial_level_flag():
    env = FakeEnv(success_step=55)
    df = run_trial(env, FakePolicy([0.5, 0, 0.05]), obs_builder, 0, seed=1, meta=META)
    assert len(env.actions) == 55 and df["step"].iloc[-1] == 55
    assert df["success"].all()
    cfg = RolloutConfig(horizon_s=5.0, stop_on_success=False)
    df2 = run_trial(FakeEnv(success_step=55), FakePolicy([0.5, 0, 0.05]), obs_builder, 0, 1, META, cfg)
    assert len(df2) == 101 and df2["success"].all()
    df3 = run_trial(FakeEnv(), FakePolicy([0.5, 0, 0.05]), obs_builder, 0, 1, META, cfg)
    assert not df3["success"].any()


def test_tactile_flags_and_attention_logging():
    cfg = RolloutConfig(horizon_s=3.0)
    df = run_trial(FakeEnv(touch_step=25), FakePolicy([0.5, 0, 0.05]), obs_builder, 0, 1, META, cfg)
    assert df["tactile_now"].sum() == 1 and df.loc[25, "tactile_now"]
    assert not df.loc[:24, "tactile_active"].any() and df.loc[25:, "tactile_active"].all()
    assert ev.first_activation_index(df["tactile_active"]) == 25
    rep = df["replan"]
    np.testing.assert_allclose(df.loc[rep, ["attn_centroid_x", "attn_centroid_y"]], [[0.5, 0.0]] * rep.sum(), atol=1e-6)
    assert df.loc[~rep, "attn_centroid_x"].isna().all()
    plain = run_trial(FakeEnv(), FakePolicy([0.5, 0, 0.05], attention=False), obs_builder, 0, 1, META, cfg)
    assert plain[[c for c in plain if c.startswith("attn_")]].isna().all().all()
    # the log carries the schema evaluation needs
    s = ev.summarise_trials(df)
    assert len(s) == 1 and s["phase"].iloc[0] in {"pre-arrival", "post-arrival"}


def test_log_feeds_metrics_with_known_answers():
    # palm goes straight to the object's placement centre: reach, small tip distance
    env = FakeEnv()
    obj0 = np.array([0.5, -0.1, 0.05])
    df = run_trial(env, FakePolicy(obj0), obs_builder, 0, seed=2, meta=META, config=RolloutConfig(horizon_s=2.0))
    s = ev.summarise_trials(df).iloc[0]
    assert s["reach"] and s["min_tip_distance"] < 0.05
    np.testing.assert_allclose([s["q_x"], s["q_y"]], obj0[:2], atol=1e-6)
    # a far target never reaches
    df = run_trial(FakeEnv(), FakePolicy([0.0, 0.6, 0.6]), obs_builder, 0, 2, META, RolloutConfig(horizon_s=2.0))
    assert not ev.summarise_trials(df)["reach"].iloc[0]


def test_bad_action_shape_raises():
    def policy(obs):
        return {"action": np.zeros((1, 5, D))}

    with pytest.raises(ValueError, match="action"):
        run_trial(FakeEnv(), policy, obs_builder, 0, 1, META)


def test_run_trials_design_and_parquet(tmp_path):
    cfg = RolloutConfig(horizon_s=0.5)
    envs, seen = [], []

    def factory():
        envs.append(FakeEnv())
        return envs[-1]

    df = run_trials(factory, FakePolicy([0.5, 0, 0.05]), obs_builder, {"task": "peg", "policy": "a2_vt_fusion",
                                                                       "seed": 2},
                    cfg, progress=lambda i, n, info: seen.append((i, n, info["placement"])))
    trials = df.groupby("trial").first()
    assert len(trials) == 30 and len(envs) == 3
    assert trials.groupby(["session", "placement"]).size().eq(2).all()
    assert sorted(trials["placement"].unique()) == [0, 1, 2, 3, 4]
    assert trials["reset_seed"].nunique() == 30  # jitter differs per trial, from the env's reset seed
    assert seen[-1][:2] == (30, 30) and len(seen) == 30
    assert trial_seed(0, 1, 1) == trials.query("session == 0 and placement == 1")["reset_seed"].iloc[1]
    assert (df["task"] == "peg").all() and (df["seed"] == 2).all()
    path = write_parquet_atomic(df, tmp_path / "logs" / "peg.parquet")
    back = pd.read_parquet(path)
    pd.testing.assert_frame_equal(back, df)
    assert [p.name for p in path.parent.iterdir()] == ["peg.parquet"]  # no temp file left


def test_module_policy_gets_generator_only_when_forward_names_it():
    class WithGen(torch.nn.Module):
        def forward(self, obs, generator=None):
            self.got = generator
            return {"action": torch.zeros(1, 20, D)}

    class Plain(torch.nn.Module):
        def forward(self, obs):
            return {"action": torch.zeros(1, 20, D)}

    cfg = RolloutConfig(horizon_s=0.5, n_action_steps=10)
    m = WithGen()
    run_trial(FakeEnv(), m, obs_builder, 0, 1, META, cfg)
    assert isinstance(m.got, torch.Generator)
    assert len(run_trial(FakeEnv(), Plain(), obs_builder, 0, 1, META, cfg)) == 11


def test_attention_recorder_keeps_one_pre_touch_frame():
    from tacit_pipeline.evaluation.attention_recorder import AttentionRecorder

    class WeightPolicy(FakePolicy):
        def __call__(self, obs, generator=None):
            out = super().__call__(obs, generator)
            out["attention_weights"] = torch.full((1, 1, 4), 0.25)
            return out

    def builder(frame, calib):
        obs = obs_builder(frame, calib)
        obs["point_cloud"][:, 0] = frame["time"]  # camera points tagged with the frame time
        return obs

    class RgbEnv(FakeEnv):
        def _frame(self):
            f = super()._frame()
            f["camera/rgb"] = np.zeros((6, 8, 3), np.uint8)
            return f

    env = RgbEnv(touch_step=65)
    rec = AttentionRecorder(env, n_camera=4, at_time=2.6)
    seen = []
    run_trial(env, WeightPolicy([0.5, 0, 0.05]), builder, 0, 1, META, RolloutConfig(horizon_s=5.0),
              on_step=lambda *a: (seen.append(a[0]), rec(*a)))
    assert seen == list(range(101))  # called on every logged frame
    ex = rec.example
    assert ex["time"] == pytest.approx(3.0) and ex["step"] == 60  # first replanning frame >= 2.6 s
    np.testing.assert_allclose(ex["camera_points"][:, 0], 3.0)
    assert ex["weights"].shape == (4,) and ex["rgb"].shape == (6, 8, 3)
    late = AttentionRecorder(env := RgbEnv(touch_step=65), n_camera=4, at_time=3.5)
    run_trial(env, WeightPolicy([0.5, 0, 0.05]), builder, 0, 1, META, RolloutConfig(horizon_s=5.0), on_step=late)
    assert late.example is None  # the touch at 3.25 s comes before the 3.5 s replanning frame


def test_a_60_s_evaluation_keeps_frames_after_30_s_in_the_summary():
    """The summary trims at the trial's own horizon (logged by the rollout), not at the paper's 30 s."""
    cfg = RolloutConfig(horizon_s=60.0, stop_on_success=False)
    df = run_trial(FakeEnv(), FakePolicy([0.5, 0, 0.05]), obs_builder, 0, seed=1, meta=META, config=cfg)
    assert df["time"].max() == pytest.approx(60.0) and (df["horizon_s"] == 60.0).all()
    s = ev.summarise_trials(df).iloc[0]
    assert s["duration"] == pytest.approx(60.0) and s["n_steps"] == 1201
    # a log without the column (older logs, other recorders) is trimmed at EvalConfig.horizon
    s = ev.summarise_trials(df.drop(columns="horizon_s"), ev.EvalConfig(horizon=45.0)).iloc[0]
    assert s["duration"] == pytest.approx(45.0) and s["n_steps"] == 901


def test_rollout_executes_the_policy_s_own_action_steps():
    class Every4(FakePolicy):
        n_action_steps = 4

    pol = Every4([0.5, 0, 0.05])
    df = run_trial(FakeEnv(), pol, obs_builder, 0, seed=1, meta=META, config=RolloutConfig(horizon_s=2.0))
    assert list(df.index[df["replan"]]) == list(range(0, 40, 4)) and pol.calls == 10
    pol = Every4([0.5, 0, 0.05])  # an explicit number wins
    df = run_trial(FakeEnv(), pol, obs_builder, 0, seed=1, meta=META,
                   config=RolloutConfig(horizon_s=2.0, n_action_steps=5))
    assert list(df.index[df["replan"]]) == list(range(0, 40, 5))
    with pytest.raises(ValueError, match="field 'n_action_steps': expected a number"):
        run_trial(FakeEnv(), lambda obs: {"action": np.zeros((1, 20, D), np.float32)}, obs_builder, 0, 1, META,
                  RolloutConfig(horizon_s=1.0))
