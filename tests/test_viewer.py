"""The episode viewer: a .rrd written for one episode, read back with rerun's own reader."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tacit_pipeline.labels.clouds import CloudConfig
from tacit_pipeline.labels.observation import (
    ObservationConfig,
    episode_calibration,
    episode_labels,
    observation_record,
    with_calibration_workspace,
)
from tacit_pipeline.viz import rerun_episode as rv
from tests.label_factories import EXTRINSIC, K, make_episode, schedule

pytest.importorskip("rerun", reason="the viewer extra (rerun-sdk) is part of the test extra")


def episode_with_forces():
    """A 60-frame episode with one contact event on stream 1 (frames 30-50) and distinct taxel forces."""
    ep = make_episode(schedule(60, 3, [(30, 50, 1, 40)]))
    pressed = ep.tactile_depth < 0.0085
    ramp = np.linspace(0.1, 2.0, 300, dtype=np.float32).reshape(20, 15)
    ep.tactile_force = np.where(pressed, ramp[None, None], 0.0).astype(np.float32)
    return ep


def rows(chunks, column):
    """(frame, value) of every row of an entity's chunks that has ``column`` (frame None: static)."""
    out = []
    for ch in chunks:
        rb = ch.to_record_batch()
        if column not in rb.schema.names:
            continue
        frames = rb.column("frame").to_pylist() if "frame" in rb.schema.names else [None] * rb.num_rows
        out += [(f, v) for f, v in zip(frames, rb.column(column).to_pylist()) if v is not None]
    return sorted(out, key=lambda fv: -1 if fv[0] is None else fv[0])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    ep = episode_with_forces()
    lb = episode_labels(ep)
    frames = np.arange(0, 60, 2)
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(len(frames), 1, lb.camera_points.shape[1]))
    w = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    att = rv.AttentionWeights(frames=frames, weights=w, source="test weights")
    path = tmp_path_factory.mktemp("view") / "ep.rrd"
    result = rv.write_episode_recording(ep, lb, path, attention=att, config=rv.ViewConfig(stride=2),
                                        events=ObservationConfig().events)
    return ep, lb, att, result, rv.recording_entities(path)


def test_recording_holds_every_entity_and_reports_it(recorded):
    _, lb, _, result, ents = recorded
    expected = {
        "world", rv.CAMERA, rv.IMAGE, rv.CLOUD, rv.INFO, rv.events_path(0),
        *(rv.hand_path(0, leaf) for leaf in ("tactile", "palm", "contact/centroid", "contact/onsets", "target",
                                             "target/centre", "attention", "attention/centroid")),
        *(rv.hand_path(0, f"fingertips/{n}") for n in ("thumb", "index", "middle", "ring")),
        *(rv.plot_path(0, leaf) for leaf in ("area_raw", "area", "kappa", "supervised", "theta_on", "theta_off")),
    }
    assert set(ents) == expected
    assert set(result.entities) == expected
    assert result.frames == tuple(range(0, 60, 2)) and result.attention_frames == result.frames
    assert result.n_bytes == result.path.stat().st_size > 0
    assert result.open_command() == f"rerun {result.path}"
    assert not any(p.name.startswith(".") for p in result.path.parent.iterdir())  # written aside, renamed
    cli = Path(sys.executable).with_name("rerun")  # the viewer's own command, shipped in rerun-sdk's wheel
    if cli.exists():
        done = subprocess.run([str(cli), "rrd", "verify", str(result.path)], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr


def test_cloud_at_each_frame_is_the_label_chains_cloud(recorded):
    _, lb, _, _, ents = recorded
    logged = rows(ents[rv.CLOUD], "Points3D:positions")
    assert [f for f, _ in logged] == list(range(0, 60, 2))
    for f, pts in logged:
        pts = np.asarray(pts, dtype=np.float32)
        assert pts.shape == lb.camera_points[f].shape == (lb.camera_points.shape[1], 3)
        np.testing.assert_array_equal(pts, lb.camera_points[f])


def test_taxels_are_world_points_coloured_by_force(recorded):
    _, lb, _, _, ents = recorded
    n_camera = lb.camera_points.shape[1]
    tactile = ents[rv.hand_path(0, "tactile")]
    positions, forces, colours = (dict(rows(tactile, c)) for c in ("Points3D:positions", "force", "Points3D:colors"))
    f = 40  # inside the event: 40 taxels pressed on stream 1
    np.testing.assert_array_equal(np.asarray(positions[f], np.float32), lb.point_cloud[f, n_camera:, :3])
    force = np.asarray(forces[f])
    np.testing.assert_allclose(force, lb.point_cloud[f, n_camera:, 3])
    assert np.count_nonzero(force) == 40
    rgba = np.asarray(colours[f], dtype=np.uint64)  # packed 0xRRGGBBAA
    red = (rgba >> 24) & 0xFF
    order = np.argsort(force, kind="stable")
    assert np.all(np.diff(red[order].astype(int)) >= 0)  # red rises with force
    assert red[np.argmax(force)] > red[np.argmin(force)]


def test_events_and_series_on_the_timeline(recorded):
    _, lb, _, _, ents = recorded
    (event,) = lb.events[0]
    logs = rows(ents[rv.events_path(0)], "TextLog:text")
    assert [f for f, _ in logs] == [event.start, event.stop]
    assert "onset" in logs[0][1][0] and "release" in logs[1][1][0]
    area = rows(ents[rv.plot_path(0, "area")], "Scalars:scalars")
    assert [f for f, _ in area] == list(range(60))  # every frame, not only the 3-D stride
    np.testing.assert_allclose([v[0] for _, v in area], lb.area[0])
    sup = rows(ents[rv.plot_path(0, "supervised")], "Scalars:scalars")
    np.testing.assert_array_equal([v[0] for _, v in sup], lb.tacit_mask[0].astype(float))


def test_targets_on_supervised_frames_and_cleared_elsewhere(recorded):
    _, lb, _, _, ents = recorded
    target = ents[rv.hand_path(0, "target")]
    values = dict(rows(target, "target"))
    cleared = {f for f, _ in rows(target, "Clear:is_recursive")}
    supervised = {f for f in range(0, 60, 2) if lb.tacit_mask[0, f]}
    assert supervised and set(values) == supervised
    assert cleared == set(range(0, 60, 2)) - supervised
    f = min(supervised)
    h = lb.tacit_target[0, f]
    np.testing.assert_allclose(values[f], h[h >= rv.ViewConfig().target_floor])
    centre = dict(rows(ents[rv.hand_path(0, "target/centre")], "Points3D:positions"))
    np.testing.assert_allclose(centre[f][0], lb.onset_centroids[0][lb.index[0, f]], atol=1e-6)


def test_attention_weights_and_camera_calibration(recorded):
    _, lb, att, _, ents = recorded
    weights = dict(rows(ents[rv.hand_path(0, "attention")], "weight"))
    assert sorted(weights) == att.frames.tolist()
    np.testing.assert_allclose(weights[10], att.weights[5, 0])
    (_, translation), = rows(ents[rv.CAMERA], "Transform3D:translation")
    np.testing.assert_allclose(translation, [EXTRINSIC[:3, 3]])
    (_, rotation), = rows(ents[rv.CAMERA], "Transform3D:mat3x3")
    np.testing.assert_allclose(np.asarray(rotation).reshape(3, 3).T, EXTRINSIC[:3, :3])  # stored column-major
    (_, k), = rows(ents[rv.IMAGE], "Pinhole:image_from_camera")
    np.testing.assert_allclose(np.asarray(k).reshape(3, 3).T, K)
    (_, res), = rows(ents[rv.IMAGE], "Pinhole:resolution")
    assert np.asarray(res).ravel().tolist() == [64.0, 48.0]


def test_bad_inputs_are_refused_in_one_line(tmp_path):
    ep = episode_with_forces()
    lb = episode_labels(ep)
    with pytest.raises(ValueError, match="stride"):
        rv.write_episode_recording(ep, lb, tmp_path / "a.rrd", config=rv.ViewConfig(stride=0))
    bad = rv.AttentionWeights(frames=np.arange(3), weights=np.zeros((3, 1, 5)), source="x")
    with pytest.raises(ValueError, match="attention weights"):
        rv.write_episode_recording(ep, lb, tmp_path / "a.rrd", attention=bad)
    with pytest.raises(ValueError, match="labels"):
        rv.write_episode_recording(ep, dataclasses.replace(lb, episode_id="other"), tmp_path / "a.rrd")
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_without_rerun_the_library_imports_and_the_viewer_names_the_extra(monkeypatch, tmp_path):
    code = ("import sys; sys.modules['rerun'] = None; import tacit_pipeline.viz.rerun_episode as rv; "
            "print('imported')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "imported"
    monkeypatch.setitem(sys.modules, "rerun", None)
    ep = episode_with_forces()
    with pytest.raises(rv.ViewerUnavailable, match=r"tacit-pipeline\[viewer\]"):
        rv.write_episode_recording(ep, episode_labels(ep), tmp_path / "a.rrd")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A data root as the assets leave it after ``ball/labels`` and ``ball/policy`` tacit|1: the raw
    episode and its manifest, the label store and a tiny TACIT trained 2 steps on 24-point clouds."""
    from assets.resources import TacitSettings, write_json_atomic
    from assets.training import checkpoint_dir
    from policies.train import train
    from tacit_pipeline.episodes.format import write_episode
    from tacit_pipeline.labels.training_set import write_labels_store, write_training_set

    from .policy_factories import tiny_train_config

    root = tmp_path_factory.mktemp("data")
    settings = TacitSettings(root=str(root))
    ep = episode_with_forces()
    cfg = with_calibration_workspace(ObservationConfig(cloud=CloudConfig(n_camera=24, n_dp3=30)),
                                     episode_calibration(ep))
    record = observation_record(cfg, episode_calibration(ep))
    lb = episode_labels(ep, cfg)
    store = write_episode(settings.sim_raw_dir("ball"), ep)
    write_json_atomic(settings.manifest_path("ball"), {"episodes": [str(store)]})
    write_labels_store(settings.layout().labels("ball"), [lb], observation=record)
    ts = write_training_set(root / "train.zarr", [lb], [ep], observation=record)
    tcfg = tiny_train_config(steps=2, checkpoint_every=2, n_camera=24, n_tactile_per_arm=900, a1_single=30)
    result = train("tacit", ts, checkpoint_dir(settings, "ball", "tacit", 1), config=tcfg, seed=1, device="cpu")
    return settings, store, lb, result.checkpoint_path


def policy_weights(checkpoint: str, lb, frame: int) -> np.ndarray:
    from policies.train import load_policy

    obs = {"point_cloud": lb.point_cloud[[frame]], "agent_pos": lb.agent_pos[[frame]]}
    return load_policy(checkpoint).attention_weights(obs).numpy()[0, 0]


@pytest.mark.slow
def test_cli_with_a_trained_tacit_checkpoint_logs_its_attention(trained, tmp_path, capsys):
    """tacit-view with a checkpoint: labels rebuilt with the checkpoint's observation config, and the
    logged weights are the policy's own over each logged frame's camera cloud."""
    from policies.view import main

    _, store, lb, checkpoint = trained
    out = tmp_path / "view.rrd"
    assert main([str(store), str(out), "--checkpoint", checkpoint, "--stride", "10", "--no-rgb"]) == 0
    assert f"rerun {out}" in capsys.readouterr().out
    ents = rv.recording_entities(out)
    weights = dict(rows(ents[rv.hand_path(0, "attention")], "weight"))
    assert sorted(weights) == [0, 10, 20, 30, 40, 50]
    np.testing.assert_allclose(weights[30], policy_weights(checkpoint, lb, 30), rtol=1e-5, atol=1e-7)
    assert len(dict(rows(ents[rv.CLOUD], "Points3D:positions"))[30]) == 24
    assert rv.IMAGE in ents and not rows(ents[rv.IMAGE], "EncodedImage:blob")  # --no-rgb
    assert main([str(store), str(tmp_path / "x.rrd"), "--checkpoint", str(tmp_path / "missing.pt")]) == 2
    assert "checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_episode_view_asset_writes_the_first_labelled_episode_with_tacits_attention(trained):
    import dagster as dg

    from assets.viewer import episode_view_asset

    settings, _, lb, checkpoint = trained
    result = dg.materialize([episode_view_asset("ball")], resources={"settings": settings},
                            instance=dg.DagsterInstance.ephemeral(),
                            run_config={"ops": {"ball__episode_view": {"config": {"stride": 5}}}})
    assert result.success
    md = result.asset_materializations_for_node("ball__episode_view")[0].metadata
    path = Path(md["path"].value)
    assert path == settings.layout().episode_view("ball", lb.episode_id) and path.exists()
    assert md["open_with"].value == f"`rerun {path.resolve()}`"
    assert checkpoint in md["attention"].value and "step 2" in md["attention"].value
    ents = rv.recording_entities(path)
    assert f"- `{rv.hand_path(0, 'attention')}`" in md["entities"].value
    weights = dict(rows(ents[rv.hand_path(0, "attention")], "weight"))
    assert sorted(weights) == list(range(0, 60, 5))
    np.testing.assert_allclose(weights[45], policy_weights(checkpoint, lb, 45), rtol=1e-5, atol=1e-7)
    assert len(rows(ents[rv.IMAGE], "EncodedImage:blob")) == 12  # RGB frames by default
    none = dg.materialize([episode_view_asset("ball")], resources={"settings": settings},
                          instance=dg.DagsterInstance.ephemeral(),
                          run_config={"ops": {"ball__episode_view": {"config": {
                              "stride": 20, "rgb": False, "attention_policy": "tacit_contact"}}}})
    md = none.asset_materializations_for_node("ball__episode_view")[0].metadata
    assert md["attention"].value.startswith("none: no checkpoint at") and "tacit_contact|1" in md["attention"].value
    assert rv.hand_path(0, "attention") not in rv.recording_entities(path)
