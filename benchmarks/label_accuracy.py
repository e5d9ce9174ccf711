"""Label accuracy and label coverage on simulator data (issue floors: onset centroids within
10 mm, median, of the true object surface; events per demonstration, retained frames and
covered demonstrations as §IV-C reports them, beside the paper's real ball and peg figures:
ball 12 events in 10 demonstrations (1.2), 1,187/3,925 frames retained (30.2 %), peg 27
(2.7) and 1,623/4,591 (35.4 %), all ten demonstrations covered).

    python -m benchmarks.label_accuracy [--theta-on N] [DATA_ROOT/ball/raw DATA_ROOT/fruit/raw ...]

(no directories: the raw directories of ball and peg under ``TACIT_DATA_ROOT``, default ``data``)

Each task's events use its θ_on default (``labels.contact.task_event_config``: 5 for ball and
peg, 20 for fruit, cube and peg_grid); ``--theta-on`` overrides it for every task. With two objects
(fruit, cube) an onset centroid is scored against the nearest object's surface.

Two-arm episodes (handover, Paper §IV "Simulation": "one attention head per hand, each supervised
only on frames before that hand's next contact"): the chain runs per hand; the task line sums both
hands, and one line per hand reports that hand's events per demonstration, retained frames (of
its T frames), covered demonstrations and onset-centroid distance to the jug's true surface.

The true object poses (truth/objects) are read here, by the evaluator only; the label chain
never sees them.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

# the paper's real-robot label coverage (§IV-C): events, demonstrations, retained / total frames
PAPER_COVERAGE = {"ball": (12, 10, 1187, 3925), "peg": (27, 10, 1623, 4591)}


def paper_line() -> str:
    return "; ".join(f"{t} {e / n:.1f} events/demo, {r}/{f} frames ({100 * r / f:.1f} %), {n}/{n} demos covered"
                     for t, (e, n, r, f) in PAPER_COVERAGE.items())


def run(roots, theta_on: float | None = None) -> dict:
    from tacit_pipeline.episodes.format import list_episodes, read_episode
    from tacit_pipeline.episodes.validate import gate_episodes
    from tacit_pipeline.labels.contact import task_event_config
    from tacit_pipeline.labels.coverage import label_coverage
    from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.tasks import nearest_surface_distance

    base = ObservationConfig()  # the label chain as the assets run it: each episode's workspace crop
    task_cfg = SimConfig().task
    out = {}
    print(f"[labels] paper (real robot): {paper_line()}")
    for root in roots:
        dist, labels, task, cfg = [], [], None, base
        hand_dist: dict[int, list[float]] = {}
        gate = gate_episodes(list_episodes(root))  # the validation gate every reader of raw episodes passes
        for line in gate.fault_lines():
            print(f"[labels] skipped: {line}")
        for p in gate.passed:
            ep = read_episode(p)
            task = ep.task
            events = task_event_config(task, base.events)
            if theta_on is not None:
                events = dataclasses.replace(events, theta_on=theta_on)
            cfg = dataclasses.replace(base, events=events)
            lb = episode_labels(ep, cfg)
            labels.append(lb)
            for h in range(lb.arms):
                for e, m in zip(lb.events[h], lb.onset_centroids[h]):
                    d_h = float(nearest_surface_distance(ep.task, ep.objects[e.start], m[None], task_cfg)[0])
                    dist.append(d_h)
                    hand_dist.setdefault(h, []).append(d_h)
        if not labels:
            print(f"[labels] {root}: no episode passed the gate")
            continue
        cov = label_coverage(labels).loc["tacit"]
        d = 1000 * np.asarray(dist) if dist else np.array([np.nan])
        multi = sum(lb.n_events > 1 for lb in labels)
        out[task] = dict(episodes=len(labels), fps=labels[0].fps, theta_on=cfg.events.theta_on,
                         events_total=int(cov.events_total), events_per_demo=float(cov.events_per_demo),
                         demos_with_several_events=int(multi), frames_retained=int(cov.frames_retained),
                         frames_total=int(cov.frames_total), retained_percent=float(cov.retained_percent),
                         demos_covered=int(cov.demos_covered), low_peak_frames=int(cov.low_peak_frames),
                         onset_median_mm=float(np.median(d)), onset_max_mm=float(np.max(d)))
        print(f"[labels] {task} ({labels[0].fps:g} Hz, θ_on {cfg.events.theta_on:g}): {len(labels)} demos, "
              f"{int(cov.events_total)} events ({cov.events_per_demo:.1f}/demo; {multi}/{len(labels)} demos with "
              f"more than one), {int(cov.frames_retained)}/{int(cov.frames_total)} frames retained "
              f"({cov.retained_percent:.1f} %), {int(cov.demos_covered)}/{len(labels)} demos covered, "
              f"{int(cov.low_peak_frames)} retained frames with aligned peak < η; onset centroid to the nearest "
              f"true surface median {np.median(d):.1f} mm (goal <= 10), max {np.max(d):.1f} mm")
        if labels[0].arms > 1:
            out[task]["hands"] = hand_rows(labels, hand_dist)
            for h, r in enumerate(out[task]["hands"]):
                print(f"[labels] {task} hand {h}: {r['events_total']} events ({r['events_per_demo']:.1f}/demo), "
                      f"{r['frames_retained']}/{r['frames_total']} frames retained ({r['retained_percent']:.1f} %), "
                      f"{r['demos_covered']}/{len(labels)} demos covered; onset centroid to the true surface "
                      f"median {r['onset_median_mm']:.1f} mm, max {r['onset_max_mm']:.1f} mm")
    return out


def hand_rows(labels, hand_dist: dict[int, list[float]]) -> list[dict]:
    """Per hand of two-arm labels: events, TACIT-retained frames (of the hand's T frames per demo), covered
    demonstrations (the hand has retained frames) and onset-centroid distances (mm) to the true surface."""
    rows = []
    for h in range(labels[0].arms):
        events = sum(len(lb.events[h]) for lb in labels)
        retained = int(sum(np.count_nonzero(lb.tacit_mask[h]) for lb in labels))
        total = int(sum(lb.n_frames for lb in labels))
        d = 1000 * np.asarray(hand_dist.get(h) or [np.nan])
        rows.append(dict(events_total=int(events), events_per_demo=events / len(labels), frames_retained=retained,
                         frames_total=total, retained_percent=100.0 * retained / total,
                         demos_covered=int(sum(bool(np.any(lb.tacit_mask[h])) for lb in labels)),
                         onset_median_mm=float(np.median(d)), onset_max_mm=float(np.max(d))))
    return rows


def main(argv: list[str] | None = None) -> int:
    import os

    from tacit_pipeline.common.paths import DataLayout

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="*", help="raw episode directories (default: ball and peg under TACIT_DATA_ROOT)")
    ap.add_argument("--theta-on", type=float, default=None, help="θ_on (cells) for every task instead of its default")
    args = ap.parse_args(argv)
    layout = DataLayout(os.environ.get("TACIT_DATA_ROOT", DataLayout.root))
    run(args.roots or [layout.raw_dir(task) for task in ("ball", "peg")], args.theta_on)
    return 0


if __name__ == "__main__":
    sys.exit(main())
