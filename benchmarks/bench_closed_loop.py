"""Closed-loop trial throughput, and where a control step's time goes, before and after each speed-up.

The same trials (one evaluation session of the paper's design: placements 0-4, two trials each, the reset and
noise seeds of ``rollout.trial_seed``) are run by each path below, side by side in one process, rounds
interleaved (the paths' order alternating between rounds), one thread (``OMP_NUM_THREADS=1``, torch 1 thread):

  before        - the camera rendered at every control step from the reset's one noise stream, one trial at
                  a time (``RolloutConfig(camera="recorded", lockstep=1)``): the loop before sensors on demand
                  and lockstep, its logs those of that loop bit for bit;
  on_demand     - the camera rendered only on the frames the policy reads (``lockstep=1``);
  lockstep<K>   - on demand, and K trials stepped together, one policy call per replan on their batch.

Per path: CPU milliseconds per control step of each part (physics: the MuJoCo substeps; camera: ray cast,
noise and shading; tactile: the gel read; observation: cloud, crop and FPS of a replanning frame; policy:
encoder and DDIM sampling; reset: a trial's reset and settling, once per trial; other: the rest of the loop,
logging and frame assembly), and the throughput in control steps per core-second (steps / process CPU seconds).
Figures: the minimum and the median over rounds; ratios are to ``before`` of the same round set.

The policy is the profile's TACIT, untrained (its normaliser fitted on one scripted demonstration of the task,
so its actions stay in the demonstrated range): the cost of a control step does not depend on the weights,
and an untrained policy fails every trial, which then runs its whole horizon as a failing trial does. The
horizon is shortened (``--horizon-s``) to keep the benchmark to minutes; every path runs the same one. Envs
and traced networks are built and warmed before the timed rounds (one session builds them once for its
whole run).

Usage: OMP_NUM_THREADS=1 python -m benchmarks.bench_closed_loop [--tasks ball fruit] [--rounds 3]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

PARTS = ("physics", "camera", "tactile", "observation", "policy", "reset", "other")
TIMED_PARTS = PARTS[:-1]  # "other" is the remainder


class PartTimer:
    """Exclusive CPU time per named part: a part timed inside another (the camera inside a reset) counts only
    in the inner one."""

    def __init__(self):
        self.seconds = {p: 0.0 for p in TIMED_PARTS}
        self._stack: list[list[float]] = []  # [start, time of timed children]

    def wrap(self, part: str, fn):
        def timed(*args, **kwargs):
            self._stack.append([time.process_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                start, children = self._stack.pop()
                spent = time.process_time() - start
                self.seconds[part] += spent - children
                if self._stack:
                    self._stack[-1][1] += spent
        return timed

    def reset(self) -> None:
        self.seconds = {p: 0.0 for p in TIMED_PARTS}


def instrument(env, timer: PartTimer):
    """``env`` with its physics, camera, tactile read and reset timed by ``timer``."""
    env._advance = timer.wrap("physics", env._advance)
    env.camera.render = timer.wrap("camera", env.camera.render)
    env.tactile.read = timer.wrap("tactile", env.tactile.read)
    env.reset = timer.wrap("reset", env.reset)
    return env


class TimedPolicy:
    """A policy's ``predict_action`` timed as "policy" (keeping what the rollout reads from it)."""

    per_sample_generators = True

    def __init__(self, policy, timer: PartTimer):
        self.policy, self.n_action_steps = policy, policy.n_action_steps
        self._call = timer.wrap("policy", policy.predict_action)

    def __call__(self, obs, generator=None):
        return self._call(obs, generator=generator)


def untrained_policy(task: str, profile: str = "cpu", seed: int = 0, stride: int = 10):
    """The profile's TACIT, untrained, with its normaliser fitted on one scripted demonstration of ``task``
    (``fit_stats`` of the demonstration's state, its actions in the policy's action frame, and the clouds of
    every ``stride``-th frame), and the observation config of the task's workspace."""
    import numpy as np
    import torch

    from policies import make_policy
    from policies.dataset import relative_chunks, window_indices
    from policies.normalizer import fit_stats
    from tacit_pipeline.labels.observation import ObservationConfig, observation_from_frame, with_calibration_workspace
    from tacit_pipeline.sim.env import SimEnv
    from tacit_pipeline.sim.expert import generate_demo

    torch.manual_seed(seed)
    policy = make_policy("tacit", profile).eval()
    c = policy.config
    ep = generate_demo(task, 0, seed)
    calib = SimEnv(task).calibration()
    oc = with_calibration_workspace(ObservationConfig(), calib)
    obs = [observation_from_frame({"camera/depth": ep.depth[t], "tactile/force": ep.tactile_force[t],
                                   "robot/fingertip_poses": ep.fingertip_poses[t], "robot/state": ep.state[t]},
                                  calib, oc) for t in range(0, ep.n_frames, stride)]
    windows = window_indices(np.array([ep.n_frames]), c.horizon, c.n_obs_steps - 1, c.n_action_steps - 1)
    action = relative_chunks(ep.action, ep.state, windows, c.n_obs_steps - 1) if c.action_frame == "relative" \
        else ep.action
    cloud = np.stack([o["point_cloud"] for o in obs])
    policy.set_normalizer(fit_stats({"agent_pos": ep.state, "action": action, "point_xyz": cloud[..., :3],
                                     "force": cloud[..., 3:4],
                                     "dp3_xyz": np.stack([o["dp3_point_cloud"] for o in obs])}))
    return policy, oc


def paths(widths: tuple[int, ...], before: bool = True) -> dict[str, dict]:
    """Path name -> the RolloutConfig changes it runs with (``before`` False: without the before path)."""
    out = {"before": {"camera": "recorded", "lockstep": 1}} if before else {}
    out["on_demand"] = {"lockstep": 1}
    out.update({f"lockstep{k}": {"lockstep": k} for k in widths if k > 1})
    return out


def bench_task(task: str, widths: tuple[int, ...], rounds: int, horizon_s: float, profile: str = "cpu",
               placements: int = 5, per_placement: int = 2, before: bool = True) -> dict:
    """Every path of ``paths(widths, before)`` on ``task`` (the first ``placements`` placements,
    ``per_placement`` trials each) over ``rounds`` interleaved rounds (after one warm-up run each): per round
    the CPU seconds per part, the total and the control steps; then min / median figures and the ratios to
    the first path ("before", else "on_demand")."""
    import torch

    from policies.closed_loop import observation_builder, primary_placements
    from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trials
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.env import SimEnv

    torch.set_num_threads(1)
    t_setup = time.perf_counter()
    policy, oc = untrained_policy(task, profile)
    timer = PartTimer()
    fps = SimConfig().for_task(task).fps
    rc = RolloutConfig(placements=primary_placements(task)[:placements], trials_per_placement=per_placement,
                       session_seeds=(0,),
                       horizon_s=horizon_s, fps=fps, n_action_steps=policy.n_action_steps)
    n_trials = len(rc.placements) * rc.trials_per_placement
    pool = [instrument(SimEnv(task), timer) for _ in range(max(widths + (1,)))]
    build = timer.wrap("observation", observation_builder(oc))
    timed_policy = TimedPolicy(policy, timer)
    todo = paths(widths, before)

    def run(name: str, warm_up: bool = False) -> dict:
        envs = iter(pool)
        timer.reset()
        t0, w0 = time.process_time(), time.perf_counter()
        # a warm-up trial runs to its second replan (every batch size of the path traced, every cache filled)
        horizon = (policy.n_action_steps + 1) / fps if warm_up else horizon_s
        logs = run_trials(lambda: next(envs), timed_policy, build, {"task": task},
                          dataclasses.replace(rc, horizon_s=horizon, **todo[name]))
        cpu, wall = time.process_time() - t0, time.perf_counter() - w0
        steps = int(len(logs) - logs["trial"].nunique())
        parts = dict(timer.seconds)
        parts["other"] = cpu - sum(parts.values())
        return {"cpu_s": cpu, "wall_s": wall, "steps": steps, "parts_s": parts,
                "success": int(logs.groupby("trial")["success"].first().sum())}

    for name in todo:  # warm-up: static camera casts, traced UNets of every batch size, caches
        run(name, warm_up=True)
    setup_s = time.perf_counter() - t_setup
    per_round: dict[str, list[dict]] = {name: [] for name in todo}
    names = list(todo)
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            per_round[name].append(run(name))
    out = {"task": task, "fps": fps, "horizon_s": horizon_s, "trials": n_trials, "rounds": rounds,
           "setup_s": setup_s, "paths": {}}
    for name, runs in per_round.items():
        rate = [r["steps"] / r["cpu_s"] for r in runs]
        ms = {p: [1e3 * r["parts_s"][p] / r["steps"] for r in runs] for p in PARTS}
        out["paths"][name] = {
            "config": todo[name], "steps": runs[0]["steps"], "success": runs[0]["success"],
            "steps_per_core_s_max": max(rate), "steps_per_core_s_median": statistics.median(rate),
            "ms_per_step_min": 1e3 / max(rate), "ms_per_step_median": 1e3 / statistics.median(rate),
            "part_ms_median": {p: statistics.median(v) for p, v in ms.items()},
            "part_ms_min": {p: min(v) for p, v in ms.items()},
            "wall_s_median": statistics.median(r["wall_s"] for r in runs),
        }
    base = out["paths"][names[0]]
    out["baseline"] = names[0]
    for row in out["paths"].values():
        row["ratio_min_based"] = row["steps_per_core_s_max"] / base["steps_per_core_s_max"]
        row["ratio_median_based"] = row["steps_per_core_s_median"] / base["steps_per_core_s_median"]
    lock = {k: v for k, v in out["paths"].items() if k != "before"}  # the paths with the camera on demand
    out["fastest"] = max(lock, key=lambda k: lock[k]["steps_per_core_s_median"])
    return out


def cpu_summary() -> dict:
    """The CPU model and the vector-extension flags that decide kernel choice (from /proc/cpuinfo)."""
    model, flags = "unknown", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == "unknown":
                model = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile")
    return {"model": model, "cores": os.cpu_count(), "flags": [f for f in wanted if f in flags]}


def report(results: dict) -> None:
    cpu = results["cpu"]
    print(f"closed loop on {cpu['model']} ({cpu['cores']} cores; {', '.join(cpu['flags']) or 'no avx2'}), "
          f"1 thread, CPU ms per control step (median over {results['tasks'][0]['rounds']} rounds):")
    for t in results["tasks"]:
        print(f"  {t['task']} at {t['fps']:g} Hz, {t['trials']} trials x {t['horizon_s']:g} s "
              f"(untrained TACIT, every trial runs its horizon):")
        print("    " + f"{'path':<12}" + "".join(f"{p:>12}" for p in PARTS) + f"{'total':>10}{'steps/core-s':>14}"
              + f"{'x ' + t['baseline']:>12}")
        for name, r in t["paths"].items():
            parts = "".join(f"{r['part_ms_median'][p]:12.2f}" for p in PARTS)
            print(f"    {name:<12}{parts}{r['ms_per_step_median']:10.2f}{r['steps_per_core_s_median']:14.1f}"
                  f"{r['ratio_median_based']:12.2f}  (min-based x{r['ratio_min_based']:.2f})")
        print(f"    fastest: {t['fastest']}")


def run(tasks=("ball", "fruit"), widths=(5, 10), rounds: int = 3, horizon_s: float = 3.0, placements: int = 5,
        per_placement: int = 2, before: bool = True) -> dict:
    results = {"cpu": cpu_summary(), "threads": 1, "widths": list(widths),
               "tasks": [bench_task(t, tuple(widths), rounds, horizon_s, placements=placements,
                                    per_placement=per_placement, before=before) for t in tasks]}
    report(results)
    return results


def run_subprocess(**kwargs) -> dict:
    """``run`` in a child process with one thread everywhere (``OMP_NUM_THREADS=1`` must be set before
    numpy and torch load), its output passed through; returns its figures."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "closed_loop.json"
        cmd = [sys.executable, "-m", "benchmarks.bench_closed_loop", "--json", str(out)]
        for k, v in kwargs.items():
            cmd += [f"--{k.replace('_', '-')}", *([str(x) for x in v] if isinstance(v, (list, tuple)) else [str(v)])]
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        subprocess.run(cmd, check=True, env=env)
        return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["ball", "fruit"])
    ap.add_argument("--widths", nargs="+", type=int, default=[5, 10], help="lockstep widths K > 1 to run")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--horizon-s", type=float, default=3.0)
    ap.add_argument("--placements", type=int, default=5, help="the first N placements of the task")
    ap.add_argument("--trials-per-placement", type=int, default=2)
    ap.add_argument("--skip-before", action="store_true", help="without the before path (ratios to on_demand)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if os.environ.get("OMP_NUM_THREADS") != "1":
        print("note: OMP_NUM_THREADS is not 1; the figures are per core only with one thread", file=sys.stderr)
    res = run(tuple(args.tasks), tuple(args.widths), args.rounds, args.horizon_s, args.placements,
              args.trials_per_placement, not args.skip_before)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
