"""The Dagster instance configuration of this project ($DAGSTER_HOME/dagster.yaml), in one place.

Run monitoring is on, so the daemon (``make dev`` runs one) marks a run whose worker was
killed (kill -9, OOM, a closed laptop) as failed instead of leaving it STARTED forever; a
killed run is not resumed automatically (``max_resume_run_attempts: 0``): re-materialise,
and the stores and checkpoints it left are recovered or resumed. A pool slot that a killed
run still holds is freed by the daemon a minute after the run is marked finished
(``free_slots_after_run_end_seconds``); without a daemon, ``dagster run delete RUN_ID`` frees
it. ``make run``, ``make dev`` and the tests write this file with ``python -m assets.instance PATH``.

Storage: SQLite files under $DAGSTER_HOME (Dagster's embedded default) unless a PostgreSQL
server is named, with ``--postgres URL`` or the environment variable ``TACIT_POSTGRES_URL``;
then runs, event logs, schedules and concurrency-pool slots all live in that database, so
processes side by side (``make run``'s stages) share one real database instead of SQLite
files. Pool limits (``assets.compute.GPU_POOL``) are stored in the instance, not in this file:
``dagster instance concurrency set gpu N`` (docs/scaling.md); no limit is set here, so a
default instance runs pooled steps side by side as before.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

POSTGRES_URL_ENV = "TACIT_POSTGRES_URL"
POSTGRES_SCHEMES = ("postgresql://", "postgres://", "postgresql+psycopg2://")
# the driver dagster-postgres installs (psycopg2-binary), named in the URL: SQLAlchemy 2.1 reads a bare
# postgresql:// as psycopg 3, which nothing here installs
POSTGRES_DRIVER_SCHEME = "postgresql+psycopg2://"

INSTANCE_YAML = """\
telemetry:
  enabled: false
run_monitoring:
  enabled: true
  start_timeout_seconds: 180
  cancel_timeout_seconds: 180
  max_resume_run_attempts: 0
  poll_interval_seconds: 60
  free_slots_after_run_end_seconds: 60
"""

# op granularity: a pooled step waits for a slot inside its run (the executor claims it), which is
# what `dagster asset materialize` and the k8s_job_executor do; written out so that a run
# coordinator's default cannot move enforcement to whole runs.
POOLS_YAML = """\
concurrency:
  pools:
    granularity: op
"""


def postgres_storage_yaml(url: str) -> str:
    """The ``storage:`` block for a PostgreSQL server at ``url`` (postgresql://user@host:port/db)."""
    scheme = next((s for s in POSTGRES_SCHEMES if url.startswith(s)), None)
    if scheme is None:
        raise ValueError(f"postgres URL {url!r}: expected postgresql://USER[:PASSWORD]@HOST:PORT/DB")
    url = POSTGRES_DRIVER_SCHEME + url[len(scheme):]
    return f"storage:\n  postgres:\n    postgres_url: {json.dumps(url)}\n"  # a JSON string is a YAML string


def instance_yaml(postgres_url: str | None = None) -> str:
    """The dagster.yaml text: SQLite storage when ``postgres_url`` is None, else PostgreSQL."""
    text = INSTANCE_YAML + POOLS_YAML
    return text + postgres_storage_yaml(postgres_url) if postgres_url else text


def write_instance_yaml(path: str | Path, postgres_url: str | None = None) -> Path:
    """Write the instance configuration to ``path`` (a dagster.yaml), creating its directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(instance_yaml(postgres_url))
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="write the project's dagster.yaml")
    ap.add_argument("path", help="the dagster.yaml to write (normally $DAGSTER_HOME/dagster.yaml)")
    ap.add_argument("--postgres", metavar="URL", default=os.environ.get(POSTGRES_URL_ENV) or None,
                    help=f"PostgreSQL run/event storage (default: ${POSTGRES_URL_ENV}; unset: SQLite)")
    args = ap.parse_args(argv)
    try:
        write_instance_yaml(args.path, args.postgres)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
