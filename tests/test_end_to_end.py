"""End to end on small simulated data, the way users run it: `dagster asset materialize` in
CI, then a notebook over the materialised label assets, then training, rollouts, report."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import zarr

from assets.instance import write_instance_yaml

pytestmark = pytest.mark.slow  # the whole pipeline through the Dagster CLI: raw, labels, training, rollouts, report

ROOT = Path(__file__).resolve().parents[1]
DAGSTER = Path(sys.executable).parent / "dagster"


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    base = tmp_path_factory.mktemp("e2e")
    home = base / "dagster_home"
    home.mkdir()
    write_instance_yaml(home / "dagster.yaml")
    e = dict(os.environ, DAGSTER_HOME=str(home), TACIT_DATA_ROOT=str(base / "data"), TACIT_N_DEMOS="2",
             TACIT_REPORTS_DIR=str(base / "reports"), TACIT_TRAIN_MAX_STEPS="4", TACIT_EVAL_SESSIONS="1",
             TACIT_EVAL_TRIALS="1", TACIT_EVAL_HORIZON_S="1.5", TACIT_EVAL_WORKERS="1", OMP_NUM_THREADS="1",
             TACIT_CURVE_BUDGETS="2,4", TACIT_CURVE_TRIALS="1", TACIT_CURVE_SESSIONS="1",
             TACIT_DEMO_START_HORIZON_S="1.5", TACIT_TRAIN_VAL_EPISODES="1")
    return e


def materialize(env, select: str, partition: str | None = None, partition_range: str | None = None):
    cmd = [str(DAGSTER), "asset", "materialize", "-m", "assets.definitions", "--select", select]
    if partition:
        cmd += ["--partition", partition]
    if partition_range:
        cmd += ["--partition-range", partition_range]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    return r.stdout + r.stderr


@pytest.fixture(scope="module")
def labelled(env):
    # as `make run` stages it: raw, every episode partition in one run, then the task-level assets
    out = materialize(env, "ball/raw_demonstrations")
    assert out.count("outcome reproduced") == 2  # expert replay of both demonstrations
    task = Path(env["TACIT_DATA_ROOT"]) / "ball"
    manifest = json.loads((task / "raw_manifest.json").read_text())
    names = [Path(p).name.removesuffix(".zarr") for p in manifest["episodes"]]
    out = materialize(env, "ball/episode_labels", partition_range=f"{names[0]}...{names[-1]}")
    assert "RUN_SUCCESS" in out and all((task / "episodes" / n / "labels.zarr").is_dir() for n in names)
    out = materialize(env, "ball/labels,ball/label_coverage,ball/training_set")
    assert "RUN_SUCCESS" in out and "labelling it in this run" not in out  # every partition reused
    return task


def test_raw_labels_and_training_set(labelled):
    manifest = json.loads((labelled / "raw_manifest.json").read_text())
    assert manifest["source"] == "simulator" and len(manifest["episodes"]) == 2
    ts = zarr.open_group(str(labelled / "training_set.zarr"), mode="r")
    ends = ts["meta/episode_ends"][...]
    T = int(ends[-1])
    assert ts["data/point_cloud"].shape == (T, 600 + 900, 6)
    assert ts["data/dp3_point_cloud"].shape == (T, 1500, 3)
    assert ts["data/state"].shape == (T, 23) and ts["data/action"].shape == (T, 23)
    assert ts["data/object_position"].shape == (T, 3)  # simulator truth, for the oracle diagnostic only
    mask = ts["data/tacit_mask"][...]
    assert mask.shape == (T, 1) and 0 < mask.sum() < T  # some, not all, frames are supervised
    cov = pd.read_csv(labelled / "label_coverage.csv", index_col=0)
    assert cov.loc["tacit", "events_total"] >= 2  # every simulated grasp makes a contact event


def test_notebook_reuses_label_assets(labelled, env):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "notebooks" / "labels.ipynb", as_version=4)
    old = {k: os.environ.get(k) for k in ("TACIT_DATA_ROOT", "TACIT_TASK")}
    os.environ.update(TACIT_DATA_ROOT=env["TACIT_DATA_ROOT"], TACIT_TASK="ball")
    try:
        NotebookClient(nb, timeout=300, kernel_name="python3",
                       resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    finally:
        for k, v in old.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "ball: 2 episodes" in text
    assert any("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))


def test_train_rollout_report(labelled, env):
    out = materialize(env, "ball/policy,ball/rollouts", "tacit|1")
    assert "RUN_SUCCESS" in out
    for k in range(1, 6):  # every finished trial is logged (5 placements x 1 trial x 1 session)
        assert f"trial {k}/5 of session 0" in out
    assert "from the start of sim_ball_000" in out  # closed loop from a demonstration's initial state
    run_profile = "cpu-4steps"  # TACIT_TRAIN_MAX_STEPS=4: the run profile a set budget gets (TacitSettings.run_profile)
    ckpt = labelled / "policies" / run_profile / "tacit" / "seed1" / "checkpoint.pt"
    assert ckpt.exists()
    import torch

    history = torch.load(ckpt, map_location="cpu", weights_only=False)["loss_history"]
    assert {"val_diffusion", "val_first_action_err", "train_first_action_err"} <= set(history[-1])
    logs = pd.read_parquet(labelled / "rollouts" / run_profile / "primary" / "tacit_seed1.parquet")
    assert sorted(logs.placement.unique()) == [0, 1, 2, 3, 4]
    assert logs.groupby("trial").time.max().max() <= 1.5 + 1e-6
    assert np.isfinite(logs.loc[logs.replan, "attn_peak_x"]).all()
    assert {"hand_contact", "obj_speed", "obj_qw", "stage_touched", "stage_placed"} <= set(logs)  # the stages' truth
    out = materialize(env, "ball/learning_curves", "tacit_oracle")  # oracle: truth reaches training and rollouts
    assert "RUN_SUCCESS" in out and "curve trial 5/5" in out
    curve = pd.read_csv(labelled / "curves" / "cpu" / "tacit_oracle" / "learning_curve.csv")
    assert list(curve.steps) == [2, 4] and list(curve.trials) == [5, 5]
    assert (curve.reach <= curve.trials).all() and np.isfinite(curve.min_tip_distance_mm).all()
    assert set(curve.action_frame) == {"absolute"}  # the paper's frame, by name
    # a partial curve reads the snapshots written so far, and every snapshot's trials are reused, not run again
    out = materialize(dict(env, TACIT_CURVE_PARTIAL="1"), "ball/learning_curves", "tacit_oracle")
    assert "RUN_SUCCESS" in out and "curve trial" not in out and "snapshots [2, 4]" in out
    partial = pd.read_csv(labelled / "curves" / "cpu" / "tacit_oracle" / "learning_curve_partial.csv")
    pd.testing.assert_frame_equal(partial[["steps", "reach", "success", "min_tip_distance_mm"]],
                                  curve[["steps", "reach", "success", "min_tip_distance_mm"]])
    out = materialize(env, "ball/report")
    report = Path(env["TACIT_REPORTS_DIR"]) / "ball" / "report.md"
    text = report.read_text()
    assert "Table II" in text and "TACIT" in text
    assert "Recipe of the policies shown: `cpu` profile, absolute joint targets (the paper's, DP3's), 4 training" \
        in text  # the recipe the report's filters keep
    assert "## Stages: ball, primary" in text and "## Failures: ball, primary" in text  # from the stage columns
    stages = pd.read_csv(Path(env["TACIT_REPORTS_DIR"]) / "ball" / "table_stages_ball.csv", index_col=0)
    assert stages.loc["touched", "TACIT"].endswith("%)") and stages.loc["touched", "TACIT"].split("/")[1][0] == "5"
    assert "Learning curves" in text and "TACIT oracle" in text
