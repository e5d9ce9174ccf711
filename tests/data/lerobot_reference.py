"""Writes ``lerobot_v3_reference.json``: what LeRobot 0.4.4 and Hugging Face ``datasets`` themselves
write for the features of our LeRobot export, for tests/test_lerobot_schema.py to compare against.

Run it in an environment of its own with ``lerobot==0.4.4`` (which brings ``datasets`` 4.x and a
torch of its own; it is not a dependency of this project):

    python tests/data/lerobot_reference.py [OUT.json]

LeRobot's own writer (``LeRobotDataset.create``, ``add_frame``, ``save_episode``) records
episodes of ``case_values`` data twice, and the script stores:

- with ``FEATURES`` (those of the test's export; the test checks that they are) and ``LENGTHS``:
  ``data_schema``, per field of the data file LeRobot wrote its Arrow storage type
  (``render_type``), extension name and extension metadata, and the schema's ``huggingface``
  metadata; ``datasets_schema``, the same for a file that ``datasets`` alone writes
  (``Dataset.from_dict`` with LeRobot's features, as ``lerobot.datasets.utils`` builds them);
  ``episode_columns``, the Arrow type of each ``stats/<feature>/<stat>`` column of the
  ``meta/episodes`` file LeRobot wrote;
- with the smaller ``STATS_FEATURES`` (every dtype and rank of ours, small shapes) and
  ``STATS_LENGTHS`` (the second episode long enough for LeRobot to sample its video frames):
  ``stats_case``, the value of each ``stats/...`` column in each episode and LeRobot's
  ``meta/stats.json``.

Only numpy is imported at module level, so that the test can import ``case_values``,
``render_type`` and ``FEATURES`` from here without LeRobot.
"""
from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

FPS = 20
LENGTHS = (6, 9)  # frames of the episodes of the schema case
STATS_LENGTHS = (6, 150)  # ... of the statistics case: LeRobot samples 100 of the 150 frames' images
TASK = "ball"
# the features of the test's export, in its order (LeRobot adds its standard columns itself)
FEATURES = {
    "observation.images.rgb": {"dtype": "video", "shape": [48, 64, 3], "names": ["height", "width", "channels"]},
    "observation.depth": {"dtype": "uint16", "shape": [48, 64], "names": ["height", "width"]},
    "observation.tactile.depth": {"dtype": "float32", "shape": [3, 20, 15], "names": ["sensor", "row", "column"]},
    "observation.tactile.force": {"dtype": "float32", "shape": [3, 20, 15], "names": ["sensor", "row", "column"]},
    "observation.tactile.valid": {"dtype": "bool", "shape": [3], "names": None},
    "observation.fingertip_poses": {"dtype": "float64", "shape": [4, 4, 4], "names": ["fingertip", "row", "column"]},
    "observation.palm_pose": {"dtype": "float64", "shape": [1, 4, 4], "names": ["arm", "row", "column"]},
    "observation.state": {"dtype": "float32", "shape": [23], "names": None},
    "action": {"dtype": "float32", "shape": [23], "names": None},
    "tacit.time": {"dtype": "float64", "shape": [1], "names": None},
    "tacit.truth.objects": {"dtype": "float64", "shape": [1, 7], "names": ["object", "position_quaternion_wxyz"]},
}
STATS_FEATURES = {
    "observation.images.rgb": {"dtype": "video", "shape": [48, 64, 3], "names": ["height", "width", "channels"]},
    "observation.depth": {"dtype": "uint16", "shape": [3, 4], "names": None},
    "observation.tactile.depth": {"dtype": "float32", "shape": [2, 2, 3], "names": None},
    "observation.tactile.valid": {"dtype": "bool", "shape": [2], "names": None},
    "observation.palm_pose": {"dtype": "float64", "shape": [2, 2, 4], "names": None},
    "observation.state": {"dtype": "float32", "shape": [5], "names": None},
    "tacit.time": {"dtype": "float64", "shape": [1], "names": None},
    "tacit.truth.objects": {"dtype": "float64", "shape": [2, 7], "names": None},
}


def case_values(key: str, ft: dict, frames: int, episode: int) -> np.ndarray:
    """Deterministic (frames, *shape) values of one feature in one episode, spread over the dtype's
    range (uint16 depth to 61,000: LeRobot squares it in uint16, which overflows)."""
    shape = tuple(ft["shape"])
    salt = sum(map(ord, key))
    x = (np.arange(frames * math.prod(shape), dtype=np.int64) * 7919 + 104729 * (episode + 1) + 31 * salt) % 1009
    x = x.reshape((frames, *shape))
    dtype = ft["dtype"]
    if dtype == "video":
        return (x % 256).astype(np.uint8)
    if dtype == "uint16":
        return (x * 61).astype(np.uint16)
    if dtype == "float32":
        return (x / 1009 * 0.02).astype(np.float32)
    if dtype == "float64":
        return x / 1009 - 0.25
    if dtype == "bool":
        return x % 3 == 0
    if dtype == "int64":
        return x
    raise ValueError(f"case_values: no rule for dtype {dtype!r}")


def render_type(t) -> str:
    """An Arrow type as text, list field names left out (pyarrow names them 'item' in memory and
    'element' when it reads parquet)."""
    import pyarrow as pa

    if isinstance(t, pa.BaseExtensionType):
        t = t.storage_type
    if pa.types.is_fixed_size_list(t):
        return f"fixed_size_list<{render_type(t.value_type)}>[{t.list_size}]"
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return f"list<{render_type(t.value_type)}>"
    return str(t)


def _fields(schema) -> list[dict]:
    import pyarrow as pa

    out = []
    for f in schema:
        t = f.type
        ext = isinstance(t, pa.BaseExtensionType)
        out.append({"name": f.name, "type": render_type(t), "nullable": f.nullable,
                    "extension_name": t.extension_name if ext else None,
                    "extension_metadata": t.__arrow_ext_serialize__().decode() if ext else None})
    return out


def record(root: Path, features: dict, lengths: tuple[int, ...]) -> Path:
    """A LeRobot dataset at ``root`` written by LeRobot's own writer: ``case_values`` episodes."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    lr_features = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in features.items()}
    ds = LeRobotDataset.create("local/reference", FPS, lr_features, root=root, use_videos=True)
    for e, frames in enumerate(lengths):
        values = {k: case_values(k, ft, frames, e) for k, ft in features.items()}
        for t in range(frames):
            frame = {k: (v[t] if v.ndim > 1 else v[t : t + 1]) for k, v in values.items()}
            ds.add_frame({**frame, "task": TASK})
        ds.save_episode()
    ds.finalize()
    return root


def main(argv: list[str]) -> int:
    import datasets
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.utils import get_hf_features_from_features

    out = Path(argv[0]) if argv else Path(__file__).with_name("lerobot_v3_reference.json")
    with tempfile.TemporaryDirectory() as tmp:
        root = record(Path(tmp) / "schema", FEATURES, LENGTHS)
        info = json.loads((root / "meta/info.json").read_text())
        data = pq.read_schema(next(root.glob("data/*/*.parquet")))
        episodes = pq.read_table(next(root.glob("meta/episodes/*/*.parquet")))
        every = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()}
        hf = get_hf_features_from_features(every)
        cols = {k: case_values(k, every[k], LENGTHS[0], 0) for k in hf}
        alone = Path(tmp) / "datasets.parquet"
        pq.write_table(datasets.Dataset.from_dict(cols, features=hf, split="train").with_format("arrow")[:], alone)
        alone_schema = pq.read_schema(alone)

        root = record(Path(tmp) / "stats", STATS_FEATURES, STATS_LENGTHS)
        case_info = json.loads((root / "meta/info.json").read_text())
        case_episodes = pq.read_table(next(root.glob("meta/episodes/*/*.parquet")))
        case_stats = json.loads((root / "meta/stats.json").read_text())

    reference = {
        "generated_by": "tests/data/lerobot_reference.py",
        "versions": {"lerobot": _version("lerobot"), "datasets": datasets.__version__, "pyarrow": pa.__version__,
                     "numpy": np.__version__},
        "fps": FPS, "task": TASK, "lengths": list(LENGTHS),
        "features": {k: {"dtype": ft["dtype"], "shape": list(ft["shape"])} for k, ft in info["features"].items()},
        "data_schema": {"fields": _fields(data), "huggingface": data.metadata[b"huggingface"].decode()},
        "datasets_schema": {"fields": _fields(alone_schema),
                            "huggingface": alone_schema.metadata[b"huggingface"].decode()},
        "episode_columns": {c: render_type(episodes.schema.field(c).type) for c in episodes.column_names},
        "stats_case": {
            "lengths": list(STATS_LENGTHS),
            "features": {k: {"dtype": ft["dtype"], "shape": list(ft["shape"])}
                         for k, ft in case_info["features"].items()},
            "episodes": {c: case_episodes.column(c).to_pylist() for c in case_episodes.column_names
                         if c.startswith("stats/")},
            "stats": case_stats,
        },
    }
    out.write_text(_dump(reference) + "\n")
    print(f"wrote {out}")
    return 0


def _dump(obj, indent: int = 0) -> str:
    """JSON with one line per dict entry and every list on one line."""
    if not isinstance(obj, dict) or not obj:
        return json.dumps(obj)
    pad = " " * (indent + 1)
    items = [f"{pad}{json.dumps(k)}: {_dump(v, indent + 1)}" for k, v in obj.items()]
    return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
