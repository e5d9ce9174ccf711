"""Bad input through the Dagster assets: a one-line error naming the episode and the cause,
earlier outputs untouched; with skip_bad_episodes the bad ones are listed by a failing check."""
from __future__ import annotations

import dagster as dg
import numpy as np
import pytest

from assets.definitions import defs
from assets.resources import TacitSettings
from tacit_pipeline.episodes.format import write_episode

from .factories import tree_digest
from .label_factories import make_episode, schedule

pytestmark = pytest.mark.slow  # every test materialises the raw and label assets in process

SELECTION = [dg.AssetKey(["ball", a]) for a in ("raw_demonstrations", "labels", "label_coverage")]


def _settings(tmp_path, recorded, **kw) -> TacitSettings:
    # the synthetic scene sits around the world origin: a box that keeps it
    return TacitSettings(root=str(tmp_path / "data"), recorded_dirs={"ball": str(recorded)},
                         crop_min=[-1.0, -1.0, -0.1], crop_max=[1.5, 1.0, 1.5], **kw)


def _run(settings):
    job = dg.define_asset_job("bad_input", selection=SELECTION)
    d = dg.Definitions(assets=defs.assets, asset_checks=defs.asset_checks, jobs=[job],
                       resources={"settings": settings})
    return d.resolve_job_def("bad_input").execute_in_process(instance=dg.DagsterInstance.ephemeral(),
                                                             raise_on_error=False)




def _good(i: int):
    return make_episode(schedule(200, 3, [(60, 120, 0, 30)]), episode_id=f"good{i}")


def _failure_messages(result) -> list[str]:
    """The messages of every step failure and of their causes (the user-code exception)."""
    out = []
    for e in result.all_events:
        if e.event_type_value == "STEP_FAILURE":
            err = e.event_specific_data.error
            while err is not None:
                out.append(err.message.strip())
                err = err.cause
    return out


def test_empty_cloud_fails_naming_the_episode_and_keeps_earlier_labels(tmp_path):
    rec = tmp_path / "recorded"
    for i in range(2):
        write_episode(rec, _good(i))
    settings = _settings(tmp_path, rec)
    assert _run(settings).success
    labels = tmp_path / "data" / "ball" / "labels.zarr"
    before = tree_digest(labels)

    bad = _good(9)
    bad.episode_id = "bad_empty"
    bad.depth[:] = 0  # no returns at all: the cloud is empty after cropping
    write_episode(rec, bad)
    result = _run(settings)
    assert not result.success
    msgs = _failure_messages(result)
    assert any("episode bad_empty" in m and "empty" in m and "\n" not in m for m in msgs), msgs
    assert tree_digest(labels) == before  # the earlier label store is untouched


def test_skip_bad_episodes_lists_them_in_a_failing_check(tmp_path):
    rec = tmp_path / "recorded"
    write_episode(rec, _good(0))
    bad = _good(1)
    bad.episode_id = "bad_empty"
    bad.depth[:] = 0
    write_episode(rec, bad)
    result = _run(_settings(tmp_path, rec, skip_bad_episodes=True))
    checks = {e.asset_check_evaluation_data.check_name: e.asset_check_evaluation_data
              for e in result.all_events if e.event_type_value == "ASSET_CHECK_EVALUATION"}
    assert checks["episodes_valid"].passed  # the format is fine, the content is not
    assert not checks["no_bad_episodes"].passed
    assert "bad_empty" in checks["no_bad_episodes"].metadata["list"].value


def test_malformed_episode_fails_the_blocking_format_check(tmp_path):
    rec = tmp_path / "recorded"
    ep = _good(0)
    ep.episode_id = "nan_state"
    ep.state[5, 2] = np.nan
    write_episode(rec, ep)
    result = _run(_settings(tmp_path, rec))
    assert not result.success
    checks = [e.asset_check_evaluation_data for e in result.all_events
              if e.event_type_value == "ASSET_CHECK_EVALUATION"]
    assert checks and not checks[0].passed
    assert "episode nan_state: array 'robot/state'" in checks[0].metadata["rejected"].value
    assert not (tmp_path / "data" / "ball" / "labels.zarr").exists()  # blocked before labels ran


def test_episode_without_contact_is_legal_and_counted(tmp_path):
    rec = tmp_path / "recorded"
    write_episode(rec, _good(0))
    quiet = make_episode(np.zeros((150, 3), dtype=np.int64), episode_id="no_contact")
    write_episode(rec, quiet)
    assert _run(_settings(tmp_path, rec)).success
    import pandas as pd

    cov = pd.read_csv(tmp_path / "data" / "ball" / "label_coverage.csv", index_col=0)
    assert cov.loc["tacit", "demos_total"] == 2 and cov.loc["tacit", "demos_covered"] == 1
