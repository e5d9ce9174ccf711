"""Command line for the built-in simulator (docs/simulation.md; paper §IV-A: ten demonstrations per task).

    python -m tacit_pipeline.sim.cli generate --task ball --n 10 --out DIR --seed 0

writes ``n`` scripted demonstrations (by default two per placement region, regions taken
in turn) with ``format.write_episode``. Fruit and cube have 25 joint configurations: their
paper dataset is ``--n 50``, each configuration twice (Paper §IV-B); peg_grid has 9 (peg, hole)
pairs, its paper dataset ``--n 18``. ``generate_dataset`` is the same as a function
for the Dagster assets.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from tacit_pipeline.episodes.format import write_episode
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.expert import generate_demo
from tacit_pipeline.sim.families import TASKS, check_task
from tacit_pipeline.sim.placements import PLACEMENTS


def demo_schedule(task: str, n: int, seed: int) -> list[tuple[int, int]]:
    """(placement, seed) of each of ``n`` demonstrations: regions in turn, one seed each."""
    check_task(task)
    if n < 1:
        raise ValueError(f"sim {task}: field n: expected >= 1 demonstrations, got {n}")
    k = len(PLACEMENTS[task])
    return [(i % k, int(seed) + i) for i in range(n)]


def generate_dataset(task: str, root, n: int = 10, seed: int = 0, config: SimConfig | None = None,
                     progress: bool = True, on_episode=None) -> list[Path]:
    """Generate ``n`` demonstrations of ``task`` into ``root``; returns the episode paths.

    ``progress`` shows a tqdm bar; ``on_episode(i, n, path, episode)`` is called after each
    write (the Dagster asset logs through it)."""
    config = config or SimConfig()
    root = Path(root)
    paths = []
    for placement, s in tqdm(demo_schedule(task, n, seed), desc=f"sim {task}", disable=not progress, unit="demo"):
        ep = generate_demo(task, placement, s, config)
        ep.episode_id = f"sim_{task}_{len(paths):03d}_p{placement}_s{s}"
        paths.append(write_episode(root, ep))
        if on_episode is not None:
            on_episode(len(paths) - 1, n, paths[-1], ep)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tacit-sim", description="TACIT built-in MuJoCo simulator")
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="write scripted demonstrations as episode stores")
    gen.add_argument("--task", choices=TASKS, required=True)
    gen.add_argument("--n", type=int, default=10, help="number of demonstrations (default 10: two per region)")
    gen.add_argument("--out", type=Path, required=True, help="output directory")
    gen.add_argument("--seed", type=int, default=0, help="seed of the first demonstration")
    gen.add_argument("--no-noise", action="store_true", help="disable camera noise and tactile dropout")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    config = SimConfig(noise=not args.no_noise)
    paths = generate_dataset(args.task, args.out, n=args.n, seed=args.seed, config=config, progress=not args.quiet)
    print(f"wrote {len(paths)} episodes to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
