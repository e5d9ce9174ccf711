"""A corpus of malformed episodes, built from one valid synthetic episode, driven through the
assets as ``make run`` runs them (raw_demonstrations + its blocking check, then labels) and
through ``ball/labels`` alone (with a stale manifest that still lists every store).

For each input: the one-line fault names the episode and the field, and the earlier label
store stays byte-identical (nothing bad reaches the labels).
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import dagster as dg
import numpy as np
import pytest
import zarr

from assets.definitions import defs
from assets.resources import TacitSettings
from tacit_pipeline.episodes.format import write_episode

from .factories import tree_digest
from .label_factories import make_episode, schedule

pytestmark = pytest.mark.slow  # materialises the raw and label assets over a corpus of broken episodes

T = 120  # three time chunks of 50, 50, 20 frames
GOOD = "good0"


def _base():
    return make_episode(schedule(T, 3, [(40, 80, 0, 30)]), episode_id=GOOD)


# ------------------------------------------------------------------ the corpus
# Each entry: (how to make it, the field its fault line must name). "ep" mutations act on a
# copy of the valid Episode before it is written; "store" mutations edit the written store.


def _ep(fn):
    return ("ep", fn)


def _store(fn):
    return ("store", fn)


def _set(attr, value):
    return _ep(lambda e: setattr(e, attr, value))


def _item(attr, index, value):
    return _ep(lambda e: getattr(e, attr).__setitem__(index, value))


def _attrs(**changes):
    def f(p: Path):
        g = zarr.open_group(str(p), mode="r+")
        for k, v in changes.items():
            if v is _DELETE:
                del g.attrs[k]
            else:
                g.attrs[k] = v

    return _store(f)


_DELETE = object()


def _rm(array):
    return _store(lambda p: shutil.rmtree(p / array))


def _chunk(array, key, action):
    def f(p: Path):
        c = p / array / key
        if action == "delete":
            c.unlink()
        elif action == "truncate":
            c.write_bytes(c.read_bytes()[: len(c.read_bytes()) // 2])
        elif action == "flip":
            b = bytearray(c.read_bytes())
            b[len(b) // 2] ^= 0xFF
            c.write_bytes(bytes(b))

    return _store(f)


def _retype(array, dtype):
    def f(p: Path):
        g = zarr.open_group(str(p), mode="r+")
        old = g[array]
        data, attrs = old[...], dict(old.attrs)
        del g[array]
        z = g.create_array(array, shape=data.shape, dtype=dtype, chunks=old.chunks)
        z[...] = data.astype(dtype)
        z.attrs.update(attrs)

    return _store(f)


def _rename_id(new_id):
    return _attrs(episode_id=new_id)


def _slice_time(n):
    def f(e):
        for attr in (
            "time",
            "depth",
            "rgb",
            "tactile_depth",
            "tactile_force",
            "tactile_valid",
            "fingertip_poses",
            "palm_pose",
            "state",
            "action",
        ):
            setattr(e, attr, getattr(e, attr)[:n].copy())

    return _ep(f)


def _reflect(attr, index=None):
    def f(e):
        a = getattr(e, attr)
        target = a if index is None else a[index]
        target[..., :3, 0] *= -1.0

    return _ep(f)


def _objects(e):
    e.objects = np.tile([0.5, 0.0, 0.035, 1, 0, 0, 0], (T, 1, 1))
    e.object_names = ["ball"]


CORPUS = {
    # --- attributes
    "fps_unknown": (_set("fps", 7.0), "attribute 'fps'"),
    "fps_vs_timestamps": (_set("fps", 30.0), "attribute 'fps'"),
    "arms_three": (_set("arms", 3), "attribute 'arms'"),
    "source_video": (_set("source", "video"), "attribute 'source'"),
    "placement_negative": (_set("placement", -1), "attribute 'placement'"),
    "task_other": (_set("task", "peg"), "attribute 'task'"),
    "fingertips_wrong": (_set("fingertips", [["thumb", "index", "middle", "pinky"]]), "attribute 'fingertips'"),
    "sensed_wrong": (_set("sensed", [["thumb", "index", "ring"]]), "attribute 'sensed'"),
    "robot_with_truth": (_ep(lambda e: (_objects(e), setattr(e, "source", "robot"))), "array 'truth/objects'"),
    "no_format": (_attrs(format=_DELETE), "attribute 'format'"),
    "wrong_format": (_attrs(format="hdf5-episode"), "attribute 'format'"),
    "version_future": (_attrs(format_version=99), "attribute 'format_version'"),
    "no_task": (_attrs(task=_DELETE), "attribute 'task'"),
    "no_fps": (_attrs(fps=_DELETE), "attribute 'fps'"),
    "fps_string": (_attrs(fps="20"), "attribute 'fps'"),
    "no_placement": (_attrs(placement=_DELETE), "attribute 'placement'"),
    "id_differs_from_store": (_rename_id("somebody_else"), "attribute 'episode_id'"),
    "id_path_escape": (_rename_id("../../etc/evil"), "attribute 'episode_id'"),
    "id_duplicate": (_rename_id(GOOD), "attribute 'episode_id'"),
    "no_manifest": (_attrs(chunk_manifest=_DELETE), "attribute 'chunk_manifest'"),
    "manifest_garbage": (_attrs(chunk_manifest="all fine"), "attribute 'chunk_manifest'"),
    "depth_scale_zero": (_set("depth_scale", 0.0), "'depth_scale'"),
    "depth_scale_metres": (_set("depth_scale", 1.0), "'depth_scale'"),
    # --- structure
    "missing_time": (_rm("time"), "array 'time'"),
    "missing_depth": (_rm("camera/depth"), "array 'camera/depth'"),
    "missing_force": (_rm("tactile/force"), "array 'tactile/force'"),
    "missing_state": (_rm("robot/state"), "array 'robot/state'"),
    "missing_extrinsic": (_rm("camera/extrinsic"), "array 'camera/extrinsic'"),
    "depth_float": (_retype("camera/depth", "float32"), "array 'camera/depth'"),
    "tactile_grid_16x16": (_set("tactile_depth", np.full((T, 3, 16, 16), 0.009, np.float32)), "array 'tactile/depth'"),
    "state_short": (_ep(lambda e: setattr(e, "state", e.state[:-1].copy())), "array 'robot/state'"),
    "one_frame": (_slice_time(1), "array 'time'"),
    "rgb_no_channels": (_ep(lambda e: setattr(e, "rgb", e.rgb[..., 0].copy())), "array 'camera/rgb'"),
    "three_fingertips": (
        _ep(lambda e: setattr(e, "fingertip_poses", e.fingertip_poses[:, :3].copy())),
        "array 'robot/fingertip_poses'",
    ),
    # --- values
    "nan_time": (_item("time", 7, np.nan), "array 'time'"),
    "time_backwards": (_ep(lambda e: e.time.__setitem__(5, e.time[4])), "array 'time'"),
    "nan_tactile_depth": (_item("tactile_depth", (50, 0, 3, 3), np.nan), "array 'tactile/depth'"),
    "inf_force": (_item("tactile_force", (60, 1, 0, 0), np.inf), "array 'tactile/force'"),
    "negative_force": (_item("tactile_force", (60, 1, 0, 0), -0.3), "array 'tactile/force'"),
    "gel_sign_flipped": (_ep(lambda e: setattr(e, "tactile_depth", -e.tactile_depth)), "array 'tactile/depth'"),
    "gel_in_millimetres": (_ep(lambda e: setattr(e, "tactile_depth", e.tactile_depth * 1000)), "array 'tactile/depth'"),
    "nan_state": (_item("state", (10, 2), np.nan), "array 'robot/state'"),
    "inf_action": (_item("action", (100, 0), -np.inf), "array 'robot/action'"),
    "nan_fingertip_pose": (_item("fingertip_poses", (70, 0, 0, 3), np.nan), "array 'robot/fingertip_poses'"),
    "nan_palm_pose": (_item("palm_pose", (3, 0, 1, 1), np.nan), "array 'robot/palm_pose'"),
    "nan_extrinsic": (_item("extrinsic", (0, 3), np.nan), "array 'camera/extrinsic'"),
    "nan_intrinsics": (_item("intrinsics", (0, 0), np.nan), "array 'camera/intrinsics'"),
    "nan_taxels": (_item("taxel_positions", (0, 0, 0), np.nan), "array 'tactile/taxel_positions'"),
    "extrinsic_reflected": (_reflect("extrinsic"), "array 'camera/extrinsic'"),
    "mount_reflected": (_reflect("sensor_to_fingertip", 0), "array 'tactile/sensor_to_fingertip'"),
    "mount_scaled": (
        _ep(lambda e: e.sensor_to_fingertip[1, :3, :3].__imul__(2.0)),
        "array 'tactile/sensor_to_fingertip'",
    ),
    "mount_far": (_item("sensor_to_fingertip", (2, 0, 3), 5.0), "array 'tactile/sensor_to_fingertip'"),
    "fingertip_reflected": (
        _ep(lambda e: e.fingertip_poses[30:40, 1, :3, 1].__imul__(-1.0)),
        "array 'robot/fingertip_poses'",
    ),
    "fingertip_far": (_item("fingertip_poses", (20, 2, 1, 3), 100.0), "array 'robot/fingertip_poses'"),
    "palm_bottom_row": (_item("palm_pose", (9, 0, 3, 0), 0.5), "array 'robot/palm_pose'"),
    "focal_negative": (_item("intrinsics", (0, 0), -60.0), "array 'camera/intrinsics'"),
    "focal_zero": (_item("intrinsics", (1, 1), 0.0), "array 'camera/intrinsics'"),
    "principal_point_outside": (_item("intrinsics", (0, 2), 500.0), "array 'camera/intrinsics'"),
    "intrinsics_skew": (_item("intrinsics", (0, 1), 3.0), "array 'camera/intrinsics'"),
    "depth_in_metres": (
        _ep(lambda e: setattr(e, "depth", np.round(e.depth / 1000.0).astype(np.uint16))),
        "array 'camera/depth'",
    ),
    "depth_too_far": (
        _ep(lambda e: setattr(e, "depth", (e.depth.astype(np.int64) * 100).astype(np.uint16))),
        "array 'camera/depth'",
    ),
    "taxels_in_millimetres": (
        _ep(lambda e: setattr(e, "taxel_positions", e.taxel_positions * 1000)),
        "array 'tactile/taxel_positions'",
    ),
    # --- integrity: lost, truncated and modified chunks, lost metadata, not a store
    "chunk_deleted_camera": (
        _chunk("camera/depth", "c/1/0/0", "delete"),
        "array 'camera/depth': chunk c/1/0/0 (frames 50-99) missing",
    ),
    "chunk_truncated_camera": (
        _chunk("camera/depth", "c/2/0/0", "truncate"),
        "array 'camera/depth': chunk c/2/0/0 (frames 100-119) truncated",
    ),
    "chunk_deleted_rgb": (
        _chunk("camera/rgb", "c/0/0/0/0", "delete"),
        "array 'camera/rgb': chunk c/0/0/0/0 (frames 0-49) missing",
    ),
    "chunk_deleted_tactile": (
        _chunk("tactile/depth", "c/1/0/0/0", "delete"),
        "array 'tactile/depth': chunk c/1/0/0/0 (frames 50-99) missing",
    ),
    "chunk_truncated_tactile": (
        _chunk("tactile/depth", "c/0/0/0/0", "truncate"),
        "array 'tactile/depth': chunk c/0/0/0/0 (frames 0-49) truncated",
    ),
    "chunk_deleted_valid": (
        _chunk("tactile/valid", "c/2/0", "delete"),
        "array 'tactile/valid': chunk c/2/0 (frames 100-119) missing",
    ),
    "chunk_flipped_force": (
        _chunk("tactile/force", "c/1/0/0/0", "flip"),
        "array 'tactile/force': chunk c/1/0/0/0 (frames 50-99) modified",
    ),
    "chunk_deleted_state": (
        _chunk("robot/state", "c/1/0", "delete"),
        "array 'robot/state': chunk c/1/0 (frames 50-99) missing",
    ),
    "chunk_truncated_state": (
        _chunk("robot/state", "c/0/0", "truncate"),
        "array 'robot/state': chunk c/0/0 (frames 0-49) truncated",
    ),
    "chunk_deleted_pose": (
        _chunk("robot/fingertip_poses", "c/2/0/0/0", "delete"),
        "array 'robot/fingertip_poses': chunk c/2/0/0/0 (frames 100-119) missing",
    ),
    "array_metadata_lost": (_store(lambda p: (p / "robot/action/zarr.json").unlink()), "array 'robot/action'"),
    "root_metadata_lost": (_store(lambda p: (p / "zarr.json").unlink()), "store"),
    # --- content the format allows but the label chain cannot use
    "no_depth_returns": (_ep(lambda e: e.depth.__setitem__(slice(None), 0)), "empty"),
}
LABEL_CHAIN_LAYER = {"no_depth_returns"}  # caught by the label chain, not the validator
NOT_A_STORE = {"empty_directory": "store", "plain_file": "store"}  # directory entries that are no store


def _build(root: Path) -> list[str]:
    """Write the valid episode and every corpus input into ``root``; returns the input ids."""
    base = _base()
    write_episode(root, base)
    for case, ((kind, fn), _field) in CORPUS.items():
        if kind == "ep":
            ep = copy.deepcopy(base)
            ep.episode_id = case
            fn(ep)
            write_episode(root, ep)
        else:
            ep = copy.deepcopy(base)
            ep.episode_id = case
            fn(write_episode(root, ep))
    (root / "empty_directory.zarr").mkdir()
    (root / "plain_file.zarr").write_text("not a zarr store")
    return list(CORPUS) + list(NOT_A_STORE)


def _settings(data: Path, recorded: Path, **kw) -> TacitSettings:
    return TacitSettings(
        root=str(data),
        recorded_dirs={"ball": str(recorded)},
        crop_min=[-1.0, -1.0, -0.1],
        crop_max=[1.5, 1.0, 1.5],
        **kw,
    )


def _materialize(settings: TacitSettings, names: list[str]):
    assets = [a for a in defs.assets if any(k.path[0] == "ball" and k.path[1] in names for k in a.keys)]
    checks = [
        c for c in defs.asset_checks if any(k.asset_key.path in [["ball", n] for n in names] for k in c.check_keys)
    ]
    return dg.materialize(
        [*assets, *checks],
        resources={"settings": settings},
        raise_on_error=False,
        instance=dg.DagsterInstance.ephemeral(),
        selection=[dg.AssetKey(["ball", n]) for n in names],
    )




def _failures(result) -> list[str]:
    out = []
    for e in result.all_events:
        if e.event_type_value == "STEP_FAILURE":
            err = e.event_specific_data.error
            while err is not None:
                out.append(err.message.strip().removeprefix("dagster._core.definitions.events.Failure: "))
                err = err.cause
    return out


def _failure_line(result, marker: str) -> str:
    """The line of a step failure (or its cause) that starts with ``marker``, from the marker on."""
    for m in _failures(result):
        for line in m.splitlines():
            if marker in line:
                return line[line.index(marker) :]
    raise AssertionError(f"no failure line with {marker!r} in {_failures(result)}")


def _checks(result) -> dict:
    return {
        e.asset_check_evaluation_data.check_name: e.asset_check_evaluation_data
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
    }


def _expected(case: str) -> str:
    return CORPUS[case][1] if case in CORPUS else NOT_A_STORE[case]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    base = tmp_path_factory.mktemp("corpus")
    clean, hostile, data = base / "clean", base / "hostile", base / "data"
    write_episode(clean, _base())
    cases = _build(hostile)
    assert len(cases) >= 60
    # the earlier, good run: raw + check + labels on the valid episode alone
    first = _materialize(_settings(data, clean), ["raw_demonstrations", "labels"])
    assert first.success, _failures(first)
    labels = data / "ball" / "labels.zarr"
    return dict(cases=cases, clean=clean, hostile=hostile, data=data, labels=labels, digest=tree_digest(labels))


def _lines_of(text: str, case: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith((f"episode {case}:", f"episode {case},"))]


def test_make_run_order_blocks_every_input_naming_episode_and_field(corpus):
    """raw_demonstrations + its blocking check, then labels, as `make run` runs stage 1 and 2."""
    result = _materialize(_settings(corpus["data"], corpus["hostile"]), ["raw_demonstrations", "labels"])
    assert not result.success
    check = _checks(result)["episodes_valid"]
    assert not check.passed
    for case in corpus["cases"]:
        if case in LABEL_CHAIN_LAYER:
            assert not _lines_of(check.description, case), case  # a valid format: the label chain judges it
            continue
        lines = _lines_of(check.description, case)
        assert lines and any(_expected(case) in line and "expected" in line for line in lines), (case, lines)
    assert not _lines_of(check.description, GOOD)
    assert check.metadata["rejected_episodes"].value == len(corpus["cases"]) - len(LABEL_CHAIN_LAYER)
    # the step failure itself is one line naming an episode and its field
    failure = _failure_line(result, "task ball: validation:")
    assert "episode arms_three: attribute 'arms': expected 1 or 2, got 3" in failure
    # the manifest lists only the episodes that passed; labels never ran
    manifest = json.loads((corpus["data"] / "ball" / "raw_manifest.json").read_text())
    assert sorted(Path(p).name for p in manifest["episodes"]) == sorted(
        [f"{GOOD}.zarr"] + [f"{c}.zarr" for c in LABEL_CHAIN_LAYER]
    )
    assert tree_digest(corpus["labels"]) == corpus["digest"]


def _stale_manifest(corpus) -> None:
    """A manifest written before the stores went bad: it lists every store of the directory."""
    stores = sorted(str(p.resolve()) for p in corpus["hostile"].glob("*.zarr"))
    (corpus["data"] / "ball" / "raw_manifest.json").write_text(json.dumps({"task": "ball", "episodes": stores}))


def test_labels_alone_validates_what_it_reads_and_keeps_the_earlier_store(corpus):
    _stale_manifest(corpus)
    result = _materialize(_settings(corpus["data"], corpus["hostile"]), ["labels"])
    assert not result.success
    msg = _failure_line(result, "task ball: validation:")
    n_rejected = len(corpus["cases"]) - len(LABEL_CHAIN_LAYER)
    assert f"{n_rejected} of {n_rejected + 1 + len(LABEL_CHAIN_LAYER)} episodes rejected" in msg
    first_case = msg.split("rejected: ", 1)[1].split(":", 1)[0].removeprefix("episode ")
    assert first_case in corpus["cases"] and _expected(first_case).split(":")[0] in msg
    assert tree_digest(corpus["labels"]) == corpus["digest"]


def test_labels_alone_with_skip_lists_every_input_and_rewrites_the_same_store(corpus):
    _stale_manifest(corpus)
    result = _materialize(_settings(corpus["data"], corpus["hostile"], skip_bad_episodes=True), ["labels"])
    assert result.success, _failures(result)
    check = _checks(result)["no_bad_episodes"]
    assert not check.passed
    for case in corpus["cases"]:
        lines = _lines_of(check.description, case)
        assert lines and any(_expected(case) in line for line in lines), (case, lines)
        assert all("\n" not in line for line in lines)
        assert f"episode {case}" in check.metadata["list"].value
    # only the valid episode was labelled: the store is byte-identical to the earlier one
    assert tree_digest(corpus["labels"]) == corpus["digest"]
