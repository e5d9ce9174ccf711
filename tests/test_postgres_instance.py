"""PostgreSQL run and event storage: three `dagster asset materialize` processes at once
against an instance whose storage is a PostgreSQL server this test starts on 127.0.0.1, the way
docs/scaling.md starts one (``assets.local_postgres``), then every run read back from it."""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import dagster as dg
import pytest
import yaml

from assets import local_postgres
from assets.instance import instance_yaml, write_instance_yaml

ROOT = Path(__file__).resolve().parents[1]
DAGSTER = Path(sys.executable).parent / "dagster"
# the cheapest assets of the location: a report over no rollouts reads nothing and writes a few files;
# ball/report twice (into two report folders) so one asset is materialised by two processes at once
SELECTIONS = ("ball/report", "peg/report", "ball/report")
RUN_TIMEOUT_S = 300


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((local_postgres.HOST, 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    """A throwaway server in a fresh directory; stopped and removed afterwards. Missing binaries fail
    the test with the install command (no skip)."""
    try:
        local_postgres.find_binaries()
    except FileNotFoundError as exc:
        pytest.fail(str(exc))
    base = Path(tempfile.mkdtemp(prefix="tacit-pg-"))
    base.chmod(0o755)  # as root the server runs as user postgres, who must enter this folder
    data = base / "pgdata"
    try:
        url = local_postgres.start(data, _free_port())
        yield url
    finally:
        if (data / "postmaster.pid").exists():
            local_postgres.stop(data)
        shutil.rmtree(base, ignore_errors=True)


@pytest.mark.slow
def test_three_concurrent_materialisations_are_recorded_in_postgres(postgres_url, tmp_path, monkeypatch):
    home = tmp_path / "dagster_home"
    write_instance_yaml(home / "dagster.yaml", postgres_url)
    env = dict(os.environ, DAGSTER_HOME=str(home), TACIT_DATA_ROOT=str(tmp_path / "data"), OMP_NUM_THREADS="1")
    # as `make run` does before its side-by-side steps: create the schema once
    subprocess.run([str(DAGSTER), "instance", "migrate"], cwd=ROOT, env=env, check=True, capture_output=True)
    procs = []
    for i, sel in enumerate(SELECTIONS):
        e = dict(env, TACIT_REPORTS_DIR=str(tmp_path / f"reports{i}"))
        procs.append(subprocess.Popen([str(DAGSTER), "asset", "materialize", "-m", "assets.definitions",
                                       "--select", sel], cwd=ROOT, env=e, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
    assert all(p.poll() is None for p in procs), "the three processes did not run at the same time"
    outputs = [p.communicate(timeout=RUN_TIMEOUT_S)[0] for p in procs]
    for p, out in zip(procs, outputs):
        assert p.returncode == 0, out[-3000:]

    monkeypatch.setenv("DAGSTER_HOME", str(home))
    with dg.DagsterInstance.get() as instance:
        assert type(instance.run_storage).__name__ == "PostgresRunStorage"
        assert type(instance.event_log_storage).__name__ == "PostgresEventLogStorage"
        runs = instance.get_runs()
        assert len(runs) == len(SELECTIONS)
        assert all(r.status == dg.DagsterRunStatus.SUCCESS for r in runs), [r.status for r in runs]
        for r in runs:
            assert instance.all_logs(r.run_id, of_type=dg.DagsterEventType.RUN_SUCCESS)
        for task in ("ball", "peg"):
            mats = instance.fetch_materializations(dg.AssetKey([task, "report"]), limit=10).records
            assert len(mats) == SELECTIONS.count(f"{task}/report")
    assert not (home / "history").exists()  # no SQLite run storage beside it
    for i in range(len(SELECTIONS)):
        assert (tmp_path / f"reports{i}" / SELECTIONS[i].split("/")[0] / "report.md").exists()


def test_instance_file_is_sqlite_unless_a_postgres_url_is_given():
    assert "storage:" not in instance_yaml()  # Dagster's embedded SQLite
    pg = yaml.safe_load(instance_yaml('postgresql://u:p"w@127.0.0.1:5433/db'))
    assert pg["storage"]["postgres"]["postgres_url"] == 'postgresql+psycopg2://u:p"w@127.0.0.1:5433/db'
    with pytest.raises(ValueError, match="postgres URL 'mysql://h/db': expected postgresql://USER"):
        instance_yaml("mysql://h/db")
