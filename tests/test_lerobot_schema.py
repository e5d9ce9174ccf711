"""Our LeRobot v3 export is what LeRobot's own writer produces, so that its tools can edit it: N-D
features carry Hugging Face ``datasets``' ArrayND extension types, ``meta/episodes`` holds LeRobot's
per-episode statistics and ``meta/stats.json`` their aggregate; the importer reads this layout and
the earlier one (plain nested lists, no per-episode statistics) exactly.

The reference, tests/data/lerobot_v3_reference.json, was written by LeRobot 0.4.4 and ``datasets``
themselves (tests/data/lerobot_reference.py, run in an environment of its own). The extension types
are registered here from their documented layout (name ``datasets.features.features.Array<N>DExtensionType``,
storage nested lists, metadata the JSON ``[shape, dtype]``) where a test reads through them; the last
test compares with ``datasets`` itself where it is installed.
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tacit_pipeline.episodes.format import read_episode, write_episode
from tacit_pipeline.export import lerobot_format, lerobot_schema, lerobot_stats
from tacit_pipeline.export.lerobot import export_lerobot
from tacit_pipeline.export.lerobot_format import FEATURES, LeRobotExportConfig
from tacit_pipeline.export.lerobot_import import import_lerobot
from tacit_pipeline.export.lerobot_stats import feature_episode_stats

from .label_factories import make_episode, schedule

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "lerobot_v3_reference.json").read_text())
_spec = importlib.util.spec_from_file_location("lerobot_reference", DATA / "lerobot_reference.py")
reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reference)

DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
LENGTHS = (30, 120)  # frames of the two hand-built episodes; LeRobot samples 100 of the second's images
QUANTILES = ("q01", "q10", "q50", "q90", "q99")
CONFIG = LeRobotExportConfig()
EXT_NAME, EXT_META = b"ARROW:extension:name", b"ARROW:extension:metadata"
# float32 features: LeRobot accumulates their mean and mean of squares in float32 (the std from their
# difference), we in float64; the two agree to this relative tolerance
FLOAT32_REL_TOL = 1e-5


# ---------------------------------------------------------------- the extension types, from their documented layout


class NDArrayDtype(pd.api.extensions.ExtensionDtype):
    """The pandas dtype of an ArrayND column: one numpy array of the declared shape and dtype per row."""

    type = np.ndarray
    kind = "O"
    name = "ndarray"

    @classmethod
    def construct_array_type(cls):
        return pd.arrays.NumpyExtensionArray

    def __from_arrow__(self, array):
        chunks = array.chunks if isinstance(array, pa.ChunkedArray) else [array]
        cells = np.empty(sum(len(c) for c in chunks), dtype=object)
        cells[:] = [row for c in chunks for row in nd_values(c)]
        return pd.arrays.NumpyExtensionArray(cells)


class ArrayND(pa.ExtensionType):
    """``datasets``' Array<N>DExtensionType as documented: storage lists of lists of the value type,
    serialised as the JSON ``[shape, dtype]``."""

    def __init__(self, shape, dtype: str):
        self.shape, self.value_type = tuple(int(n) for n in shape), dtype
        storage = pa.from_numpy_dtype(np.dtype(dtype))
        for _ in self.shape:
            storage = pa.list_(storage)
        super().__init__(storage, f"datasets.features.features.Array{len(self.shape)}DExtensionType")

    def __arrow_ext_serialize__(self) -> bytes:
        return json.dumps([list(self.shape), self.value_type]).encode()

    @classmethod
    def __arrow_ext_deserialize__(cls, storage_type, serialized):
        shape, dtype = json.loads(serialized)
        return cls(shape, dtype)

    def to_pandas_dtype(self):
        return NDArrayDtype()


def nd_values(arr: pa.ExtensionArray) -> np.ndarray:
    """(rows, *shape) values of an ArrayND array, shaped by its type's declared shape and dtype."""
    flat = arr.storage
    for _ in arr.type.shape:
        flat = flat.flatten()
    return flat.to_numpy(zero_copy_only=False).astype(arr.type.value_type).reshape((len(arr), *arr.type.shape))


@contextlib.contextmanager
def array_types(register: bool = True):
    """ArrayND (2..5 dimensions) registered for the block (``register=False``: no type of these names
    registered, as for a reader without ``datasets``); ``datasets``' own types, where it was imported
    and registered them, are set aside meanwhile and registered again after."""
    names = {n: f"datasets.features.features.Array{n}DExtensionType" for n in range(2, 6)}
    aside = []
    for n, name in names.items():
        with contextlib.suppress(KeyError):
            pa.unregister_extension_type(name)
            aside.append(n)
    for n in names if register else ():
        pa.register_extension_type(ArrayND((1,) * n, "int64"))
    try:
        yield
    finally:
        for name in names.values() if register else ():
            pa.unregister_extension_type(name)
        if aside:
            features = sys.modules["datasets.features.features"]
            for n in aside:
                pa.register_extension_type(getattr(features, f"Array{n}DExtensionType")((1,) * n, "int64"))


# ---------------------------------------------------------------- fixtures


def hand_built(episode_id: str, frames: int, seed: int):
    """A synthetic episode with every feature of our export varying (RGB, depth, validity, object truth)."""
    ep = make_episode(schedule(frames, 3, [(5, 20, 0, 40), (8, 25, 2, 12)]), episode_id=episode_id)
    rng = np.random.default_rng(seed)
    depth = ep.depth.astype(np.int64) + rng.integers(-3, 4, ep.depth.shape)
    depth[:, :2, :3] = 0  # no return
    objects = np.concatenate([rng.normal(0.0, 0.1, (frames, 1, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1, 1))], -1)
    return dataclasses.replace(
        ep, rgb=rng.integers(0, 256, ep.rgb.shape, dtype=np.uint8), depth=depth.astype(np.uint16),
        tactile_valid=rng.random(ep.tactile_valid.shape) > 0.2, objects=objects, object_names=["ball"])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("lerobot_schema")
    paths = [write_episode(root / "raw", hand_built(f"hand_{i}", n, seed=i)) for i, n in enumerate(LENGTHS)]
    return root, paths, export_lerobot(paths, root / "lerobot")


def info_features(out: Path) -> dict:
    return json.loads((out / "meta/info.json").read_text())["features"]


def raw_values(paths, key: str) -> np.ndarray:
    """Feature ``key`` of every raw episode, one after another (LeRobot's standard columns built as it does)."""
    out, start = [], 0
    for i, p in enumerate(paths):
        ep = read_episode(p)
        out.append(lerobot_format.feature_values(ep, lerobot_format.standard_columns(ep, i, start, 0), key))
        start += ep.n_frames
    return np.concatenate(out)


def extension_of(field: pa.Field) -> tuple[bytes | None, bytes | None]:
    """(extension name, extension metadata) of a field: from its metadata as read without the type
    registered, or from the type where it is (``datasets`` imported)."""
    if isinstance(field.type, pa.BaseExtensionType):
        return field.type.extension_name.encode(), field.type.__arrow_ext_serialize__()
    md = field.metadata or {}
    return md.get(EXT_NAME), md.get(EXT_META)


def nd_features(features: dict) -> dict:
    return {k: ft for k, ft in features.items() if ft["dtype"] != "video" and len(ft["shape"]) >= 2}


# ---------------------------------------------------------------- N-D features


def test_features_are_those_the_reference_was_written_for(dataset):
    _, _, out = dataset
    ours = {k: {"dtype": ft["dtype"], "shape": ft["shape"]} for k, ft in info_features(out).items()}
    assert ours == REFERENCE["features"] and list(ours) == list(REFERENCE["features"])  # LeRobot's order too


def test_data_fields_are_those_lerobot_and_datasets_write(dataset):
    """Field by field: storage type, nullability, extension name and metadata; then the schema's
    ``huggingface`` metadata (LeRobot's file adds its dataset's ``fingerprint``, a hash of its rows)."""
    _, _, out = dataset
    schema = pq.read_schema(out / DATA_FILE)
    for ref in (REFERENCE["data_schema"], REFERENCE["datasets_schema"]):
        assert [f.name for f in schema] == [f["name"] for f in ref["fields"]]
        for field, want in zip(schema, ref["fields"]):
            assert reference.render_type(field.type) == want["type"], field.name
            assert field.nullable == want["nullable"], field.name
            assert extension_of(field) == tuple(v.encode() if v else None for v in
                                                (want["extension_name"], want["extension_metadata"])), field.name
    assert schema.metadata[b"huggingface"].decode() == REFERENCE["datasets_schema"]["huggingface"]
    lerobots = json.loads(REFERENCE["data_schema"]["huggingface"])
    assert set(lerobots) == {"info", "fingerprint"}
    assert json.loads(schema.metadata[b"huggingface"]) == {"info": lerobots["info"]}


def test_every_nd_feature_carries_its_array_extension(dataset):
    _, _, out = dataset
    feats = info_features(out)
    schema = pq.read_schema(out / DATA_FILE)
    nd = nd_features(feats)
    assert set(nd) == {FEATURES[r] for r in ("depth", "tactile_depth", "tactile_force", "fingertip_poses",
                                             "palm_pose", "objects")}
    for field in schema:
        ft = feats[field.name]
        name, meta = extension_of(field)
        if field.name in nd:
            assert name == f"datasets.features.features.Array{len(ft['shape'])}DExtensionType".encode(), field.name
            assert json.loads(meta) == [ft["shape"], ft["dtype"]], field.name
        else:
            assert name is None and meta is None, field.name


def test_nd_columns_read_back_through_the_extension_type(dataset):
    _, paths, out = dataset
    feats = info_features(out)
    with array_types():
        table = pq.read_table(out / DATA_FILE)
        for key, ft in nd_features(feats).items():
            col = table.column(key)
            assert isinstance(col.type, ArrayND), key
            assert list(col.type.shape) == ft["shape"] and col.type.value_type == ft["dtype"], key
            values = np.concatenate([nd_values(c) for c in col.chunks])
            assert values.shape == (sum(LENGTHS), *ft["shape"]) and values.dtype == np.dtype(ft["dtype"]), key
            assert np.array_equal(values, raw_values(paths, key)), key


def _old_layout(out: Path, dst: Path) -> Path:
    """A copy of ``out`` in the layout of our exports before the ArrayND types: N-D columns plain
    nested lists (no extension metadata), 1-D features as ``datasets`` 3's ``Sequence``, no per-episode
    statistics in ``meta/episodes``."""
    shutil.copytree(out, dst)
    for path in (dst / "data").glob("chunk-*/file-*.parquet"):
        with array_types(register=False):
            table = pq.read_table(path)
        hf = json.loads(table.schema.metadata[b"huggingface"])
        for ft in hf["info"]["features"].values():
            if ft["_type"] == "List":
                ft["_type"] = "Sequence"
        schema = pa.schema([pa.field(f.name, f.type) for f in table.schema], metadata={"huggingface": json.dumps(hf)})
        pq.write_table(pa.Table.from_arrays(table.columns, schema=schema), path)
    path = dst / EPISODES_FILE
    episodes = pq.read_table(path)
    pq.write_table(episodes.drop_columns([c for c in episodes.column_names if c.startswith("stats/")]), path)
    return dst


def test_pandas_gets_arrays_through_the_type_and_rows_of_rows_without_it(dataset, tmp_path):
    """What LeRobot's tools see: they read the data files with pandas, ``datasets``' types registered."""
    _, paths, out = dataset
    old = _old_layout(out, tmp_path / "old")
    feats = nd_features(info_features(out))
    with array_types():
        new_df, old_df = pd.read_parquet(out / DATA_FILE), pd.read_parquet(old / DATA_FILE)
    with array_types(register=False):
        plain_df = pd.read_parquet(out / DATA_FILE)  # a reader without the types
    for key, ft in feats.items():
        first = raw_values(paths, key)[0]
        cell = new_df[key].iloc[0]
        assert isinstance(cell, np.ndarray) and cell.shape == tuple(ft["shape"]) and cell.dtype == np.dtype(ft["dtype"])
        assert np.array_equal(cell, first), key
        for df in (old_df, plain_df):  # the defect LeRobot's tools choke on: object arrays of row arrays
            cell = df[key].iloc[0]
            assert cell.shape == (ft["shape"][0],), key
            for n in ft["shape"][1:]:  # one level of object arrays per further axis
                assert cell.dtype == object and len(cell[0]) == n, key
                cell = cell[0]
            assert cell.dtype == np.dtype(ft["dtype"]), key


# ---------------------------------------------------------------- per-episode statistics


def test_episode_columns_are_lerobots(dataset):
    """Every column LeRobot's episode writer produces, ``stats/<feature>/<stat>`` included, with its Arrow type
    and in its order; ours (``tacit/*``) after them."""
    _, _, out = dataset
    schema = pq.read_schema(out / EPISODES_FILE)
    want = REFERENCE["episode_columns"]
    assert [c for c in schema.names if not c.startswith("tacit/")] == list(want)
    assert {c: reference.render_type(schema.field(c).type) for c in want} == want
    stats = [c for c in want if c.startswith("stats/")]
    assert len(stats) == 10 * len(REFERENCE["features"])  # every feature, its 10 statistics


def _nested(value):
    """A parquet list cell as pandas hands it (object arrays of arrays where nested) as nested lists."""
    if isinstance(value, np.ndarray) and value.dtype == object:
        return [_nested(v) for v in value]
    return value.tolist() if isinstance(value, np.ndarray) else value


def _episode_stats_rows(out: Path) -> list[dict[str, dict[str, np.ndarray]]]:
    """The statistics of each episode as LeRobot's tools read them (pandas), back in their stored shapes."""
    df = pd.read_parquet(out / EPISODES_FILE)
    stats = []
    for _, row in df.iterrows():
        ep: dict[str, dict[str, np.ndarray]] = {}
        for col in (c for c in df.columns if c.startswith("stats/")):
            _, key, name = col.split("/")
            ep.setdefault(key, {})[name] = np.array(_nested(row[col]))
        stats.append(ep)
    return stats


def _rows(values: np.ndarray, ft: dict, config: LeRobotExportConfig = CONFIG) -> tuple[np.ndarray, int]:
    """LeRobot's reduction, from its definition: a video's sampled frames, pixels x channels in [0, 1];
    an array's elements but its last axis x its last axis; and the count."""
    if ft["dtype"] == "video":
        n = len(values)
        samples = n if n < config.image_samples_min else max(config.image_samples_min, int(n**0.75))
        idx = np.round(np.linspace(0, n - 1, samples)).astype(int)
        return values[idx].reshape(-1, values.shape[-1]).astype(np.float64) / 255.0, samples
    return values.reshape(len(values), -1, ft["shape"][-1]).reshape(-1, ft["shape"][-1]), len(values)


def test_episode_stats_are_lerobots_statistics_of_each_episode(dataset):
    _, paths, out = dataset
    feats = info_features(out)
    stats = _episode_stats_rows(out)
    start = 0
    for i, (p, st) in enumerate(zip(paths, stats)):
        ep = read_episode(p)
        standard = lerobot_format.standard_columns(ep, i, start, 0)
        start += ep.n_frames
        assert set(st) == set(feats)
        for key, ft in feats.items():
            rows, count = _rows(np.asarray(lerobot_format.feature_values(ep, standard, key)), ft)
            shape = (3, 1, 1) if ft["dtype"] == "video" else (ft["shape"][-1],)
            s = st[key]
            assert list(s) == ["min", "max", "mean", "std", "count", *QUANTILES], key
            assert all(s[name].shape == shape for name in s if name != "count"), key
            assert s["count"].tolist() == [count], key
            f64 = rows.astype(np.float64)
            assert np.array_equal(s["min"].reshape(-1), rows.min(0)), key
            assert np.array_equal(s["max"].reshape(-1), rows.max(0)), key
            assert s["min"].dtype.kind == ("f" if ft["dtype"] in ("video", "float32", "float64") else
                                           "b" if ft["dtype"] == "bool" else "i"), key
            assert np.allclose(s["mean"].reshape(-1), f64.mean(0), rtol=1e-12, atol=0), key
            assert np.allclose(s["std"].reshape(-1), f64.std(0), rtol=1e-9, atol=1e-12), key
            # quantiles from a histogram of 5,000 bins: in order, each in the bin of the order statistic
            # it stands for (the ceil(q N)-th of the N rows), so within one bin width of it
            width = (f64.max(0) - f64.min(0)) / CONFIG.quantile_bins
            qs = np.stack([s[q].reshape(-1) for q in QUANTILES])
            assert (np.diff(qs, axis=0) >= 0).all(), key
            ordered = np.sort(f64, axis=0)
            for q, got in zip(CONFIG.quantiles, qs):
                exact = ordered[math.ceil(q * len(f64)) - 1]
                assert (np.abs(got - exact) <= width * (1 + 1e-6) + 1e-9).all(), (key, q)


def test_stats_json_is_the_aggregate_of_the_episode_stats(dataset):
    """min of the mins, max of the maxes, the count-weighted mean, the std of the union of the episodes,
    the count-weighted mean of each quantile; for arrays the mean and std of every frame together."""
    _, paths, out = dataset
    feats = info_features(out)
    stats = _episode_stats_rows(out)
    agg = json.loads((out / "meta/stats.json").read_text())
    assert list(agg) == list(feats)
    for key, ft in feats.items():
        eps = [s[key] for s in stats]
        n = np.array([e["count"][0] for e in eps], float)
        w = n.reshape((-1,) + (1,) * eps[0]["mean"].ndim)
        mean = sum(wi * e["mean"] for wi, e in zip(w, eps)) / n.sum()
        var = sum(wi * (e["std"] ** 2 + (e["mean"] - mean) ** 2) for wi, e in zip(w, eps)) / n.sum()
        a = {k: np.array(v) for k, v in agg[key].items()}
        assert a["count"].tolist() == [int(n.sum())], key
        assert np.array_equal(a["min"], np.min([e["min"] for e in eps], 0)), key
        assert np.array_equal(a["max"], np.max([e["max"] for e in eps], 0)), key
        assert np.allclose(a["mean"], mean, rtol=1e-12) and np.allclose(a["std"], np.sqrt(var), rtol=1e-12), key
        for q in QUANTILES:
            assert np.allclose(a[q], sum(wi * e[q] for wi, e in zip(w, eps)) / n.sum(), rtol=1e-12), (key, q)
        if ft["dtype"] != "video":  # every frame is in the statistics: the union's mean and std are the data's
            rows = _rows(raw_values(paths, key), ft)[0].astype(np.float64)
            assert np.allclose(a["mean"], rows.mean(0), rtol=1e-9, atol=1e-12), key
            assert np.allclose(a["std"], rows.std(0), rtol=1e-9, atol=1e-12), key


def test_statistics_of_hand_built_values():
    """Known answers: per last axis, counts in frames, a video per channel in [0, 1], LeRobot's sampling."""
    state = {"dtype": "float32", "shape": [2]}
    st = feature_episode_stats(np.array([[0, 10], [1, 11], [2, 12], [3, 13]], np.float32), state, CONFIG)
    assert st["min"].tolist() == [0, 10] and st["max"].tolist() == [3, 13] and st["count"].tolist() == [4]
    assert np.allclose(st["mean"], [1.5, 11.5]) and np.allclose(st["std"], np.sqrt(1.25))
    cube = {"dtype": "float64", "shape": [2, 3]}  # rows (frame, first axis), columns the last axis
    st = feature_episode_stats(np.arange(12.0).reshape(2, 2, 3), cube, CONFIG)
    assert st["min"].tolist() == [0, 1, 2] and st["max"].tolist() == [9, 10, 11] and st["count"].tolist() == [2]
    assert np.allclose(st["mean"], [4.5, 5.5, 6.5]) and np.allclose(st["std"], np.sqrt(11.25))
    video = {"dtype": "video", "shape": [4, 6, 3]}
    st = feature_episode_stats(np.broadcast_to(np.array([255, 0, 51], np.uint8), (5, 4, 6, 3)), video, CONFIG)
    for name in ("min", "max", "mean", *QUANTILES[1:4]):
        assert st[name].shape == (3, 1, 1) and np.allclose(st[name].reshape(-1), [1.0, 0.0, 0.2], atol=1e-9), name
    assert np.allclose(st["std"], 0) and st["count"].tolist() == [5]
    # integer columns are counted value by value (exactly), unless their range is too wide: the same
    # statistics as their values as float64 (same histogram edges, so the same quantiles)
    depth = np.random.default_rng(5).integers(0, 3000, (40, 3, 4)).astype(np.uint16)
    counted = feature_episode_stats(depth, {"dtype": "uint16", "shape": [3, 4]}, CONFIG)
    floats = feature_episode_stats(depth.astype(np.float64), {"dtype": "float64", "shape": [3, 4]}, CONFIG)
    for name in counted:
        assert np.allclose(counted[name], floats[name], rtol=1e-12, atol=0), name
    wide = feature_episode_stats(np.array([0, 10**9, 5, 7], np.int64), {"dtype": "int64", "shape": [1]}, CONFIG)
    assert wide["min"].tolist() == [0] and wide["max"].tolist() == [10**9] and wide["count"].tolist() == [4]
    assert np.allclose(wide["mean"], [(10**9 + 12) / 4]) and np.allclose(wide["std"], np.std([0, 10**9, 5, 7]))
    # LeRobot's sample counts (its estimate_num_samples docstring) and its image strides
    for frames, samples in ((50, 50), (366, 100), (1000, 177), (2000, 299), (5000, 594), (10_000, 1000),
                            (20_000, 1681)):
        idx = lerobot_stats.image_sample_indices(frames, CONFIG)
        assert len(idx) == samples and idx[0] == 0 and idx[-1] == frames - 1, frames
    sizes = ((48, 64), (240, 424), (480, 640), (720, 1280))
    assert [lerobot_stats.image_stride(h, w, CONFIG) for h, w in sizes] == [1, 2, 4, 8]


def _case_stats() -> tuple[list[dict], dict]:
    """Our statistics of the reference's statistics case, per episode (same data, same standard columns)."""
    case = REFERENCE["stats_case"]
    ours, start = [], 0
    for e, frames in enumerate(case["lengths"]):
        standard = {"timestamp": np.arange(frames) / REFERENCE["fps"], "frame_index": np.arange(frames),
                    "episode_index": np.full(frames, e), "index": start + np.arange(frames),
                    "task_index": np.zeros(frames, np.int64)}
        start += frames
        ours.append({k: feature_episode_stats(
            standard[k] if k in standard else reference.case_values(k, reference.STATS_FEATURES[k], frames, e), ft,
            CONFIG) for k, ft in case["features"].items()})
    return ours, case


def test_statistics_equal_those_lerobot_wrote():
    """LeRobot's own episode writer on the same data: every statistic the same, the quantiles to the bit;
    mean and std within float32 rounding (LeRobot accumulates float32 features in float32), except the
    std of integer images and depth, where LeRobot squares uint8 and uint16 in place and overflows."""
    ours, case = _case_stats()
    overflow = {k for k, ft in case["features"].items() if ft["dtype"] in ("video", "uint16")}
    for col, values in case["episodes"].items():
        _, key, name = col.split("/")
        ft = case["features"][key]
        for e, want in enumerate(values):
            got, want = ours[e][key][name], np.array(want)
            assert got.shape == want.shape, col
            if name in ("mean", "std"):
                if name == "std" and key in overflow:
                    continue  # compared with numpy's below
                rel = FLOAT32_REL_TOL if ft["dtype"] == "float32" else 1e-12
                assert np.allclose(got, want, rtol=rel, atol=1e-15), (col, e)
            else:
                assert np.array_equal(got.astype(want.dtype), want), (col, e)
    for e, frames in enumerate(case["lengths"]):
        for key in overflow:
            ft = case["features"][key]
            rows = _rows(reference.case_values(key, reference.STATS_FEATURES[key], frames, e), ft)[0]
            assert np.allclose(ours[e][key]["std"].reshape(-1), rows.astype(np.float64).std(0), rtol=1e-12), key
    # LeRobot's meta/stats.json is the aggregate of its episode statistics by our aggregate_stats
    theirs = [{k: {n: np.array(case["episodes"][f"stats/{k}/{n}"][e]) for n in ours[e][k]} for k in ours[e]}
              for e in range(len(ours))]
    agg = lerobot_stats.aggregate_stats(theirs)
    assert set(agg) == set(case["stats"])
    for key, st in case["stats"].items():
        for name, want in st.items():
            assert np.allclose(agg[key][name], np.array(want), rtol=FLOAT32_REL_TOL, atol=1e-15), (key, name)


# ---------------------------------------------------------------- import, both layouts


def _same_arrays(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in ("rgb", "attrs"):
            continue  # lossy video; attrs gain the import's provenance
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def test_the_importer_reads_both_layouts_exactly(dataset, tmp_path):
    _, paths, out = dataset
    old = _old_layout(out, tmp_path / "old")
    new_back = import_lerobot(out, tmp_path / "new_back", "ball")
    old_back = import_lerobot(old, tmp_path / "old_back", "ball")
    with array_types():  # the N-D columns read as the extension type
        typed_back = import_lerobot(out, tmp_path / "typed_back", "ball")
    for raw, *backs in zip(paths, new_back, old_back, typed_back):
        a = read_episode(raw)
        for b in backs:
            _same_arrays(a, read_episode(b))


# ---------------------------------------------------------------- with datasets itself, where installed


def test_datasets_reads_our_data_file_with_lerobots_feature_types(dataset, tmp_path):
    datasets = pytest.importorskip("datasets")
    _, paths, out = dataset
    feats = {k: ft for k, ft in info_features(out).items() if ft["dtype"] != "video"}

    def hf_type(ft):  # LeRobot's get_hf_features_from_features
        shape = tuple(ft["shape"])
        if shape == (1,):
            return datasets.Value(ft["dtype"])
        if len(shape) == 1:
            return datasets.Sequence(length=shape[0], feature=datasets.Value(ft["dtype"]))
        return getattr(datasets, f"Array{len(shape)}D")(shape=shape, dtype=ft["dtype"])

    want = datasets.Features({k: hf_type(ft) for k, ft in feats.items()})
    ds = datasets.Dataset.from_parquet(str(out / DATA_FILE), cache_dir=str(tmp_path / "cache"))
    assert ds.features == want and len(ds) == sum(LENGTHS)
    row = ds.with_format("numpy")[0]
    assert row[FEATURES["depth"]].shape == tuple(feats[FEATURES["depth"]]["shape"])
    # datasets writing the same columns writes our schema, field for field and its metadata byte for byte
    cols = {k: raw_values(paths, k)[:5].astype(ft["dtype"]) for k, ft in feats.items()}
    theirs = datasets.Dataset.from_dict(cols, features=want, split="train").with_format("arrow")[:].schema
    ours = lerobot_schema.data_schema(info_features(out))
    assert ours.names == theirs.names
    for a, b in zip(ours, theirs):
        ext = isinstance(b.type, pa.BaseExtensionType)
        assert str(a.type) == str(b.type.storage_type if ext else b.type) and a.nullable == b.nullable, a.name
        assert (a.metadata or {}).get(EXT_NAME) == (b.type.extension_name.encode() if ext else None), a.name
        assert (a.metadata or {}).get(EXT_META) == (b.type.__arrow_ext_serialize__() if ext else None), a.name
    assert ours.metadata[b"huggingface"] == theirs.metadata[b"huggingface"]
    df = pd.read_parquet(out / DATA_FILE)  # with datasets imported, its types are registered: proper arrays
    for key, ft in nd_features(feats).items():
        cell = df[key].iloc[len(df) - 1]
        assert cell.shape == tuple(ft["shape"]) and cell.dtype == np.dtype(ft["dtype"]), key
        assert np.array_equal(cell, raw_values(paths, key)[-1]), key
