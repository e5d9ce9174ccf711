"""Sensors on demand and trials in lockstep: the trial logs they give equal those of one trial at a time with
every frame rendered (bit for bit, or within the float reduction order of a batched policy call)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from policies.policy import VisuotactileDiffusionPolicy, initial_noise
from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.attention_recorder import AttentionRecorder
from tacit_pipeline.evaluation.lockstep import lockstep_width, run_lockstep
from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trial, run_trials
from tacit_pipeline.labels.clouds import CloudConfig
from tacit_pipeline.labels.observation import ObservationConfig, observation_from_frame
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.replay import small_camera
from tests.policy_factories import tiny_policy_config

D = 23
REST, PRESSED = 0.0090, 0.0080
# A batched policy call sums its GEMMs in another order than a batch-1 call: actions differ by ~1e-7 relative,
# which 2 s of simulation carried to ~1e-8 m in poses on this machine. 1e-6 (m, s, rad) bounds that with margin
# and stays four orders below anything the metrics resolve (reach radius 2 cm, success thresholds in mm).
LOCKSTEP_ATOL = 1e-6


# ---------------------------------------------------------------- fakes with known behaviour
class FakeEnv:
    """The palm goes to action[:3]; tactile activates at ``touch_step``; success from ``success_step`` on
    (per placement: ``success_steps[placement]``); one frame records how often it was rendered."""

    fps = 20

    def __init__(self, success_steps=None, touch_step=None):
        self.success_steps, self.touch_step = dict(success_steps or {}), touch_step

    def calibration(self):
        return {"intrinsics": np.eye(3), "extrinsic": np.eye(4)}

    def reset(self, placement, seed):
        self.placement = placement
        self.obj = np.array([0.5 + 0.05 * placement, -0.1, 0.05]) + np.random.default_rng(seed).normal(0, 0.005, 3)
        self.palm, self.k = np.array([0.3, 0.0, 0.3]), 0
        return self._frame()

    def step(self, action):
        self.palm, self.k = action[:3].copy(), self.k + 1
        return self._frame()

    def success(self):
        s = self.success_steps.get(self.placement)
        return s is not None and self.k >= s

    def object_position(self):
        return self.obj.copy()

    def _frame(self):
        depth = np.full((3, 20, 15), REST, np.float32)
        if self.touch_step is not None and self.k == self.touch_step:
            depth[1, 4, 4] = PRESSED
        tips = np.tile(np.eye(4), (4, 1, 1))
        tips[:, :3, 3] = self.palm
        palm = np.eye(4)[None].copy()
        palm[0, :3, 3] = self.palm
        return {"time": self.k / self.fps, "tactile/depth": depth, "tactile/valid": np.ones(3, bool),
                "robot/fingertip_poses": tips, "robot/palm_pose": palm, "camera/rgb": np.zeros((6, 8, 3), np.uint8),
                "palm_seen": self.palm.copy()}


def fake_obs(frame, calib):
    return {"point_cloud": np.full((4, 6), frame["time"], np.float32),
            "agent_pos": np.r_[frame["palm_seen"], np.zeros(D - 3)]}


class BatchPolicy:
    """Samples per trial from its own generator (a list of them for a batch): action = the palm target plus
    that noise; records every call's batch size."""

    n_action_steps = 10
    per_sample_generators = True

    def __init__(self, target=(0.5, 0.0, 0.05)):
        self.target, self.batches = np.asarray(target, np.float32), []

    def __call__(self, obs, generator=None):
        b = obs["agent_pos"].shape[0]
        self.batches.append(b)
        gens = generator if isinstance(generator, list) else [generator]
        assert len(gens) == b
        noise = torch.cat([torch.randn(1, 1, 1, generator=g) for g in gens])
        a = torch.zeros(b, 20, D)
        a[:, :, :3] = torch.from_numpy(self.target)
        a[:, :, 3:4] = noise
        return {"action": a, "attention_weights": torch.full((b, 1, 4), 0.25),
                "attention_centroid": torch.from_numpy(self.target).reshape(1, 1, 3).repeat(b, 1, 1)}


def test_lockstep_batches_the_replanning_trials_and_finished_trials_leave():
    # placement 1 succeeds at step 25, placement 2 at step 41: they leave; the others run the 3 s horizon
    cfg = RolloutConfig(horizon_s=3.0, placements=(0, 1, 2), trials_per_placement=2, session_seeds=(0,))
    steps = {1: 25, 2: 41}
    alone, together = BatchPolicy(), BatchPolicy()
    envs = []

    def factory():
        envs.append(FakeEnv(steps))
        return envs[-1]

    a = run_trials(lambda: FakeEnv(steps), alone, fake_obs, {"task": "ball"}, dataclasses.replace(cfg, lockstep=1))
    b = run_trials(factory, together, fake_obs, {"task": "ball"}, dataclasses.replace(cfg, lockstep=4))
    assert len(envs) == 4
    pd.testing.assert_frame_equal(a, b)  # each trial's noise from its own generator: identical logs
    assert set(alone.batches) == {1}
    # 4 trials start together (placements 0, 0, 1, 1); the two of placement 1 finish at step 25 and the
    # next two (placement 2) start at step 30, the next replanning step; they finish at 30 + 41
    # (trials 0 and 1 replan at steps 0..50, 2 and 3 at 0..20, 4 and 5 at 0..40 of their own clock)
    assert together.batches == [4, 4, 4, 4, 4, 4, 2, 2]
    assert sum(together.batches) == len(alone.batches) == 2 * (6 + 3 + 5)  # the same policy calls, batched
    trials = b.groupby("trial").agg(steps=("step", "max"), success=("success", "first"), placement=("placement",
                                                                                                     "first"))
    assert trials["placement"].tolist() == [0, 0, 1, 1, 2, 2] and b["trial"].is_monotonic_increasing
    assert trials["steps"].tolist() == [60, 60, 25, 25, 41, 41]
    assert trials["success"].tolist() == [False, False, True, True, True, True]


def test_policies_that_cannot_batch_run_one_trial_at_a_time():
    class Plain(BatchPolicy):
        per_sample_generators = False

    class Stateful(BatchPolicy):
        def reset(self):
            pass

    cfg = RolloutConfig(horizon_s=0.5, placements=(0, 1), trials_per_placement=2, session_seeds=(0, 1), lockstep=4,
                        n_action_steps=10)
    for pol in (Plain(), Stateful(), lambda obs: {"action": np.zeros((1, 20, D), np.float32)}):
        assert lockstep_width(pol, cfg) == 1
        built = []
        run_trials(lambda built=built: built.append(FakeEnv()) or built[-1], pol, fake_obs, {}, cfg)
        assert len(built) == 2  # one env per session
        with pytest.raises(ValueError, match="field 'lockstep'"):
            run_lockstep([FakeEnv(), FakeEnv()], [(0, 1, {})], pol, fake_obs, cfg)
    assert lockstep_width(BatchPolicy(), cfg) == 4
    with pytest.raises(ValueError, match="one env per trial"):
        env = FakeEnv()
        run_lockstep([env, env], [(0, 1, {})], BatchPolicy(), fake_obs, cfg)
    with pytest.raises(ValueError, match="expected >= 1 trials"):
        lockstep_width(BatchPolicy(), dataclasses.replace(cfg, lockstep=0))


@pytest.mark.parametrize("touch_step", [None, 30])
def test_attention_recorder_gives_the_run_order_example_in_lockstep(touch_step):
    # trials 0 and 1 (placement 0) touch at step 30 when touch_step is set: before 2.0 s, so no example at all
    cfg = RolloutConfig(horizon_s=3.0, placements=(0, 1), trials_per_placement=2, session_seeds=(0,))
    examples = []
    for k in (1, 4):
        rec = AttentionRecorder(None, n_camera=4, at_time=2.0, config=cfg)
        run_trials(lambda: FakeEnv(touch_step=touch_step), BatchPolicy(), fake_obs, {},
                   dataclasses.replace(cfg, lockstep=k), on_step=rec)
        examples.append(rec.example)
    if touch_step is not None:
        assert examples == [None, None]
        return
    for ex in examples:
        assert ex["step"] == 40 and ex["time"] == pytest.approx(2.0)
        np.testing.assert_allclose(ex["camera_points"][:, 0], 2.0)
    np.testing.assert_array_equal(examples[0]["object_position"], examples[1]["object_position"])


def test_per_sample_generators_draw_each_sample_as_at_batch_one():
    gens = [torch.Generator().manual_seed(s) for s in (3, 4, 5)]
    batch = initial_noise((3, 20, D), gens, torch.zeros(1))
    for i, s in enumerate((3, 4, 5)):
        alone = initial_noise((1, 20, D), torch.Generator().manual_seed(s), torch.zeros(1))
        assert torch.equal(batch[i:i + 1], alone)
    one = initial_noise((2, 20, D), torch.Generator().manual_seed(3), torch.zeros(1))
    assert torch.equal(one, torch.randn((2, 20, D), generator=torch.Generator().manual_seed(3)))
    with pytest.raises(ValueError, match="one per sample"):
        initial_noise((2, 20, D), gens, torch.zeros(1))


# ---------------------------------------------------------------- the simulator with a tiny real policy
def tiny_policy(task: str, env: SimEnv) -> tuple[VisuotactileDiffusionPolicy, ObservationConfig]:
    """An untrained tiny TACIT whose actions stay within 0.05 rad of the observed state (the normaliser's
    action range), and the observation config of its clouds."""
    arms = env.arms
    torch.manual_seed(0)
    cfg = tiny_policy_config("tacit", arms=arms, n_camera=24, n_tactile_per_arm=900, a1_single=30, a1_bimanual=40)
    policy = VisuotactileDiffusionPolicy(cfg).eval()
    home = env.reset(0, 0)["robot/state"]
    box = {"min": np.array([0.1, -0.6, 0.0], np.float32), "max": np.array([1.0, 0.6, 0.7], np.float32)}
    policy.set_normalizer({"agent_pos": {"min": home - 0.3, "max": home + 0.3},
                           "action": {"min": np.full(cfg.action_dim, -0.05, np.float32),
                                      "max": np.full(cfg.action_dim, 0.05, np.float32)},
                           "point_xyz": box, "force": {"min": np.zeros(1, np.float32), "max": np.ones(1, np.float32)},
                           "dp3_xyz": box})
    return policy, ObservationConfig(cloud=CloudConfig(n_camera=24, n_dp3=30 if arms == 1 else 40))


def sim_trials(task: str, horizon_s: float, placements, trials_per_placement: int = 1, renders: list | None = None,
               heldout: bool = False, **changes) -> pd.DataFrame:
    from policies.closed_loop import HeldoutEnv

    def make():
        env = SimEnv(task, small_camera())
        if heldout:  # the closed loop's held-out split: placement i resets at HELDOUT[task][i]
            return HeldoutEnv(env, task)
        if renders is not None:  # count the camera renders
            render = env.camera.render
            env.camera.render = lambda *a, **k: (renders.append(1), render(*a, **k))[1]
        return env

    env = SimEnv(task, small_camera())
    policy, oc = tiny_policy(task, env)
    rc = RolloutConfig(horizon_s=horizon_s, fps=env.fps, placements=tuple(placements),
                       trials_per_placement=trials_per_placement, session_seeds=(0,), **changes)
    return run_trials(make, policy.predict_action, lambda f, c: observation_from_frame(f, c, oc),
                      {"task": task, "policy": "tacit", "seed": 1}, rc)


def assert_logs_close(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    floats = [c for c in a if a[c].dtype.kind == "f"]
    pd.testing.assert_frame_equal(a.drop(columns=floats), b.drop(columns=floats))
    np.testing.assert_allclose(a[floats].to_numpy(), b[floats].to_numpy(), rtol=0, atol=LOCKSTEP_ATOL)


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_camera_on_demand_gives_the_every_frame_log_bit_for_bit_with_a_tenth_of_the_renders():
    every, demand = [], []
    a = sim_trials("ball", 2.0, (0, 3), renders=every, camera="every_frame", lockstep=1)
    b = sim_trials("ball", 2.0, (0, 3), renders=demand, lockstep=1)
    pd.testing.assert_frame_equal(a, b)  # poses, tactile flags, attention: bit-identical
    assert len(every) == len(a)  # every logged frame rendered
    assert len(demand) == int(b["replan"].sum()) == 2 * 4  # only the frames the policy read (steps 0, 10, 20, 30)


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_ball_trials_alone_and_in_lockstep_agree():
    alone = sim_trials("ball", 2.0, (0, 1, 2), trials_per_placement=2, lockstep=1)
    together = sim_trials("ball", 2.0, (0, 1, 2), trials_per_placement=2, lockstep=4)
    assert_logs_close(alone, together)
    sa, sb = ev.summarise_trials(alone), ev.summarise_trials(together)
    assert sa["success"].tolist() == sb["success"].tolist() and sa["reach"].tolist() == sb["reach"].tolist()
    assert alone.groupby("trial")["palm_x"].std().gt(1e-4).all()  # the arm moved: the comparison is not vacuous


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_heldout_trials_in_lockstep_through_the_closed_loop_wrapper():
    alone = sim_trials("ball", 1.0, (0, 1, 2), heldout=True, lockstep=1)
    together = sim_trials("ball", 1.0, (0, 1, 2), heldout=True, lockstep=3)
    assert_logs_close(alone, together)
    plain = sim_trials("ball", 1.0, (0,), lockstep=1)
    assert not np.isclose(plain["obj_x"].iloc[0], alone["obj_x"].iloc[0])  # held-out placement 0 is elsewhere


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
@pytest.mark.parametrize("task", ["handover", "fruit"])
def test_two_arm_and_two_object_tasks_in_lockstep(task):
    alone = sim_trials(task, 1.0, (0, 1), lockstep=1)
    together = sim_trials(task, 1.0, (0, 1), lockstep=2)
    assert_logs_close(alone, together)
    assert [c for c in together if c.startswith("stage_")]  # the stage columns of both loops agree
    assert ("palm_x_arm1" if task == "handover" else "obj1_x") in together  # arm 1's poses, the second object


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_demonstrations_keep_every_frame_as_before(monkeypatch):
    """A recorded demonstration (camera mode "recorded") equals one recorded by the frame of the loop before
    camera modes: every frame rendered first, its noise from the reset's one stream."""
    import tacit_pipeline.sim.expert as expert

    class BeforeEnv(SimEnv):
        def frame(self):
            depth, rgb = self.camera.render(self.data, self._rng)
            t_depth, t_force, t_valid = self.tactile.read(self.data)
            return {"time": float(self._steps / self.fps), "camera/depth": depth, "camera/rgb": rgb,
                    "tactile/depth": t_depth, "tactile/force": t_force, "tactile/valid": t_valid,
                    "robot/fingertip_poses": self.fingertip_poses(),
                    "robot/palm_pose": self.palm_pose()[None] if self.arms == 1 else self.palm_poses(),
                    "robot/state": self.joint_positions().astype(np.float32), "truth/objects": self.object_poses()}

    cfg = small_camera()
    now = expert.generate_demo("ball", 2, 5, cfg)
    monkeypatch.setattr(expert, "SimEnv", BeforeEnv)
    before = expert.generate_demo("ball", 2, 5, cfg)
    for field in ("time", "depth", "rgb", "tactile_depth", "tactile_force", "tactile_valid", "fingertip_poses",
                  "palm_pose", "state", "action", "objects"):
        np.testing.assert_array_equal(getattr(now, field), getattr(before, field), err_msg=field)
    assert now.depth.shape[0] == now.n_frames > 100 and np.any(now.depth != now.depth[0])


def test_camera_modes_render_what_they_promise():
    env = SimEnv("ball", small_camera())
    assert env.camera_mode == "recorded"
    env.set_camera_mode("every_frame")
    frames = [env.reset(1, 3)] + [env.step(env.joint_positions()) for _ in range(3)]
    every = [f["camera/depth"] for f in frames]
    env.set_camera_mode("on_demand")
    f = env.reset(1, 3)
    assert "camera/depth" not in f and "camera/rgb" not in f
    seen = [env.camera_images()["camera/depth"]]
    for _ in range(3):
        env.step(env.joint_positions())
    seen.append(env.camera_images()["camera/depth"])
    np.testing.assert_array_equal(seen[0], every[0])
    np.testing.assert_array_equal(seen[1], every[3])  # frame 3's image without frames 1 and 2 rendered
    assert not np.array_equal(every[1], every[2])  # the arm held still: the frames differ by their own noise
    with pytest.raises(ValueError, match="field camera_mode"):
        env.set_camera_mode("sometimes")


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_run_trial_restores_the_env_camera_mode():
    env = SimEnv("ball", small_camera())
    policy, oc = tiny_policy("ball", env)
    run_trial(env, policy.predict_action, lambda f, c: observation_from_frame(f, c, oc), 0, 1, {},
              RolloutConfig(horizon_s=0.2, fps=env.fps))
    assert env.camera_mode == "recorded" and "camera/depth" in env.reset(0, 1)


def test_settings_plumb_the_lockstep_width():
    from assets.evaluation import rollout_config
    from assets.resources import TacitSettings
    from tacit_pipeline.evaluation.rollout_config import DEFAULT_LOCKSTEP

    assert rollout_config(TacitSettings(), "ball").lockstep == TacitSettings().eval_lockstep
    assert RolloutConfig().lockstep == DEFAULT_LOCKSTEP
    assert rollout_config(TacitSettings(eval_lockstep=3), "fruit").lockstep == 3


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_one_traced_unet_serves_every_batch_size_and_per_sample_noise_matches_batch_one():
    """A trace made at batch 4 samples batch 2 as the eager module does, and each sample of a batch drawn with
    its own generator gets the actions it gets alone (within float reduction order)."""
    from tests.policy_factories import identity_stats, make_batch

    cfg = tiny_policy_config("tacit")
    eager = VisuotactileDiffusionPolicy(dataclasses.replace(cfg, trace_inference=False)).eval()
    eager.set_normalizer(identity_stats(cfg))
    traced = VisuotactileDiffusionPolicy(cfg).eval()
    traced.load_state_dict(eager.state_dict())
    obs = make_batch(cfg, b=4)["obs"]
    gens = lambda seeds: [torch.Generator().manual_seed(s) for s in seeds]  # noqa: E731
    traced.predict_action(obs, generator=gens(range(4)))
    two = {k: v[:2] for k, v in obs.items()}
    a = traced.predict_action(two, generator=gens((7, 8)))["action"]
    b = eager.predict_action(two, generator=gens((7, 8)))["action"]
    assert len(traced.__dict__["_traced"]) == 1  # no second trace for the smaller batch
    # the trace and the eager module at one batch size: the same arithmetic, but the trace's kernels may sum in
    # another order (1.2e-6 seen in 1 of 920 actions on an AVX-512 EPYC, none on an AVX2 one), hence 1e-5
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    # batch 2 against batch 1: the same noise, GEMMs summed in another order over 10 DDIM steps (differences
    # up to ~1e-6 seen, in actions of order 1 here), hence 1e-5
    for i, seed in enumerate((7, 8)):
        alone = eager.predict_action({k: v[i:i + 1] for k, v in obs.items()}, generator=gens((seed,))[0])["action"]
        torch.testing.assert_close(a[i:i + 1], alone, rtol=1e-4, atol=1e-5)


@pytest.mark.slow  # closed-loop trials or demonstrations in the simulator
def test_a_recorded_camera_run_sees_the_demonstration_s_first_image():
    """camera "recorded" (the loop before sensors on demand, and the demonstration-start diagnostic's default)
    renders as a demonstration does: reset to a demonstration's placement and seed, its first image is the
    demonstration's, noise included; on demand, frame 0's noise is its own."""
    from tacit_pipeline.evaluation.demo_start import DemoStartConfig
    from tacit_pipeline.sim.expert import generate_demo

    ep = generate_demo("ball", 1, 4, small_camera())
    env = SimEnv("ball", small_camera())
    policy, oc = tiny_policy("ball", env)
    assert DemoStartConfig().rollout.camera == "recorded"
    seen = {}
    for camera in ("recorded", "on_demand"):
        def build(frame, calib, camera=camera):
            seen.setdefault(camera, frame["camera/depth"])
            return observation_from_frame(frame, calib, oc)

        run_trial(env, policy.predict_action, build, 1, 4, {}, RolloutConfig(horizon_s=0.2, fps=env.fps,
                                                                              camera=camera))
    np.testing.assert_array_equal(seen["recorded"], ep.depth[0])
    assert not np.array_equal(seen["on_demand"], ep.depth[0])
    with pytest.raises(ValueError, match="field 'camera'"):
        run_trial(env, policy.predict_action, build, 1, 4, {}, RolloutConfig(horizon_s=0.2, camera="sometimes"))
