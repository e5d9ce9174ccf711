"""`make run`: materialise the default graph with the Dagster CLI, stage by stage.

Each step is one `dagster asset materialize -m assets.definitions --select ...` call, the
same command CI users type, so the runs land in $DAGSTER_HOME and show in `dagster dev`.
Steps of a stage run side by side, `--jobs` at a time, each on one core (torch and
OpenMP threads 1, rollout sessions in-process). `--list` prints the plan.

`--plan study` (`make study`, docs/study.md) resumes: a rollout whose per-trial summary the store
already holds for the current design and settings is skipped (each skip printed with its reason);
`--only` selects parts of it, `--rerun` runs every step, and `--list` adds each step's time estimate.
`--commit-results` commits each finished rollout's stored summary, and nothing else, as it goes.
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


def run_stage(steps, jobs: int, logdir: Path, on_done=None, env_extra: dict[str, str] | None = None) -> None:
    """Run the steps of one stage, at most ``jobs`` at a time; output of each goes to its log
    file and one line per finished step to stdout. Stops at the first failure. ``on_done(selection,
    partition, start_time)`` is called after each step that succeeded; ``env_extra`` adds settings to every
    step's environment."""
    from .plan import ALL_EPISODES

    env = {**os.environ, **(env_extra or {})}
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
                            time.time(), log, (sel, part)))
        time.sleep(1)
        for item in list(running):
            proc, name, t0, log, step = item
            if proc.poll() is None:
                continue
            running.remove(item)
            if proc.returncode != 0:
                for p, *_ in running:
                    p.terminate()
                tail = log.read_text()[-3000:]
                raise SystemExit(f"{tail}\nstep failed ({proc.returncode}): {name}; full log: {log}")
            print(f"<-- {name}: done in {time.time() - t0:.0f} s", flush=True)
            if on_done is not None:
                try:
                    on_done(*step, t0)
                except BaseException:
                    for p, *_ in running:
                        p.terminate()
                    raise


def prepare_instance() -> None:
    """Create every SQLite storage once, before steps start side by side: two processes creating a
    fresh instance's tables at the same time race ("table job_ticks already exists")."""
    subprocess.run([str(BIN / "dagster"), "instance", "migrate"], check=True, stdout=subprocess.DEVNULL)


def results_committer(reports_dir: str):
    """``on_done`` of ``run_stage`` for ``--commit-results``: every store entry a finished step wrote is
    committed on its own (``commit_results``); refused in one line before anything runs."""
    from .commit_results import CommitRefused, ResultCommitter, commit_message, entries_written
    from .study import rollout_cells

    try:
        committer = ResultCommitter.open(Path.cwd(), reports_dir)
    except CommitRefused as exc:
        raise SystemExit(str(exc)) from None

    def on_done(selection: str, partition: str | None, t0: float) -> None:
        from tacit_pipeline.evaluation import trial_store as ts

        for task, policy, seed, split in rollout_cells(selection, partition):
            entries = entries_written(reports_dir, task, policy, seed, split, since=t0 - FS_TIME_SLACK_S)
            if not entries:
                print(f"    {task} {policy} seed {seed} {split}: no summary stored since the step began; nothing "
                      "committed", flush=True)
            for entry in entries:
                try:
                    n = ts.read_summary(entry, task=task).record["trials"]
                    sha = committer.commit(entry, commit_message(task, policy, seed, split, n))
                except (CommitRefused, ValueError) as exc:
                    raise SystemExit(f"{exc} (the summary stays in {entry}, not committed)") from None
                print(f"    committed {entry} ({n} trials): {sha[:12]}" if sha else
                      f"    {entry}: nothing new to commit", flush=True)

    return on_done


FS_TIME_SLACK_S = 2.0  # a file's mtime may lag time.time() by the file system's timestamp granularity


def print_study(sp, settings, jobs: int) -> None:
    """``--list`` of the study plan: each step's command, its cells and estimate, what is skipped and
    why, and the estimated total with the measurements it uses."""
    from policies.checkpoint import CHECKPOINT_NAME

    from .study_estimate import measurements_text, step_estimate, wall_seconds
    from .training import checkpoint_dir

    print(f"study plan, parts: {', '.join(sp.parts)}; tasks: {', '.join(sp.tasks) if sp.tasks else 'all'}")
    stage_secs, unknown = [], 0
    for i, stage in enumerate(sp.stages):
        secs = []
        for sel, part in stage:
            print(f"stage {i}: {' '.join(command(sel, part, resolve=False)[1:])}")
            trained = False
            if part and "|" in part:
                policy, seed = part.split("|")
                trained = (checkpoint_dir(settings, sel.split("/")[0], policy, int(seed)) / CHECKPOINT_NAME).exists()
            est = step_estimate(settings, (sel, part), trained=trained)
            cells = [c for s in sp.steps if s.step == (sel, part) for c in s.cells]
            tables = "; ".join(f"{c.split} for {', '.join(c.parts)}" for c in cells)
            print(f"    {tables + ' | ' if tables else ''}"
                  + (f"~{est.seconds / 60:.0f} core-min: {est.basis}" if est.seconds is not None
                     else f"not estimated: {est.basis}"))
            for c in cells:  # why a cell with something in the store runs all the same
                status = sp.status.get(c.key)
                if status is not None and status.kind != "missing":
                    print(f"    runs: {status.reason}")
            if est.seconds is None:
                unknown += 1
            else:
                secs.append(est.seconds)
        stage_secs.append(secs)
    print_skips(sp)
    parallel = min(max(1, jobs), os.cpu_count() or 1)
    total = sum(map(sum, stage_secs))
    print(f"estimate: {sum(map(len, sp.stages))} steps, {total / 3600:.1f} core-hours at the measured rates; "
          f"--jobs {jobs} on {os.cpu_count()} cores: about {wall_seconds(stage_secs, parallel) / 3600:.1f} hours "
          f"(upper bound for the closed loop: every trial at its whole horizon"
          f"{f'; {unknown} steps not estimated' if unknown else ''}). Its measured inputs:")
    for line in measurements_text():
        print(f"    {line}")


def print_skips(sp) -> None:
    for reason in sp.blind_skipped:
        print(f"skip object-blind reference: {reason}", flush=True)
    for s, reasons in sp.skipped:
        print(f"skip {s.selection} --partition {s.partition}: " + "; ".join(reasons), flush=True)
    for s, reasons in sp.narrowed:
        print(f"narrowed to {s.selection} --partition {s.partition}: " + "; ".join(reasons), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="print the plan and exit")
    from .plan import PLANS

    ap.add_argument("--plan", default="default", choices=PLANS)
    ap.add_argument("--jobs", type=int, default=int(os.environ.get("TACIT_JOBS", "3")),
                    help="steps side by side (3 keeps both cores busy while three policies train)")
    ap.add_argument("--only", action="append", metavar="PARTS",
                    help="study plan: only these parts, comma-separated (table4, table5, table6-seed1, table6-seed2, "
                         "table6-seed3, reports; sim, table6, all); default: $TACIT_STUDY_PARTS, else all")
    ap.add_argument("--tasks", action="append", metavar="TASKS",
                    help="study plan: only the cells of these tasks, comma-separated (e.g. peg_grid); default: "
                         "$TACIT_STUDY_TASKS, else every task")
    ap.add_argument("--rerun", action="store_true",
                    help="study plan: run every selected step, even where its summaries are stored")
    ap.add_argument("--commit-results", action="store_true",
                    help="after each finished step, git add and commit each per-trial summary it stored "
                         "(<reports_dir>/<task>/trials/<entry>), nothing else; refused when the checkout has "
                         "other staged changes")
    args = ap.parse_args(argv)
    from .plan import stages
    from .study import PARTS_ENV, TASKS_ENV

    if (args.only or args.tasks) and args.plan != "study":
        ap.error("--only and --tasks select parts of --plan study")
    sp, step_env = None, None
    if args.plan == "study":
        from .resources import TacitSettings
        from .study import study_plan, study_settings

        settings = study_settings(TacitSettings())
        # every step trains the study's budget with the study's step option
        step_env = {"TACIT_TRAIN_MAX_STEPS": str(settings.train_max_steps),
                    "TACIT_TRAIN_STEP_OPTION": settings.train_step_option}
        try:
            sp = study_plan(settings, args.only or os.environ.get(PARTS_ENV, "").split(","), resume=not args.rerun,
                            tasks=args.tasks or os.environ.get(TASKS_ENV, "").split(","))
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
        plan = sp.stages
    else:
        plan = stages(args.plan)
    if args.list:
        if sp is not None:
            print_study(sp, settings, args.jobs)
            return 0
        for i, stage in enumerate(plan):
            for sel, part in stage:
                print(f"stage {i}: {' '.join(command(sel, part, resolve=False)[1:])}")
        return 0
    on_done = None
    if args.commit_results:
        from .resources import TacitSettings

        on_done = results_committer(TacitSettings().reports_dir)
    if sp is not None:
        print_skips(sp)
    logdir = Path(os.environ.get("DAGSTER_HOME", ".dagster_home")) / "run_logs"
    logdir.mkdir(parents=True, exist_ok=True)
    prepare_instance()
    t0 = time.time()
    for i, stage in enumerate(plan):
        print(f"\n=== stage {i + 1}/{len(plan)}: {len(stage)} step(s)", flush=True)
        run_stage(stage, args.jobs, logdir, on_done, step_env)
    print(f"\nall {sum(len(s) for s in plan)} steps done in {(time.time() - t0) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
