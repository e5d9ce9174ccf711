"""Training loop: loss goes down, determinism, atomic checkpoints, resume after a kill."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from policies import load_policy, plot_loss_curve, train
from policies.checkpoint import CHECKPOINT_NAME, RESUME_COMPATIBLE_FIELDS, CheckpointMismatch
from policies.policy import VisuotactileDiffusionPolicy
from policies.schedule import ema_decay

from .policy_factories import identity_stats, make_batch, tiny_policy_config, tiny_train_config, write_training_set


class Killed(RuntimeError):
    pass


def kill_at(step: int):
    def log(record: dict) -> None:
        if record["step"] == step:
            raise Killed(f"simulated kill at step {step}")
    return log


def states_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture
def training_set(tmp_path):
    return write_training_set(tmp_path / "train.zarr", tiny_policy_config("tacit"), episode_lengths=(30, 25))


def test_a_few_steps_lower_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    p = VisuotactileDiffusionPolicy(tiny_policy_config("tacit"))
    p.set_normalizer(identity_stats(p.config))
    batch = make_batch(p.config, 8)
    opt = torch.optim.Adam(p.parameters(), lr=1e-3)
    fixed = lambda: torch.Generator().manual_seed(42)  # noqa: E731 - same noise and timesteps every time
    before = p.compute_loss(batch, generator=fixed())
    for _ in range(5):
        loss = p.compute_loss(batch, generator=fixed())["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = p.compute_loss(batch, generator=fixed())
    assert after["loss"].item() < before["loss"].item()
    assert after["diffusion"].item() < before["diffusion"].item()
    assert after["attention"].item() < before["attention"].item()


@pytest.mark.slow
def test_resume_after_kill_matches_an_uninterrupted_run(tmp_path, training_set):
    cfg = tiny_train_config(steps=6, checkpoint_every=2, observe_every=1)
    full = train("tacit", training_set, tmp_path / "full", config=cfg, seed=1)
    with pytest.raises(Killed):
        train("tacit", training_set, tmp_path / "killed", config=cfg, seed=1, log=kill_at(3))
    partial = torch.load(tmp_path / "killed" / CHECKPOINT_NAME, weights_only=False)
    assert partial["step"] == 2  # at most checkpoint_every steps lost
    resumed = train("tacit", training_set, tmp_path / "killed", config=cfg, seed=1)
    assert resumed.resumed_from_step == 2 and resumed.steps == 6
    a = torch.load(full.checkpoint_path, weights_only=False)
    b = torch.load(resumed.checkpoint_path, weights_only=False)
    assert states_equal(a["model"], b["model"])
    assert states_equal(a["ema"], b["ema"])
    assert a["loss_history"] == b["loss_history"]
    assert [r["step"] for r in a["loss_history"]] == [1, 2, 3, 4, 5, 6]
    assert not any(p.name.startswith(".") for p in (tmp_path / "killed").iterdir())  # no temporaries left


@pytest.mark.slow
def test_same_seed_same_weights_other_seed_differs(tmp_path, training_set):
    cfg = tiny_train_config(steps=3, checkpoint_every=10, observe_every=10)
    r1 = train("a2_vt_fusion", training_set, tmp_path / "a", config=cfg, seed=1)
    r2 = train("a2_vt_fusion", training_set, tmp_path / "b", config=cfg, seed=1)
    r3 = train("a2_vt_fusion", training_set, tmp_path / "c", config=cfg, seed=2)
    m = [torch.load(r.checkpoint_path, weights_only=False)["model"] for r in (r1, r2, r3)]
    assert states_equal(m[0], m[1])
    assert not states_equal(m[0], m[2])
    assert [h["step"] for h in r1.loss_history] == [3]  # the final partial window is recorded


@pytest.mark.slow
def test_checkpoint_contents_and_load_policy(tmp_path, training_set):
    cfg = tiny_train_config(steps=4, checkpoint_every=2, observe_every=2)
    seen = []
    r = train("tacit_contact", training_set, tmp_path / "run", config=cfg, seed=1, log=seen.append)
    assert r.steps == 4 and r.samples_per_second > 0 and r.wall_time_s > 0
    assert r.parameter_counts["attention_phi"] == 4673
    assert [s["step"] for s in seen] == [2, 4] and all("attention" in s for s in seen)
    ck = torch.load(r.checkpoint_path, weights_only=False)
    for key in ("model", "ema", "optimizer", "normalizer", "rng", "step", "loss_history", "policy_config"):
        assert key in ck
    import zarr

    pc = np.asarray(zarr.open_group(str(training_set), mode="r")["data/point_cloud"][...])
    assert np.allclose(ck["normalizer"]["point_xyz"]["min"], pc[..., :3].reshape(-1, 3).min(0))
    assert np.allclose(ck["normalizer"]["force"]["max"], pc[..., 3].max())
    policy = load_policy(r.checkpoint_path)
    assert not policy.training and policy.name == "tacit_contact"
    assert states_equal(policy.state_dict(), ck["ema"])
    out = policy.predict_action(make_batch(policy.config, 2)["obs"], generator=torch.Generator().manual_seed(0))
    assert out["action"].shape == (2, 20, 23) and out["attention_peak"].shape == (2, 1, 3)
    # a finished run called again only reports
    again = train("tacit_contact", training_set, tmp_path / "run", config=cfg, seed=1)
    assert again.resumed_from_step == 4 and again.steps == 4 and again.loss_history == r.loss_history


@pytest.mark.slow
def test_changed_data_is_refused_naming_it_unless_restart(tmp_path, training_set):
    cfg = tiny_train_config(steps=2, checkpoint_every=1, observe_every=1)
    train("a1_dp3", training_set, tmp_path / "run", config=cfg, seed=1)
    other = write_training_set(tmp_path / "other.zarr", tiny_policy_config("tacit"), episode_lengths=(30, 25), seed=5)
    with pytest.raises(CheckpointMismatch, match=r"setting 'training set \(fingerprint\)'.*set restart"):
        train("a1_dp3", other, tmp_path / "run", config=cfg, seed=1)
    r = train("a1_dp3", other, tmp_path / "run", config=cfg, seed=1, restart=True)
    assert r.resumed_from_step == 0 and r.steps == 2


@pytest.mark.slow
def test_extending_a_finished_run_by_half_matches_an_uninterrupted_longer_run(tmp_path, training_set):
    short = tiny_train_config(steps=12, checkpoint_every=5, observe_every=4)
    longer = dataclasses.replace(short, max_steps=18)
    full = train("tacit", training_set, tmp_path / "full", config=longer, seed=1)
    first = train("tacit", training_set, tmp_path / "ext", config=short, seed=1)
    assert first.steps == 12
    extended = train("tacit", training_set, tmp_path / "ext", config=longer, seed=1)
    assert extended.resumed_from_step == 12 and extended.steps == 18
    a = torch.load(full.checkpoint_path, weights_only=False)
    b = torch.load(extended.checkpoint_path, weights_only=False)
    assert a["step"] == b["step"] == 18
    assert states_equal(a["model"], b["model"])
    assert states_equal(a["ema"], b["ema"])
    # a shorter budget than the checkpoint's step is refused, not silently restarted
    with pytest.raises(CheckpointMismatch, match=r"setting 'max_steps': checkpoint is at step 18, run asks 12"):
        train("tacit", training_set, tmp_path / "ext", config=short, seed=1)


@pytest.mark.slow
def test_changed_lr_is_refused_in_one_line_and_the_checkpoint_kept(tmp_path, training_set):
    cfg = tiny_train_config(steps=2, checkpoint_every=1, observe_every=1)
    r = train("a2_vt_fusion", training_set, tmp_path / "run", config=cfg, seed=1)
    before = (tmp_path / "run" / CHECKPOINT_NAME).read_bytes()
    changed = dataclasses.replace(cfg, lr=cfg.lr / 3)
    with pytest.raises(CheckpointMismatch) as err:
        train("a2_vt_fusion", training_set, tmp_path / "run", config=changed, seed=1)
    msg = str(err.value)
    assert msg == (f"checkpoint {r.checkpoint_path}: setting 'lr': checkpoint has {cfg.lr!r}, run asks {changed.lr!r}; "
                   "set restart (settings.train_restart, TACIT_TRAIN_RESTART=1) to train from step 0")
    assert (tmp_path / "run" / CHECKPOINT_NAME).read_bytes() == before
    # changing only what RESUME_COMPATIBLE_FIELDS lists resumes
    again = train("a2_vt_fusion", training_set, tmp_path / "run", config=dataclasses.replace(cfg, checkpoint_every=5,
                                                                                            observe_every=2), seed=1)
    assert again.resumed_from_step == 2 and set(RESUME_COMPATIBLE_FIELDS) >= {"checkpoint_every", "observe_every"}


def test_checkpoint_write_errors_name_the_path(tmp_path, training_set, monkeypatch):
    cfg = tiny_train_config(steps=2, checkpoint_every=1, observe_every=1)

    def disk_full(obj, f, *a, **k):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . "
                           "PytorchStreamWriter failed writing file data/0: "
                           "file write failed")

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(OSError) as err:
        train("a1_dp3", training_set, tmp_path / "run", config=cfg, seed=1)
    msg = str(err.value)
    assert str(tmp_path / "run" / CHECKPOINT_NAME) in msg and "\n" not in msg and "file write failed" in msg

    def read_only(obj, f, *a, **k):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(torch, "save", read_only)
    with pytest.raises(OSError,
                       match=r"checkpoint .*checkpoint.pt: could not write it \(OSError: Read-only file system\)"):
        train("a1_dp3", training_set, tmp_path / "run2", config=cfg, seed=1)
    assert not any(p.name.startswith(".") for p in (tmp_path / "run2").iterdir())  # no temporary left behind


def test_ema_warmup_and_loss_plot():
    assert ema_decay(0, 0.75, 1.0, 0.0, 0.9999) == 0.0
    assert ema_decay(15, 0.75, 1.0, 0.0, 0.9999) == pytest.approx(1 - 16 ** -0.75)
    assert ema_decay(10**9, 0.75, 1.0, 0.0, 0.9999) == 0.9999
    png = plot_loss_curve([{"step": 1, "loss": 1.0, "diffusion": 0.9, "attention": 2.0},
                           {"step": 2, "loss": 0.5, "diffusion": 0.4, "attention": 1.0}])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="history"):
        plot_loss_curve([])


def tensorboard_scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value)]} of a run's TensorBoard event files, as TensorBoard itself reads them."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


@pytest.mark.slow
def test_tensorboard_curves_survive_a_kill_and_leave_the_weights_alone(tmp_path, training_set):
    """Every record is a TensorBoard scalar at its step; a resumed run purges what the killed one logged
    after its last checkpoint (one curve, each step once); the writer changes no weight."""
    base = tiny_train_config(steps=6, checkpoint_every=2, observe_every=1)
    cfg = dataclasses.replace(base, val_episodes=1, val_every=3, val_windows=4,  # eager DDIM: no trace per record
                              policy=dataclasses.replace(base.policy, trace_inference=False))
    with pytest.raises(Killed):
        train("tacit", training_set, tmp_path / "run", config=cfg, seed=1, log=kill_at(3))
    logged = tensorboard_scalars(tmp_path / "run")
    assert [s for s, _ in logged["loss/total"]] == [1, 2, 3]  # step 3 was logged, its checkpoint never written
    resumed = train("tacit", training_set, tmp_path / "run", config=cfg, seed=1)
    assert resumed.resumed_from_step == 2 and resumed.tensorboard_dir == str(tmp_path / "run" / "tensorboard")
    quiet = train("tacit", training_set, tmp_path / "quiet", config=dataclasses.replace(cfg, tensorboard=False), seed=1)
    assert quiet.tensorboard_dir is None and not (tmp_path / "quiet" / "tensorboard").exists()
    a, b = (torch.load(r.checkpoint_path, weights_only=False) for r in (resumed, quiet))
    assert states_equal(a["model"], b["model"]) and states_equal(a["ema"], b["ema"])
    assert a["loss_history"] == b["loss_history"]

    history = a["loss_history"]
    curves = tensorboard_scalars(tmp_path / "run")
    assert set(curves) == {"loss/total", "loss/diffusion", "loss/attention", "lr", "perf/samples_per_second",
                           "validation/diffusion", "validation/first_action_err", "validation/chunk_err",
                           "train_split/first_action_err", "train_split/chunk_err"}
    for tag, key in (("loss/total", "loss"), ("loss/attention", "attention"), ("lr", "lr")):
        assert [s for s, _ in curves[tag]] == [1, 2, 3, 4, 5, 6], tag  # each step once, the killed step 3 purged
        assert [v for _, v in curves[tag]] == pytest.approx([r[key] for r in history], rel=1e-6)
    assert [s for s, _ in curves["validation/first_action_err"]] == [3, 6]
    assert [v for _, v in curves["validation/diffusion"]] == pytest.approx(
        [r["val_diffusion"] for r in history if "val_diffusion" in r], rel=1e-6)
