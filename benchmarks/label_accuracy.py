"""Label accuracy on simulator data (issue floor: onset centroids within 10 mm, median, of
the true object surface), with events per demonstration and the retained-frame percentage
as §IV-C reports them (paper: ball 1.2 events and 30.2 %, peg 2.7 and 35.4 %).

    python -m benchmarks.label_accuracy [DATA_ROOT/ball/raw DATA_ROOT/peg/raw]

(no arguments: the raw directories of both tasks under ``TACIT_DATA_ROOT``, default ``data``)

The true object pose (truth/objects) is read here, by the evaluator only; the label chain
never sees it.
"""
from __future__ import annotations

import sys

import numpy as np


def run(roots) -> dict:
    from tacit_pipeline.episodes.format import list_episodes, read_episode
    from tacit_pipeline.episodes.validate import gate_episodes
    from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.tasks import surface_distance

    cfg = ObservationConfig()  # the label chain as the assets run it: each episode's workspace crop
    task_cfg = SimConfig().task
    out = {}
    for root in roots:
        dist, events, retained, total, task = [], [], 0, 0, None
        gate = gate_episodes(list_episodes(root))  # the validation gate every reader of raw episodes passes
        for line in gate.fault_lines():
            print(f"[labels] skipped: {line}")
        for p in gate.passed:
            ep = read_episode(p)
            task = ep.task
            lb = episode_labels(ep, cfg)
            events.append(lb.n_events)
            retained += int(lb.tacit_mask.sum())
            total += lb.n_frames
            for e, m in zip(lb.events[0], lb.onset_centroids[0]):
                dist.append(float(surface_distance(ep.task, ep.objects[e.start, 0], m[None], task_cfg)[0]))
        d = 1000 * np.asarray(dist)
        out[task] = dict(episodes=len(events), events_per_demo=float(np.mean(events)),
                         retained_percent=100.0 * retained / max(total, 1), onset_median_mm=float(np.median(d)),
                         onset_max_mm=float(d.max()))
        print(f"[labels] {task}: {len(events)} demos, {np.mean(events):.1f} events/demo, "
              f"{100.0 * retained / max(total, 1):.1f} % frames retained; onset centroid to true surface "
              f"median {np.median(d):.1f} mm (goal <= 10), max {d.max():.1f} mm")
    return out


if __name__ == "__main__":
    import os

    from tacit_pipeline.common.paths import DataLayout

    layout = DataLayout(os.environ.get("TACIT_DATA_ROOT", DataLayout.root))
    run(sys.argv[1:] or [layout.raw_dir(task) for task in ("ball", "peg")])
