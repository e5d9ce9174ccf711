"""The code location loads three ways: definitions validate, the CLI, and `dagster dev` serving GraphQL."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from assets.instance import write_instance_yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(tmp_path) -> dict:
    env = dict(os.environ)
    env["DAGSTER_HOME"] = str(tmp_path / "dagster_home")
    env["TACIT_DATA_ROOT"] = str(tmp_path / "data")
    Path(env["DAGSTER_HOME"]).mkdir()
    write_instance_yaml(Path(env["DAGSTER_HOME"]) / "dagster.yaml")
    return env


@pytest.mark.slow
def test_definitions_validate(tmp_path):
    r = subprocess.run([str(BIN / "dagster"), "definitions", "validate", "-m", "assets.definitions"],
                       cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Validation successful" in r.stdout + r.stderr


def test_defs_expose_every_stage():
    from assets.definitions import defs

    keys = {"/".join(k.path) for k in defs.resolve_asset_graph().get_all_asset_keys()}
    for task in ("ball", "peg"):
        assert f"{task}/raw_demonstrations" in keys


@pytest.mark.slow
def test_dagster_dev_serves_asset_keys(tmp_path):
    port = _free_port()
    env = _env(tmp_path)
    proc = subprocess.Popen(
        [str(BIN / "dagster"), "dev", "-w", "dagster_workspace.yaml", "-h", "127.0.0.1", "-p", str(port)],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    query = json.dumps({"query": "{ assetNodes { assetKey { path } } }"}).encode()
    keys: set[str] = set()
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not keys:
            assert proc.poll() is None, "dagster dev exited early"
            try:
                req = urllib.request.Request(f"http://127.0.0.1:{port}/graphql", data=query,
                                             headers={"Content-Type": "application/json"})
                with urllib.request.urlopen(req, timeout=10) as resp:
                    data = json.loads(resp.read())
                nodes = (data.get("data") or {}).get("assetNodes") or []
                keys = {"/".join(n["assetKey"]["path"]) for n in nodes}
            except (OSError, ValueError):
                time.sleep(2)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "ball/raw_demonstrations" in keys and "peg/raw_demonstrations" in keys, keys
