"""Scripted-expert success rate: `python -m benchmarks.expert_rate --task ball --n 20`.

Runs n seeded demonstrations (placements in turn, seeds first..first+n-1, the schedule of
`tacit-sim generate`) and prints the success rate, frames and seconds per demonstration.
Tasks: every ``tacit_pipeline.sim.tasks.TASKS`` (default: all of them). Fruit and cube have 25
joint configurations, so ``--n 50`` is their full set, each demonstrated twice (Paper §IV-B);
peg_grid has 9 (peg, hole) pairs, ``--n 18`` its full set; handover (two arms) has 10
configurations, ``--n 20`` each twice. These four also print the stage metrics over the
demonstrations (handover: from the episode's ``attrs["stages"]``, which needs the simulator's
per-hand contacts).

``--camera W H`` renders a smaller camera: the camera only reads the scene (rays), so the
physics and hence the success are the same, minutes faster.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm


def run(task: str, n: int = 20, seed: int = 0, start_jitter: float = 0.0,
        camera: tuple[int, int] | None = None) -> dict:
    from tacit_pipeline.sim.cli import demo_schedule
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.expert import generate_demo
    from tacit_pipeline.sim.tasks import STAGE_TASKS, stage_metrics

    ok, frames, secs, fps, stages = [], [], [], 0.0, []
    for placement, s in tqdm(demo_schedule(task, n, seed), desc=f"expert {task}", unit="demo"):
        config = SimConfig(start_arm_jitter=start_jitter)
        if camera is not None:
            config.camera.width, config.camera.height = camera
            config.handover_camera.width, config.handover_camera.height = camera
        t0 = time.perf_counter()
        ep = generate_demo(task, placement, s, config)
        secs.append(time.perf_counter() - t0)
        ok.append(bool(ep.attrs["success"]))
        frames.append(ep.n_frames)
        fps = ep.fps
        if "stages" in ep.attrs:  # handover: recorded by generate_demo from the per-hand contacts
            stages.append(dict(ep.attrs["stages"]))
        elif task in STAGE_TASKS:
            stages.append(stage_metrics(task, ep.objects, config.task))
    rate = float(np.mean(ok))
    print(f"[expert] {task} at {fps:g} Hz (start jitter {start_jitter} rad): {sum(ok)}/{n} successful "
          f"({100 * rate:.0f} %, goal >= 90 %); "
          f"{np.mean(frames):.0f} frames and {np.mean(secs):.1f} s per demonstration; failed seeds: "
          f"{[s for (p, s), good in zip(demo_schedule(task, n, seed), ok) if not good]}")
    stage_counts = {k: int(sum(st[k] for st in stages)) for k in (stages[0] if stages else {})}
    if stage_counts:
        print(f"[expert] {task} stages (Table V): " + ", ".join(f"{k} {v}/{n}" for k, v in stage_counts.items()))
    return dict(task=task, n=n, fps=fps, successes=int(sum(ok)), rate=rate, mean_frames=float(np.mean(frames)),
                mean_seconds=float(np.mean(secs)), stages=stage_counts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    from tacit_pipeline.sim.tasks import TASKS

    ap.add_argument("--task", action="append", choices=TASKS)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start-jitter", type=float, default=0.0, help="SimConfig.start_arm_jitter (rad)")
    ap.add_argument("--camera", type=int, nargs=2, metavar=("W", "H"), help="camera size (default: the config's)")
    args = ap.parse_args(argv)
    for task in args.task or TASKS:
        run(task, args.n, args.seed, args.start_jitter, tuple(args.camera) if args.camera else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
