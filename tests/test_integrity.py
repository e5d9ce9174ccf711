"""Crash safety and integrity of the stores: a crash between the two renames of a
swap is recovered, orphaned temporaries are removed, label stores and training sets refuse a
lost chunk naming the array and frames, old episodes are read with a warning, a killed run
is marked failed by run monitoring, and any per-episode failure of the label chain is named."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import dagster as dg
import numpy as np
import pytest
import zarr

from assets.definitions import defs
from assets.instance import write_instance_yaml
from assets.resources import TacitSettings
from tacit_pipeline.common.atomic import atomic_dir_write, atomic_write_bytes
from tacit_pipeline.episodes.format import read_episode, write_episode
from tacit_pipeline.episodes.validate import check_episode
from tacit_pipeline.labels.training_set import read_labels_store, write_training_set

from .factories import tiny_episode, tree_digest
from .label_factories import make_episode, schedule

ROOT = Path(__file__).resolve().parents[1]




def _settings(tmp_path, **kw) -> TacitSettings:
    return TacitSettings(
        root=str(tmp_path / "data"),
        recorded_dirs={"ball": str(tmp_path / "rec")},
        crop_min=[-1.0, -1.0, -0.1],
        crop_max=[1.5, 1.0, 1.5],
        **kw,
    )


def _materialize(settings, names):
    keys = [dg.AssetKey(["ball", n]) for n in names]
    assets = [a for a in defs.assets if any(k in keys for k in a.keys)]
    checks = [c for c in defs.asset_checks if any(k.asset_key in keys for k in c.check_keys)]
    return dg.materialize(
        [*assets, *checks],
        resources={"settings": settings},
        raise_on_error=False,
        instance=dg.DagsterInstance.ephemeral(),
        selection=keys,
    )


@pytest.fixture
def labelled(tmp_path):
    """A recorded directory of two episodes and a first, whole label store."""
    for i, runs in enumerate(([(40, 80, 0, 30)], [(20, 70, 1, 25)])):
        write_episode(tmp_path / "rec", make_episode(schedule(120, 3, runs), episode_id=f"ep{i}"))
    settings = _settings(tmp_path)
    assert _materialize(settings, ["raw_demonstrations", "labels"]).success
    return settings, tmp_path / "data" / "ball" / "labels.zarr"


CRASH = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    import dagster as dg
    import tacit_pipeline.common.atomic as atomic
    from assets.definitions import defs
    from assets.resources import TacitSettings

    real = os.replace
    def crash_between_renames(src, dst):
        # the second rename of the swap: the new store onto the target, after the old one moved aside
        if Path(dst).name == "labels.zarr" and Path(src).name.startswith(".labels.zarr.tmp-"):
            os._exit(137)  # as kill -9: no finally, no cleanup
        return real(src, dst)
    atomic.os.replace = crash_between_renames
    root, rec = sys.argv[1], sys.argv[2]
    settings = TacitSettings(root=root, recorded_dirs={"ball": rec}, crop_min=[-1.0, -1.0, -0.1],
                             crop_max=[1.5, 1.0, 1.5])
    key = dg.AssetKey(["ball", "labels"])
    dg.materialize([a for a in defs.assets if key in a.keys], resources={"settings": settings},
                   instance=dg.DagsterInstance.ephemeral(), selection=[key])
    sys.exit(3)  # not reached
""")


@pytest.mark.slow
def test_crash_between_the_two_renames_is_recovered_whole(tmp_path, labelled):
    settings, labels = labelled
    before = tree_digest(labels)
    proc = subprocess.run(
        [sys.executable, "-c", CRASH, settings.root, str(tmp_path / "rec")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 137, proc.stderr[-2000:]
    task_dir = labels.parent
    assert not labels.exists()  # the window: the old store moved aside, the new one not yet in place
    assert [p.name for p in task_dir.glob(".labels.zarr.old-*")] and list(task_dir.glob(".labels.zarr.tmp-*"))
    # a reader finds a whole store: the earlier one is put back
    assert [lb.episode_id for lb in read_labels_store(labels)] == ["ep0", "ep1"]
    assert tree_digest(labels) == before
    assert list(task_dir.glob(".labels.zarr.tmp-*"))  # the dead writer's temporary is still there ...
    assert _materialize(settings, ["labels"]).success  # ... until the next run, which writes a whole store
    assert tree_digest(labels) == before
    assert not list(task_dir.glob(".labels.zarr.tmp-*")) and not list(task_dir.glob(".labels.zarr.old-*"))


def test_orphaned_temporaries_are_cleaned_at_the_next_write(tmp_path):
    target = tmp_path / "store.zarr"

    def write(tmp: Path) -> None:
        zarr.open_group(str(tmp), mode="w", zarr_format=3).attrs["n"] = 1

    atomic_dir_write(target, write)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)  # a process that has exited
    orphans = [
        tmp_path / f".store.zarr.tmp-{dead_pid}-deadbeef",
        tmp_path / ".store.zarr.old-0badf00d",
        tmp_path / ".store.zarr.tmp-cafe0001",
    ]  # the old naming scheme (no pid) is orphaned too
    for p in orphans:
        (p / "c").mkdir(parents=True)
        (p / "c" / "0").write_bytes(b"half")
    live = tmp_path / f".store.zarr.tmp-{os.getppid()}-a11ve000"  # a live writer's (our parent is alive)
    live.mkdir()
    file_orphan = tmp_path / f".report.tmp-{dead_pid}-deadbeef.json"
    file_orphan.write_text("{")
    atomic_dir_write(target, write)
    atomic_write_bytes(tmp_path / "report.json", b"{}")
    assert not any(p.exists() for p in orphans) and not file_orphan.exists()
    assert live.exists()  # never removed while its writer runs
    assert zarr.open_group(str(target), mode="r").attrs["n"] == 1


def test_writes_fsync_files_and_directories_before_the_rename(tmp_path, monkeypatch):
    import tacit_pipeline.common.atomic as atomic

    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(
        atomic.os, "fsync", lambda fd: (events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}"))), real_fsync(fd))[1]
    )
    monkeypatch.setattr(atomic.os, "replace", lambda a, b: (events.append(("replace", str(a))), real_replace(a, b))[1])
    write_episode(tmp_path, tiny_episode("fs"))
    published = next(
        i for i, e in enumerate(events) if e[0] == "replace" and Path(e[1]).name.startswith(".fs.zarr.tmp-")
    )
    tmp = events[published][1]
    synced = {path for kind, path in events[:published] if kind == "fsync"}
    files = [str(p).replace(str(tmp_path / "fs.zarr"), tmp) for p in (tmp_path / "fs.zarr").rglob("*")]
    assert files and all(f in synced for f in files)  # every file and directory of the store
    assert ("fsync", str(tmp_path)) in events[published:]  # and the parent after the rename


@pytest.mark.slow
def test_label_store_and_training_set_refuse_a_lost_chunk(tmp_path, labelled):
    settings, labels = labelled
    lbs = read_labels_store(labels)
    ts = write_training_set(tmp_path / "train.zarr", lbs)
    (labels / "ep1" / "tacit_target" / "c" / "0" / "1" / "0").unlink()  # hand 0, frames 100-119
    with pytest.raises(
        ValueError, match=r"label store .*: array 'ep1/tacit_target': chunk c/0/1/0 \(frames 100-119\) missing"
    ):
        read_labels_store(labels)
    chunk = ts / "data" / "state" / "c" / "1" / "0"  # frames 100-199 of the concatenated set
    chunk.write_bytes(chunk.read_bytes()[:5])
    from policies.dataset import load_training_set

    from .policy_factories import tiny_policy_config

    with pytest.raises(ValueError, match=r"array 'data/state': chunk c/1/0 \(frames 100-199\) truncated"):
        load_training_set(ts, tiny_policy_config("a1_dp3"))


def test_version_1_episodes_are_read_with_a_warning_and_unknown_versions_refused(tmp_path):
    p = write_episode(tmp_path, tiny_episode("old"))
    g = zarr.open_group(str(p), mode="r+")
    g.attrs["format_version"] = 1
    del g.attrs["chunk_manifest"]
    rep = check_episode(p)
    assert rep.ok and len(rep.warnings) == 1 and "episode old: attribute 'format_version'" in rep.warnings[0]
    assert read_episode(p).n_frames == 60
    g.attrs["format_version"] = 7
    with pytest.raises(ValueError, match=r"^episode old: attribute 'format_version': expected one of \(1, 2\)"):
        read_episode(p)


def test_instance_config_turns_run_monitoring_on(tmp_path):
    write_instance_yaml(tmp_path / "home" / "dagster.yaml")
    instance = dg.DagsterInstance.from_config(str(tmp_path / "home"))
    assert instance.run_monitoring_enabled
    assert instance.run_monitoring_settings["max_resume_run_attempts"] == 0


@pytest.mark.slow
def test_any_label_chain_exception_is_named_and_skipped(tmp_path, labelled, monkeypatch):
    import assets.episodes as labels_module  # the label chain of one episode, as the labels asset calls it

    settings, labels = labelled
    before = tree_digest(labels)
    real = labels_module.episode_labels

    def broken(ep, cfg):
        if ep.episode_id == "ep1":
            return {}["no such key"]  # an internal error of one episode, not a ValueError
        return real(ep, cfg)

    monkeypatch.setattr(labels_module, "episode_labels", broken)
    failed = _materialize(settings, ["labels"])
    assert not failed.success and tree_digest(labels) == before
    skipped = _materialize(TacitSettings(**{**settings.__dict__, "skip_bad_episodes": True}), ["labels"])
    assert skipped.success
    check = next(
        e.asset_check_evaluation_data for e in skipped.all_events if e.event_type_value == "ASSET_CHECK_EVALUATION"
    )
    assert not check.passed
    assert "episode ep1: label chain: expected labels, got KeyError: 'no such key'" in check.description
    assert [lb.episode_id for lb in read_labels_store(labels)] == ["ep0"]


@pytest.mark.slow
def test_episode_without_supervision_is_a_warning_naming_it(tmp_path):
    write_episode(tmp_path / "rec", make_episode(schedule(120, 3, [(40, 80, 0, 30)]), episode_id="touch"))
    write_episode(tmp_path / "rec", make_episode(np.zeros((120, 3), dtype=np.int64), episode_id="quiet"))
    result = _materialize(_settings(tmp_path), ["raw_demonstrations", "labels"])
    assert result.success
    check = next(
        e.asset_check_evaluation_data
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
        and e.asset_check_evaluation_data.check_name == "no_bad_episodes"
    )
    assert check.passed and "episode quiet: no supervised frame" in check.description
    assert "touch" not in check.description


def test_store_digest_follows_content_not_location(tmp_path):
    """The fingerprint a label partition records: equal for a byte-identical copy, different
    when an attribute or (for a store without a chunk manifest) a chunk's bytes change."""
    import shutil

    from tacit_pipeline.common.integrity import store_digest

    a = write_episode(tmp_path / "a", tiny_episode("ep0"))
    b = tmp_path / "b" / a.name
    shutil.copytree(a, b)
    assert store_digest(a) == store_digest(b)
    zarr.open_group(str(b), mode="r+").attrs["placement"] = 4
    assert store_digest(a) != store_digest(b)
    plain = tmp_path / "plain.zarr"  # no manifest: every byte counts
    g = zarr.open_group(str(plain), mode="w", zarr_format=3)
    g.create_array("x", data=np.arange(10))
    before = store_digest(plain)
    g["x"][3] = 99
    assert store_digest(plain) != before


@pytest.mark.slow
def test_an_episode_store_is_byte_identical_under_any_hash_seed(tmp_path):
    # TIME_ARRAYS is a set: its iteration order follows PYTHONHASHSEED, and the chunk manifest in the store's
    # root attributes (part of the store's digest) must not
    script = ("import sys; from tests.factories import tiny_episode; "
              "from tacit_pipeline.episodes.format import write_episode; write_episode(sys.argv[1], tiny_episode())")
    texts = []
    for seed in ("1", "2", "3"):
        out = tmp_path / f"seed{seed}"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        subprocess.run([sys.executable, "-c", script, str(out)], check=True, env=env, cwd=Path(__file__).parents[1])
        texts.append([(p.relative_to(out).as_posix(), p.read_bytes()) for p in sorted(out.rglob("zarr.json"))])
    assert texts[0] and texts[0] == texts[1] == texts[2]
