"""LeRobot v3 export and import of raw episodes: two simulated episodes go raw -> LeRobot v3 -> raw;
the files follow the v3 layout read back with pyarrow and av; bad datasets fail with one line naming
the dataset, the episode and the field."""
from __future__ import annotations

import dataclasses
import json
import math
import shutil

import av
import dagster as dg
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from assets.definitions import defs
from assets.episodes import episode_partitions, registered_episodes
from assets.resources import TacitSettings
from tacit_pipeline.episodes.format import read_episode, write_episode
from tacit_pipeline.episodes.validate import gate_episodes
from tacit_pipeline.export import lerobot, lerobot_format, lerobot_import, lerobot_schema, lerobot_stats
from tacit_pipeline.export.lerobot import export_lerobot
from tacit_pipeline.export.lerobot_format import FEATURES, SIDECAR, LeRobotExportConfig, LeRobotFormatError
from tacit_pipeline.export.lerobot_import import MARKER, import_lerobot
from tacit_pipeline.labels.observation import episode_labels
from tacit_pipeline.sim.config import CameraConfig, SimConfig
from tacit_pipeline.sim.expert import generate_demo

from .factories import tree_digest
from .label_factories import make_episode, schedule

pytestmark = pytest.mark.slow  # simulated episodes, AV1 video encoding and decoding, and an asset round trip

# RGB goes through lossy AV1 (yuv420p, crf 30): the bound on the mean absolute error per channel value
# (0..255) of the decoded frames, and on its 99th percentile (edges and chroma subsampling of a 64 x 48 image)
RGB_MEAN_ABS_TOL = 3.0
RGB_P99_ABS_TOL = 16.0
PROVENANCE = ("lerobot_dataset", "lerobot_episode_index")  # attributes the import adds
ARROW_DTYPES = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "uint16": pa.uint16(),
                "bool": pa.bool_()}


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """Two simulated ball demonstrations (small camera), written as raw episodes."""
    root = tmp_path_factory.mktemp("lerobot")
    cfg = SimConfig(camera=CameraConfig(width=64, height=48))
    paths = [write_episode(root / "raw", generate_demo("ball", placement, seed, cfg))
             for placement, seed in ((2, 21), (0, 3))]
    return root, paths


@pytest.fixture(scope="module")
def exported(raw):
    root, paths = raw
    return export_lerobot(paths, root / "lerobot")


@pytest.fixture(scope="module")
def imported(raw, exported):
    root, _ = raw
    return import_lerobot(exported, root / "back", "ball")


def _same_episode(a, b) -> dict:
    """Assert every field of two raw episodes equal (RGB within the tolerance); returns the RGB errors."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "rgb":
            assert x.shape == y.shape and y.dtype == np.uint8
            err = np.abs(x.astype(np.int16) - y.astype(np.int16))
            rgb = {"max": int(err.max()), "mean": float(err.mean()), "p99": float(np.percentile(err, 99))}
        elif f.name == "attrs":
            assert {k: v for k, v in y.items() if k not in PROVENANCE} == x
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name
    return rgb


def test_round_trip_is_lossless_but_rgb_and_labels_are_equal(raw, imported, capsys):
    _, paths = raw
    assert [p.name for p in imported] == [p.name for p in paths]
    gate = gate_episodes(imported, "ball")
    assert gate.passed == imported and not gate.rejected
    for before, after in zip(paths, imported):
        a, b = read_episode(before), read_episode(after)
        rgb = _same_episode(a, b)
        with capsys.disabled():
            print(f"\n{a.episode_id}: RGB abs error max {rgb['max']}, mean {rgb['mean']:.3f}, p99 {rgb['p99']:.0f}")
        assert rgb["mean"] <= RGB_MEAN_ABS_TOL and rgb["p99"] <= RGB_P99_ABS_TOL
        la, lb = episode_labels(a), episode_labels(b)
        assert la.n_events > 0 and la.tacit_mask.any()  # the episodes touch: the comparison is not vacuous
        assert la.events == lb.events
        for name in ("tacit_mask", "contact_mask", "index", "lead", "contact_index", "counts", "selected"):
            assert np.array_equal(getattr(la, name), getattr(lb, name)), name
        for name in ("tacit_target", "contact_target", "kappa", "point_cloud", "camera_points", "area"):
            assert np.allclose(getattr(la, name), getattr(lb, name), atol=1e-6, equal_nan=True), name


def _check_column(col: pa.ChunkedArray, ft: dict, rows: int) -> None:
    """The column's Arrow type and every row's shape are those info.json declares (an N-D column read
    as its storage lists, also where ``datasets``' ArrayND types are registered)."""
    arr = col.combine_chunks()
    if isinstance(arr.type, pa.BaseExtensionType):
        arr = arr.storage
    typ, shape = arr.type, list(ft["shape"])
    dims = []
    while pa.types.is_list(typ) or pa.types.is_fixed_size_list(typ):
        if pa.types.is_fixed_size_list(typ):
            dims.append(typ.list_size)
        else:
            lengths = pc.list_value_length(arr).to_numpy()
            assert (lengths == lengths[0]).all()
            dims.append(int(lengths[0]))
        arr, typ = arr.flatten(), typ.value_type
    assert typ == ARROW_DTYPES[ft["dtype"]]
    assert dims == ([] if shape == [1] else shape)
    assert len(arr) == rows * math.prod(shape)


def _check_layout(out, raw_paths) -> None:
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["total_episodes"] == len(raw_paths)
    feats = info["features"]
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[key]["shape"] == [1]
    assert feats[FEATURES["rgb"]]["dtype"] == "video" and feats[FEATURES["depth"]]["dtype"] == "uint16"
    columns = [k for k, ft in feats.items() if ft["dtype"] != "video"]
    episodes = pd.concat([pd.read_parquet(p) for p in sorted((out / "meta/episodes").glob("chunk-*/file-*.parquet"))])
    assert episodes.episode_index.tolist() == list(range(len(raw_paths)))
    assert episodes.dataset_from_index.iloc[0] == 0
    assert (episodes.dataset_from_index.iloc[1:].values == episodes.dataset_to_index.iloc[:-1].values).all()
    assert (episodes.dataset_to_index - episodes.dataset_from_index == episodes.length).all()
    assert episodes.dataset_to_index.iloc[-1] == info["total_frames"]
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and tasks.loc["ball", "task_index"] == 0
    vkey = FEATURES["rgb"]
    for (_, ep), raw_path in zip(episodes.iterrows(), raw_paths):
        T = read_episode(raw_path, arrays={"time"}).n_frames
        assert ep.length == T and list(ep.tasks) == ["ball"] and ep["tacit/episode_id"] == raw_path.stem
        data = pq.read_table(out / info["data_path"].format(chunk_index=ep["data/chunk_index"],
                                                            file_index=ep["data/file_index"]))
        assert data.column_names == columns
        for key in columns:
            _check_column(data.column(key), feats[key], data.num_rows)
        rows = data.filter(pc.and_(pc.greater_equal(data.column("index"), ep.dataset_from_index),
                                   pc.less(data.column("index"), ep.dataset_to_index)))
        assert rows.num_rows == T
        assert set(rows.column("episode_index").to_pylist()) == {ep.episode_index}
        assert rows.column("frame_index").to_pylist() == list(range(T))
        assert np.array_equal(rows.column("timestamp").to_numpy(), (np.arange(T) / 20.0).astype(np.float32))
        video = out / info["video_path"].format(video_key=vkey, chunk_index=ep[f"videos/{vkey}/chunk_index"],
                                                file_index=ep[f"videos/{vkey}/file_index"])
        with av.open(str(video)) as c:
            s = c.streams.video[0]
            times = [float(f.pts * s.time_base) for f in c.decode(s)]
            assert (s.height, s.width) == tuple(feats[vkey]["shape"][:2])
        lo, hi = ep[f"videos/{vkey}/from_timestamp"], ep[f"videos/{vkey}/to_timestamp"]
        assert sum(lo - 1e-4 <= t < hi - 1e-4 for t in times) == T
    stats = json.loads((out / "meta/stats.json").read_text())
    assert set(stats) == set(feats)
    # LeRobot's statistics: per channel of the video (over its sampled frames), per last axis of an array
    sampled = sum(len(lerobot_stats.image_sample_indices(n, LeRobotExportConfig())) for n in episodes.length)
    for key, st in stats.items():
        assert {"min", "max", "mean", "std", "count", "q01", "q50", "q99"} <= set(st)
        want = [3, 1, 1] if key == vkey else feats[key]["shape"][-1:]
        assert list(np.shape(st["mean"])) == want, key
        assert st["count"] == [sampled if key == vkey else info["total_frames"]], key
    sidecar = json.loads((out / SIDECAR).read_text())
    assert [e["episode_index"] for e in sidecar["episodes"]] == list(range(len(raw_paths)))
    assert np.array_equal(sidecar["episodes"][0]["intrinsics"], read_episode(raw_paths[0], arrays=set()).intrinsics)


def test_files_follow_the_v3_layout(raw, exported):
    _check_layout(exported, raw[1])


def test_files_split_across_chunks_and_read_back(raw):
    """Tiny file limits and one file per chunk: every episode its own data and video file in its own chunk."""
    root, paths = raw
    cfg = LeRobotExportConfig(data_files_size_in_mb=1, video_files_size_in_mb=1e-3, chunks_size=1)
    out = export_lerobot(paths, root / "lerobot_split", cfg)
    assert (out / "data/chunk-001/file-000.parquet").exists()
    assert (out / f"videos/{FEATURES['rgb']}/chunk-001/file-000.mp4").exists()
    _check_layout(out, paths)
    back = import_lerobot(out, root / "back_split", "ball")
    for before, after in zip(paths, back):
        _same_episode(read_episode(before), read_episode(after))


def _copy(exported, tmp_path):
    dst = tmp_path / "lerobot"
    shutil.copytree(exported, dst)
    return dst


def _one_line_error(dataset, out, episode: int, field: str, **kw) -> str:
    with pytest.raises(LeRobotFormatError) as exc:
        import_lerobot(dataset, out, "ball", **kw)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"LeRobot dataset {dataset}: episode {episode}: ")
    assert field in msg and "expected" in msg and "got" in msg, msg
    return msg


def test_bad_datasets_fail_naming_dataset_episode_and_field_and_keep_the_earlier_import(exported, tmp_path):
    out = tmp_path / "raw"
    import_lerobot(exported, out, "ball")
    before = tree_digest(out)

    missing = _copy(exported, tmp_path / "missing")  # a declared feature absent from the data file
    data = missing / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    pq.write_table(table.drop_columns([FEATURES["tactile_force"]]), data)
    _one_line_error(missing, out, 0, f"feature '{FEATURES['tactile_force']}'")
    # a mapping naming a feature the dataset does not declare
    mapping = {"features": {**FEATURES, "tactile_force": "observation.tactile.pressure"}}
    _one_line_error(exported, out, 0, "feature 'observation.tactile.pressure'", mapping=mapping)

    short = _copy(exported, tmp_path / "short")  # episode 1 loses its last 5 frames from the data file
    data = short / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    pq.write_table(table.slice(0, table.num_rows - 5), data)
    _one_line_error(short, out, 1, "length")

    ranges = _copy(exported, tmp_path / "ranges")  # meta/episodes disagrees with itself
    ep_file = ranges / "meta/episodes/chunk-000/file-000.parquet"
    eps = pq.read_table(ep_file)
    lengths = eps.column("length").to_numpy().copy()
    lengths[1] += 3
    pq.write_table(eps.set_column(eps.column_names.index("length"), "length", pa.array(lengths)), ep_file)
    _one_line_error(ranges, out, 1, "length")

    uncalibrated = _copy(exported, tmp_path / "uncalibrated")  # no sidecar and no calibration in the mapping
    (uncalibrated / SIDECAR).unlink()
    _one_line_error(uncalibrated, out, 0, "calibration")

    assert tree_digest(out) == before  # every failed import left the earlier one as it was


def test_mapping_calibration_and_flat_features(exported, tmp_path):
    """A foreign-style dataset: no sidecar, calibration in the mapping file, tactile force stored flat."""
    ds = _copy(exported, tmp_path / "foreign")
    side = json.loads((ds / SIDECAR).read_text())
    (ds / SIDECAR).unlink()
    calib = {k: side["episodes"][0][k] for k in lerobot_format.CALIBRATION_FIELDS}
    (tmp_path / "calib.json").write_text(json.dumps(calib))
    data = ds / "data/chunk-000/file-000.parquet"
    table = pq.read_table(data)
    force = lerobot_schema.column_array(table.column(FEATURES["tactile_force"]))[0]
    flat = pa.FixedSizeListArray.from_arrays(pa.array(force.reshape(-1)), int(np.prod(force.shape[1:])))
    table = table.set_column(table.column_names.index(FEATURES["tactile_force"]), "force_flat", flat)
    pq.write_table(table.replace_schema_metadata(None), data)
    info = json.loads((ds / "meta/info.json").read_text())
    info["features"]["force_flat"] = {"dtype": "float32", "shape": [flat.type.list_size], "names": None}
    del info["features"][FEATURES["tactile_force"]]
    (ds / "meta/info.json").write_text(json.dumps(info))
    mapping = tmp_path / "mapping.json"
    mapping.write_text(json.dumps({"features": {**FEATURES, "tactile_force": "force_flat"},
                                   "calibration_file": "calib.json"}))
    paths = import_lerobot(ds, tmp_path / "raw", "ball", mapping=mapping)
    ep = read_episode(paths[0])
    assert np.array_equal(ep.tactile_force, force[: ep.n_frames].reshape(ep.tactile_force.shape))
    assert np.array_equal(ep.intrinsics, calib["intrinsics"])
    assert not gate_episodes(paths, "ball").rejected


def test_clis(raw, exported, tmp_path, capsys):
    root, _ = raw
    assert lerobot.main([str(root / "raw"), "--out", str(tmp_path / "cli")]) == 0
    assert "LeRobot v3.0 dataset" in capsys.readouterr().out
    assert lerobot_import.main([str(tmp_path / "cli"), "--out", str(tmp_path / "back"), "--task", "ball"]) == 0
    assert "2 valid, 0 invalid" in capsys.readouterr().out and (tmp_path / "back" / MARKER).exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not an import")
    assert lerobot_import.main([str(tmp_path / "cli"), "--out", str(tmp_path / "other"), "--task", "ball"]) == 1
    assert "a directory with other files" in capsys.readouterr().err
    assert (tmp_path / "other" / "notes.txt").exists()


def test_assets_export_then_import_through_the_raw_asset(raw, tmp_path):
    _, paths = raw

    def run(settings, selection, instance=None, partition_key=None):
        part = episode_partitions("ball") if partition_key else None
        job = dg.define_asset_job("lerobot", selection=selection, partitions_def=part)
        d = dg.Definitions(assets=defs.assets, asset_checks=defs.asset_checks, jobs=[job],
                           resources={"settings": settings})
        res = d.resolve_job_def("lerobot").execute_in_process(instance=instance or dg.DagsterInstance.ephemeral(),
                                                              partition_key=partition_key)
        assert res.success
        return res

    data = tmp_path / "data"
    recorded = TacitSettings(root=str(data), recorded_dirs={"ball": str(paths[0].parent)})
    res = run(recorded, [dg.AssetKey(["ball", "raw_demonstrations"]), dg.AssetKey(["ball", "lerobot_export"])])
    md = res.asset_materializations_for_node("ball__lerobot_export")[0].metadata
    assert md["episodes"].value == 2 and FEATURES["tactile_depth"] in md["features"].value
    export = recorded.layout().lerobot_export("ball")
    assert (export / "meta/info.json").exists()

    imported = TacitSettings(root=str(tmp_path / "data2"), lerobot_dirs={"ball": str(export)})
    with dg.instance_for_test() as instance:
        run(imported, [dg.AssetKey(["ball", "raw_demonstrations"])], instance)
        manifest = json.loads(imported.manifest_path("ball").read_text())
        assert manifest["source"] == f"lerobot: {export}" and not manifest["rejected"]
        assert sorted(p.split("/")[-1] for p in manifest["episodes"]) == sorted(p.name for p in paths)
        assert all(p.startswith(str(imported.layout().lerobot_import_dir("ball").resolve()))
                   for p in manifest["episodes"])
        # then the same assets as simulated episodes: one episode partition, the task's labels
        names = registered_episodes(instance, "ball")
        assert sorted(names) == sorted(p.name.removesuffix(".zarr") for p in paths)
        run(imported, [dg.AssetKey(["ball", "episode_labels"])], instance, partition_key=names[0])
        res = run(imported, [dg.AssetKey(["ball", "labels"])], instance)
    md = res.asset_materializations_for_node("ball__labels")[0].metadata
    assert md["episodes"].value == 2 and md["reused_partitions"].value == 1 and md["labelled_in_this_run"].value == 1


def test_export_refuses_episodes_of_another_shape_and_keeps_the_earlier_export(tmp_path):
    small = write_episode(tmp_path / "raw", make_episode(schedule(40, 3, [(10, 20, 0, 30)]), episode_id="small"))
    large = write_episode(tmp_path / "raw", make_episode(schedule(40, 3, [(10, 20, 0, 30)]), episode_id="large",
                                                         scale=2))
    out = export_lerobot([small], tmp_path / "lerobot")
    before = tree_digest(out)
    with pytest.raises(LeRobotFormatError) as exc:
        export_lerobot([small, large], out)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"LeRobot dataset {out}: episode 1 (large): field ")
    assert "expected shape (40, 48, 64, 3)" in msg and "got (40, 96, 128, 3)" in msg, msg
    assert tree_digest(out) == before
