"""The Dagster instance configuration of this project ($DAGSTER_HOME/dagster.yaml), in one place.

Run monitoring is on, so the daemon (``make dev`` runs one) marks a run whose worker was
killed (kill -9, OOM, a closed laptop) as failed instead of leaving it STARTED forever; a
killed run is not resumed automatically (``max_resume_run_attempts: 0``): re-materialise,
and the stores and checkpoints it left are recovered or resumed. ``make run``, ``make dev``
and the tests write this file with ``python -m assets.instance PATH``.
"""
from __future__ import annotations

import sys
from pathlib import Path

INSTANCE_YAML = """\
telemetry:
  enabled: false
run_monitoring:
  enabled: true
  start_timeout_seconds: 180
  cancel_timeout_seconds: 180
  max_resume_run_attempts: 0
  poll_interval_seconds: 60
"""


def write_instance_yaml(path: str | Path) -> Path:
    """Write the instance configuration to ``path`` (a dagster.yaml), creating its directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(INSTANCE_YAML)
    return path


if __name__ == "__main__":
    write_instance_yaml(sys.argv[1])
