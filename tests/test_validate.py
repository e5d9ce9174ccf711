"""The validator answers each kind of malformed episode with one line naming episode, array and expectation."""
from __future__ import annotations

import numpy as np
import pytest
import zarr

from tacit_pipeline.episodes.format import read_episode, write_episode
from tacit_pipeline.episodes.validate import main, validate_episode

from .factories import tiny_episode


def test_valid_episode_round_trips(tmp_path):
    ep = tiny_episode()
    p = write_episode(tmp_path, ep)
    assert validate_episode(p) == []
    back = read_episode(p)
    np.testing.assert_array_equal(back.depth, ep.depth)
    np.testing.assert_array_equal(back.objects, ep.objects)
    assert back.object_names == ["ball", "basket"] and back.placement == 2 and back.depth_scale == 0.001
    # readable with plain zarr, chunked along time in blocks of >= 50 frames
    g = zarr.open_group(str(p), mode="r")
    assert g.attrs["format"] == "tacit-episode" and g["camera/depth"].chunks[0] == 50


def test_bimanual_and_robot_episodes_are_valid(tmp_path):
    assert validate_episode(write_episode(tmp_path, tiny_episode("bi", arms=2))) == []
    assert validate_episode(write_episode(tmp_path, tiny_episode("rob", source="robot"))) == []


CASES = {
    "nan_state": (lambda e: e.state.__setitem__((3, 1), np.nan), "robot/state", "finite"),
    "time_not_increasing": (lambda e: e.time.__setitem__(5, e.time[4]), "time", "strictly increasing"),
    "bad_rotation": (lambda e: e.fingertip_poses.__setitem__((2, 1, 0, 0), 2.0), "robot/fingertip_poses",
                     "proper rotations"),
    "reflection_extrinsic": (lambda e: e.extrinsic.__setitem__((0, 0), -1.0), "camera/extrinsic", "proper rotations"),
    "bad_bottom_row": (lambda e: e.palm_pose.__setitem__((0, 0, 3, 0), 0.5), "robot/palm_pose", "bottom row"),
    "negative_gel_depth": (lambda e: e.tactile_depth.__setitem__((1, 0, 0, 0), -0.001), "tactile/depth",
                           "non-negative"),
    "negative_force": (lambda e: e.tactile_force.__setitem__((1, 0, 0, 0), -1.0), "tactile/force", "non-negative"),
    "bad_intrinsics": (lambda e: e.intrinsics.__setitem__((0, 0), -3.0), "camera/intrinsics", "pinhole"),
    "bad_quaternion": (lambda e: e.objects.__setitem__((0, 0, 3), 3.0), "truth/objects", "unit quaternions"),
    "bad_fps": (lambda e: setattr(e, "fps", 7.0), "'fps'", "one of"),
    "bad_source": (lambda e: setattr(e, "source", "video"), "'source'", "one of"),
    "bad_arms": (lambda e: setattr(e, "arms", 3), "'arms'", "1 or 2"),
    "bad_depth_scale": (lambda e: setattr(e, "depth_scale", 0.0), "depth_scale", "metres per unit"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_values(tmp_path, case):
    mutate, field, expected = CASES[case]
    ep = tiny_episode(f"bad_{case}")
    mutate(ep)
    faults = validate_episode(write_episode(tmp_path, ep))
    assert faults, case
    assert any(field in f and expected in f and f"episode bad_{case}:" in f for f in faults), faults
    assert all("\n" not in f for f in faults)


def _store(tmp_path, name="ep"):
    return write_episode(tmp_path, tiny_episode(name))


def test_wrong_dtype(tmp_path):
    p = _store(tmp_path, "dt")
    g = zarr.open_group(str(p), mode="a")
    del g["camera/depth"]
    g.create_array("camera/depth", shape=(60, 6, 8), dtype="float32", chunks=(50, 6, 8))
    g["camera/depth"].attrs["depth_scale"] = 0.001
    faults = validate_episode(p)
    assert any("'camera/depth'" in f and "dtype uint16" in f for f in faults), faults


def test_wrong_shape_and_missing_array(tmp_path):
    p = _store(tmp_path, "sh")
    g = zarr.open_group(str(p), mode="a")
    del g["tactile/depth"]
    g.create_array("tactile/depth", shape=(60, 3, 16, 16), dtype="float32", chunks=(50, 3, 16, 16))
    del g["robot/action"]
    faults = validate_episode(p)
    assert any("'tactile/depth'" in f and "expected shape (60, 3, 20, 15)" in f for f in faults), faults
    assert any("'robot/action'" in f and "missing" in f for f in faults), faults


def test_missing_attribute_and_wrong_format(tmp_path):
    p = _store(tmp_path, "at")
    g = zarr.open_group(str(p), mode="a")
    del g.attrs["placement"]
    g.attrs["format_version"] = 99
    faults = validate_episode(p)
    assert any("'placement'" in f and "missing" in f for f in faults)
    assert any("'format_version'" in f and "expected one of (1, 2)" in f for f in faults)


def test_not_a_store(tmp_path):
    (tmp_path / "junk.zarr").mkdir()
    faults = validate_episode(tmp_path / "junk.zarr")
    assert len(faults) == 1 and "episode junk:" in faults[0]


def test_truth_in_robot_episode_is_rejected(tmp_path):
    ep = tiny_episode("leak")
    ep.source = "robot"
    faults = validate_episode(write_episode(tmp_path, ep))
    assert any("'truth/objects'" in f and "only in simulator" in f for f in faults)


def test_cli_exit_codes(tmp_path, capsys):
    write_episode(tmp_path / "good", tiny_episode("a"))
    assert main([str(tmp_path / "good")]) == 0
    bad = tiny_episode("b")
    bad.time[3] = 0.0
    write_episode(tmp_path / "bad", bad)
    assert main([str(tmp_path / "bad")]) == 1
    assert "episode b: array 'time'" in capsys.readouterr().out


def test_rewrite_is_atomic_and_keeps_old_on_failure(tmp_path):
    ep = tiny_episode("keep")
    p = write_episode(tmp_path, ep)
    broken = tiny_episode("keep")
    broken.state = "not an array"  # fails inside the write
    with pytest.raises(ValueError):
        write_episode(tmp_path, broken)
    assert validate_episode(p) == []
    assert [q.name for q in tmp_path.iterdir()] == ["keep.zarr"]
