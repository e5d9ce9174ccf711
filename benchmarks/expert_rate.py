"""Scripted-expert success rate: `python -m benchmarks.expert_rate --task ball --n 20`.

Runs n seeded demonstrations (placements in turn, seeds first..first+n-1, the schedule of
`tacit-sim generate`) and prints the success rate, frames and seconds per demonstration.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm


def run(task: str, n: int = 20, seed: int = 0, start_jitter: float = 0.0) -> dict:
    from tacit_pipeline.sim.cli import demo_schedule
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.expert import generate_demo

    ok, frames, secs = [], [], []
    for placement, s in tqdm(demo_schedule(task, n, seed), desc=f"expert {task}", unit="demo"):
        t0 = time.perf_counter()
        ep = generate_demo(task, placement, s, SimConfig(start_arm_jitter=start_jitter))
        secs.append(time.perf_counter() - t0)
        ok.append(bool(ep.attrs["success"]))
        frames.append(ep.n_frames)
    rate = float(np.mean(ok))
    print(f"[expert] {task} (start jitter {start_jitter} rad): {sum(ok)}/{n} successful "
          f"({100 * rate:.0f} %, goal >= 90 %); "
          f"{np.mean(frames):.0f} frames and {np.mean(secs):.1f} s per demonstration; failed seeds: "
          f"{[s for (p, s), good in zip(demo_schedule(task, n, seed), ok) if not good]}")
    return dict(task=task, n=n, successes=int(sum(ok)), rate=rate, mean_frames=float(np.mean(frames)),
                mean_seconds=float(np.mean(secs)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", action="append", choices=["ball", "peg"])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start-jitter", type=float, default=0.0, help="SimConfig.start_arm_jitter (rad)")
    args = ap.parse_args(argv)
    for task in args.task or ["ball", "peg"]:
        run(task, args.n, args.seed, args.start_jitter)
    return 0


if __name__ == "__main__":
    sys.exit(main())
