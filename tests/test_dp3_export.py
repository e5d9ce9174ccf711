"""The DP3-readable training-set copy: zarr format 2 metadata as zarr 2.12 reads it, DP3's names and chunking."""
import json

import numpy as np
import pytest
import zarr

from tacit_pipeline.export.dp3 import DP3ExportConfig, export_dp3, main
from tests.policy_factories import tiny_policy_config, write_training_set


@pytest.fixture
def exported(tmp_path):
    src = write_training_set(tmp_path / "train.zarr", tiny_policy_config("tacit"), episode_lengths=(130, 95))
    return src, export_dp3(src, tmp_path / "dp3.zarr")


def test_layout_and_metadata_are_zarr_v2_with_dp3_storage(exported):
    _, out = exported
    assert json.loads((out / ".zgroup").read_text()) == {"zarr_format": 2}
    assert not (out / "zarr.json").exists()
    meta = json.loads((out / "data" / "point_cloud" / ".zarray").read_text())
    cfg = DP3ExportConfig()
    assert meta["zarr_format"] == 2 and meta["order"] == "C" and meta["dtype"] == "<f4"
    assert meta["shape"] == [225, 30, 3] and meta["chunks"] == [cfg.chunk_frames, 30, 3]
    assert meta["compressor"]["id"] == "blosc" and meta["compressor"]["cname"] == "zstd"
    assert (meta["compressor"]["clevel"], meta["compressor"]["shuffle"]) == (3, 1)
    ends = json.loads((out / "meta" / "episode_ends" / ".zarray").read_text())
    assert ends["dtype"] == "<i8" and ends["shape"] == [2]


def test_values_and_names(exported):
    src, out = exported
    a, b = zarr.open_group(str(src), mode="r"), zarr.open_group(str(out), mode="r", zarr_format=2)
    # DP3's names carry A1's cloud, the state and the action; the episode ends are exclusive cumulative ends
    assert np.array_equal(b["data/point_cloud"][...], a["data/dp3_point_cloud"][...])
    assert np.array_equal(b["data/state"][...], a["data/state"][...])
    assert np.array_equal(b["data/action"][...], a["data/action"][...])
    assert b["meta/episode_ends"][...].tolist() == [130, 225]
    # ours stay beside, renamed where DP3 would misread them
    assert np.array_equal(b["data/tacit_point_cloud"][...], a["data/point_cloud"][...])
    assert np.array_equal(b["data/tacit_mask"][...], a["data/tacit_mask"][...])
    assert "dp3_point_cloud" not in b["data"]
    assert b.attrs["task"] == "synthetic" and b.attrs["dp3_arrays"]["point_cloud"] == "data/dp3_point_cloud"


def test_bad_store_is_refused_and_leaves_the_old_copy(tmp_path, exported):
    _, out = exported
    before = sorted(p.name for p in out.rglob("*"))
    bad = tmp_path / "bad.zarr"
    g = zarr.open_group(str(bad), mode="w")
    g.create_array("data/state", shape=(5, 2), dtype="f4")
    g.create_array("data/action", shape=(5, 2), dtype="f4")
    g.create_array("data/dp3_point_cloud", shape=(5, 4, 3), dtype="f4")
    g.create_array("meta/episode_ends", shape=(1,), dtype="i8")[...] = [4]
    with pytest.raises(ValueError, match="episode_ends"):
        export_dp3(bad, out)
    with pytest.raises(ValueError, match="training set nothing.zarr"):
        export_dp3(tmp_path / "nothing.zarr", out)
    assert sorted(p.name for p in out.rglob("*")) == before


def test_cli(tmp_path, exported, capsys):
    src, _ = exported
    assert main([str(src), str(tmp_path / "cli.zarr")]) == 0
    assert "zarr format 2" in capsys.readouterr().out and (tmp_path / "cli.zarr" / ".zgroup").exists()
