"""`make bench`: every benchmark of the project, figures and ratios measured side by side in one run."""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", choices=["sim", "labels", "policies", "closed_loop"], action="append")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = ap.parse_args(argv)
    which = args.only or ["sim", "labels", "policies", "closed_loop"]
    results: dict = {}
    work = Path(tempfile.mkdtemp(prefix="tacit_bench_"))
    episodes: list[Path] = []
    if "sim" in which or "labels" in which:
        from tacit_pipeline.common.paths import DataLayout

        from . import bench_sim

        for i, task in enumerate(("ball", "peg")):
            r = bench_sim.run(task, seed=i, out=DataLayout(work).raw_dir(task))
            results[f"sim_{task}"] = r
            episodes.append(Path(r["path"]))
    if "sim" in which:
        from . import expert_replay

        # the two episodes just simulated, replayed open loop (a few seconds each)
        results["expert_replay"] = expert_replay.run(sorted({p.parent for p in episodes}))
    if "labels" in which:
        from tacit_pipeline.labels.observation import ObservationConfig

        from . import bench_labels

        # the label chain as the assets run it (each episode's workspace crop); the open3d recipe is timed
        # on the first 100 frames of each episode and scaled to all frames (printed as such)
        results["labels"] = bench_labels.run(episodes, config=ObservationConfig(), open3d_max_frames=100)
    if "policies" in which:
        from . import bench_policies

        results["policies"] = bench_policies.run(profile="cpu")
    if "closed_loop" in which:
        from . import bench_closed_loop

        # closed-loop throughput before / after sensors on demand and lockstep, ball and fruit, in a child
        # process with one thread (OMP_NUM_THREADS=1 must precede numpy and torch)
        results["closed_loop"] = bench_closed_loop.run_subprocess()
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    sys.exit(main())
