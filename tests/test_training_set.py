"""Training set layout and determinism, label store, bad inputs, benchmark harness."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr

from tacit_pipeline.episodes import format as fmt
from tacit_pipeline.labels.observation import ObservationConfig, episode_labels, observation_from_frame
from tacit_pipeline.labels.training_set import DATA_KEYS, read_labels_store, write_labels_store, write_training_set
from tests.label_factories import make_episode, schedule


@pytest.fixture(scope="module")
def two_episodes():
    eps = [
        make_episode(schedule(70, 3, [(40, 55, 0, 40)]), episode_id="ep-a"),
        make_episode(schedule(60, 3, [(10, 20, 1, 30), (45, 60, 0, 40)]), episode_id="ep-b"),
    ]
    return eps, [episode_labels(ep) for ep in eps]


def read_training_set(path) -> dict:
    g = zarr.open_group(str(path), mode="r")
    return {"data": {k: g["data"][k][...] for k in DATA_KEYS}, "meta": {"episode_ends": g["meta/episode_ends"][...]},
            "attrs": dict(g.attrs)}


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_training_set_layout(tmp_path, two_episodes):
    eps, labels = two_episodes
    path = write_training_set(tmp_path / "train.zarr", labels, eps, {"profile": "cpu"})
    ts = read_training_set(path)
    d = ts["data"]
    assert d["point_cloud"].shape == (130, 1500, 6) and d["point_cloud"].dtype == np.float32
    assert d["dp3_point_cloud"].shape == (130, 1500, 3)
    assert d["state"].shape == (130, 23) and d["action"].dtype == np.float32
    assert d["tacit_target"].shape == (130, 1, 600) and d["tacit_mask"].shape == (130, 1)
    assert d["tacit_mask"].dtype == np.bool_ and d["contact_mask"].dtype == np.bool_
    assert d["contact_target"].shape == (130, 1, 600)
    np.testing.assert_array_equal(ts["meta"]["episode_ends"], [70, 130])
    assert ts["meta"]["episode_ends"].dtype == np.int64
    assert ts["attrs"]["n_camera"] == 600 and ts["attrs"]["arms"] == 1 and ts["attrs"]["task"] == "ball"
    assert ts["attrs"]["fps"] == 20.0 and ts["attrs"]["profile"] == "cpu"
    # content: episode b's frames follow a's; targets zero where unsupervised
    np.testing.assert_array_equal(d["state"][70:], eps[1].state)
    np.testing.assert_array_equal(d["tacit_mask"][:70, 0], labels[0].tacit_mask[0])
    assert np.all(d["tacit_target"][~d["tacit_mask"][:, 0], 0] == 0)
    assert d["tacit_mask"].sum() == labels[0].tacit_mask.sum() + labels[1].tacit_mask.sum() > 0
    # plain zarr v3, chunked along time
    g = zarr.open_group(str(path), mode="r")
    assert g["data/point_cloud"].chunks[0] >= 50 and g["data/point_cloud"].chunks[1:] == (1500, 6)
    assert g.metadata.zarr_format == 3
    # the policy input of a frame is what the live path builds
    frame = {"camera/depth": eps[1].depth[5], "tactile/force": eps[1].tactile_force[5],
             "robot/fingertip_poses": eps[1].fingertip_poses[5], "robot/state": eps[1].state[5]}
    calib = {"intrinsics": eps[1].intrinsics, "extrinsic": eps[1].extrinsic, "depth_scale": eps[1].depth_scale,
             "taxel_positions": eps[1].taxel_positions, "sensor_to_fingertip": eps[1].sensor_to_fingertip}
    np.testing.assert_array_equal(observation_from_frame(frame, calib)["point_cloud"], d["point_cloud"][75])


@pytest.mark.slow
def test_training_set_is_byte_for_byte_deterministic(tmp_path, two_episodes):
    eps, labels = two_episodes
    a = write_training_set(tmp_path / "a.zarr", labels, eps, {"seed": 1})
    b = write_training_set(tmp_path / "b.zarr", [episode_labels(ep) for ep in eps], eps, {"seed": 1})
    ta, tb = _tree_bytes(a), _tree_bytes(b)
    assert ta.keys() == tb.keys() and len(ta) > 10
    assert all(ta[k] == tb[k] for k in ta)
    # rewriting in place replaces atomically and leaves no temporaries
    write_training_set(tmp_path / "a.zarr", labels, eps, {"seed": 1})
    assert _tree_bytes(a) == ta
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zarr", "b.zarr"]


@pytest.mark.slow
def test_labels_store_round_trip_and_determinism(tmp_path, two_episodes):
    _, labels = two_episodes
    p = write_labels_store(tmp_path / "labels.zarr", labels)
    q = write_labels_store(tmp_path / "labels2.zarr", labels)
    assert _tree_bytes(p) == _tree_bytes(q)
    back = read_labels_store(p)
    assert [lb.episode_id for lb in back] == ["ep-a", "ep-b"]
    for x, y in zip(labels, back):
        assert x.events == y.events and x.n_frames == y.n_frames
        np.testing.assert_array_equal(x.tacit_target, y.tacit_target)
        np.testing.assert_array_equal(x.centroids, y.centroids)
        np.testing.assert_array_equal(x.onset_centroids[0], y.onset_centroids[0])
        np.testing.assert_array_equal(x.low_peak_count, y.low_peak_count)
    assert [(e.start, e.stop) for e in back[1].events[0]] == [(10, 20), (45, 60)]


def test_missing_calibration_names_the_episode():
    ep = make_episode(np.zeros((5, 3), dtype=np.int64), episode_id="ep-broken")
    ep.intrinsics = np.zeros((0, 0))
    with pytest.raises(ValueError, match="episode ep-broken: calibration 'intrinsics'"):
        episode_labels(ep)
    ep2 = make_episode(np.zeros((5, 3), dtype=np.int64), episode_id="ep-scale")
    ep2.depth_scale = float("nan")  # what read_episode gives when the attribute is missing
    with pytest.raises(ValueError, match="episode ep-scale: calibration 'depth_scale'"):
        episode_labels(ep2)
    with pytest.raises(ValueError, match="calibration 'extrinsic': missing"):
        observation_from_frame({}, {"intrinsics": np.eye(3)})


def test_empty_crop_in_an_episode_names_episode_and_frame():
    from tacit_pipeline.labels.clouds import CloudConfig

    ep = make_episode(np.zeros((3, 3), dtype=np.int64), episode_id="ep-far")
    cfg = ObservationConfig(cloud=CloudConfig(crop_min=(2.0, 2.0, 2.0), crop_max=(3.0, 3.0, 3.0)))
    with pytest.raises(ValueError, match="episode ep-far, frame 0"):
        episode_labels(ep, cfg)


def test_training_set_rejects_mismatched_inputs(tmp_path, two_episodes):
    eps, labels = two_episodes
    with pytest.raises(ValueError, match="same order"):
        write_training_set(tmp_path / "x.zarr", labels, eps[::-1])
    with pytest.raises(ValueError, match="at least one"):
        write_training_set(tmp_path / "x.zarr", [], [])
    assert not (tmp_path / "x.zarr").exists()


@pytest.mark.slow
def test_benchmark_runs_on_written_episodes(tmp_path, capsys):
    from benchmarks.bench_labels import run

    eps = [make_episode(schedule(30, 3, [(10, 20, 0, 40)]), episode_id=f"b{i}") for i in range(2)]
    paths = [fmt.write_episode(tmp_path, ep) for ep in eps]
    out = run(paths)
    assert out["frames"] == 60 and out["episodes"] == 2 and out["events"] == 2
    assert out["read_s"] > 0 and out["read_all_s"] > 0 and out["chain_s"] > 0 and out["open3d_s"] > 0
    assert out["chain_over_read"] == pytest.approx(out["chain_s"] / out["read_s"])
    assert "chain/read" in capsys.readouterr().out
