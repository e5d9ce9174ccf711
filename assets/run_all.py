"""`make run`: materialise the default graph with the Dagster CLI, stage by stage.

Each step is one `dagster asset materialize -m assets.definitions --select ...` call, the
same command CI users type, so the runs land in $DAGSTER_HOME and show in `dagster dev`.
Steps of a stage run side by side, `--jobs` at a time, each on one core (torch and
OpenMP threads 1, rollout sessions in-process). `--list` prints the plan.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def episode_range(selection: str, resolve: bool) -> str:
    """``first...last`` of the registered episode partitions of the selection's task (in the
    instance of $DAGSTER_HOME); a placeholder when not ``resolve`` (``--list``)."""
    task = selection.split("/")[0]
    if not resolve:
        return f"<first {task} episode>...<last {task} episode>"
    import dagster as dg

    from .episodes import registered_episodes

    with dg.DagsterInstance.get() as instance:
        keys = registered_episodes(instance, task)
    if not keys:
        raise SystemExit(f"task {task}: no episode partition registered: {task}/raw_demonstrations found no valid "
                         "episode")
    return f"{keys[0]}...{keys[-1]}"


def command(selection: str, partition: str | None, resolve: bool = True) -> list[str]:
    from .plan import ALL_EPISODES

    cmd = [str(BIN / "dagster"), "asset", "materialize", "-m", "assets.definitions", "--select", selection]
    if partition == ALL_EPISODES:
        return cmd + ["--partition-range", episode_range(selection, resolve)]
    return cmd + (["--partition", partition] if partition else [])


def run_stage(steps, jobs: int, logdir: Path) -> None:
    """Run the steps of one stage, at most ``jobs`` at a time; output of each goes to its log
    file and one line per finished step to stdout. Stops at the first failure."""
    from .plan import ALL_EPISODES

    env = dict(os.environ)
    if jobs > 1 and len(steps) > 1:
        env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", TACIT_EVAL_WORKERS="1")
    pending = list(steps)
    running: list[tuple[subprocess.Popen, str, float, Path]] = []
    while pending or running:
        while pending and len(running) < jobs:
            sel, part = pending.pop(0)
            name = f"{sel}{'@' + (part if part != ALL_EPISODES else 'all_episodes') if part else ''}"
            log = logdir / (name.replace("/", "_").replace(",", "+").replace("|", "_") + ".log")
            print(f"--> {name}   (log: {log})", flush=True)
            fh = open(log, "w")
            running.append((subprocess.Popen(command(sel, part), env=env, stdout=fh, stderr=subprocess.STDOUT), name,
                            time.time(), log))
        time.sleep(1)
        for item in list(running):
            proc, name, t0, log = item
            if proc.poll() is None:
                continue
            running.remove(item)
            if proc.returncode != 0:
                for p, *_ in running:
                    p.terminate()
                tail = log.read_text()[-3000:]
                raise SystemExit(f"{tail}\nstep failed ({proc.returncode}): {name}; full log: {log}")
            print(f"<-- {name}: done in {time.time() - t0:.0f} s", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="print the plan and exit")
    from .plan import PLANS

    ap.add_argument("--plan", default="default", choices=PLANS)
    ap.add_argument("--jobs", type=int, default=int(os.environ.get("TACIT_JOBS", "3")),
                    help="steps side by side (3 keeps both cores busy while three policies train)")
    args = ap.parse_args(argv)
    from .plan import stages

    plan = stages(args.plan)
    if args.list:
        for i, stage in enumerate(plan):
            for sel, part in stage:
                print(f"stage {i}: {' '.join(command(sel, part, resolve=False)[1:])}")
        return 0
    logdir = Path(os.environ.get("DAGSTER_HOME", ".dagster_home")) / "run_logs"
    logdir.mkdir(parents=True, exist_ok=True)
    # create every SQLite storage once, before steps start side by side: two processes creating a
    # fresh instance's tables at the same time race ("table job_ticks already exists")
    subprocess.run([str(BIN / "dagster"), "instance", "migrate"], check=True, stdout=subprocess.DEVNULL)
    t0 = time.time()
    for i, stage in enumerate(plan):
        print(f"\n=== stage {i + 1}/{len(plan)}: {len(stage)} step(s)", flush=True)
        run_stage(stage, args.jobs, logdir)
    print(f"\nall {sum(len(s) for s in plan)} steps done in {(time.time() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
