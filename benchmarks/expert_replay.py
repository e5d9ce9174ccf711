"""Expert replay on recorded simulated demonstrations.

Every episode of the given directories is reset to its placement and seed and its recorded
actions are applied open loop (``tacit_pipeline.sim.replay``); one row per episode, then a
summary per task. Floor: the replay reproduces the recorded outcome on every demonstration.

    python -m benchmarks.expert_replay data/ball/raw data/peg/raw [--camera 64x36]

The camera renders at ``--camera`` (default 64 x 36): it does not enter the physics (a test
checks that the replay is identical at another resolution), and rendering at 424 x 240
would dominate the time. Exit status 1 when an outcome differs.
"""

from __future__ import annotations

import argparse
import sys
import time


def run(roots, camera: tuple[int, int] = (64, 36)) -> dict:
    from tacit_pipeline.episodes.format import list_episodes, read_episode
    from tacit_pipeline.sim.replay import REPLAY_ARRAYS, replay_episode, small_camera

    cfg = small_camera(width=camera[0], height=camera[1])
    rows = []
    print(
        f"{'episode':<22} {'frames':>6} {'joint max':>10} {'joint end':>10} {'palm max':>9} {'obj end':>8} "
        f"{'recorded':>8} {'replayed':>8} {'s':>5}"
    )
    print(f"{'':<22} {'':>6} {'(rad)':>10} {'(rad)':>10} {'(mm)':>9} {'(mm)':>8}")
    for root in roots:
        for p in list_episodes(root):
            t0 = time.perf_counter()
            r = replay_episode(read_episode(p, arrays=REPLAY_ARRAYS), cfg)
            dt = time.perf_counter() - t0
            rows.append(r.row() | {"seconds": dt})
            print(
                f"{r.episode_id:<22} {r.n_frames:>6} {r.joint_error_max_rad:>10.2e} {r.joint_error_final_rad:>10.2e} "
                f"{r.palm_error_max_mm:>9.4f} {r.object_error_final_mm:>8.4f} {str(r.recorded_success):>8} "
                f"{str(r.replayed_success):>8} {dt:>5.1f}"
            )
    if not rows:
        raise ValueError(f"expert replay: roots {[str(r) for r in roots]}: expected recorded episodes, found none")
    summary = {}
    for task in sorted({r["task"] for r in rows}):
        tr = [r for r in rows if r["task"] == task]
        summary[task] = {
            "episodes": len(tr),
            "outcome_matches": sum(r["outcome_matches"] for r in tr),
            "recorded_success": sum(r["recorded_success"] for r in tr),
            "replayed_success": sum(r["replayed_success"] for r in tr),
            "joint_error_max_rad": max(r["joint_error_max_rad"] for r in tr),
            "palm_error_max_mm": max(r["palm_error_max_mm"] for r in tr),
            "object_error_final_max_mm": max(r["object_error_final_mm"] for r in tr),
            "seconds": sum(r["seconds"] for r in tr),
        }
        s = summary[task]
        print(
            f"[replay] {task}: outcome reproduced {s['outcome_matches']}/{s['episodes']} (recorded success "
            f"{s['recorded_success']}, replayed {s['replayed_success']}); worst joint error "
            f"{s['joint_error_max_rad']:.2e} rad, palm {s['palm_error_max_mm']:.4f} mm, final object "
            f"{s['object_error_final_max_mm']:.4f} mm; {s['seconds']:.0f} s"
        )
    return {"episodes": rows, "summary": summary}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", help="episode directories (e.g. data/ball/raw)")
    ap.add_argument("--camera", default="64x36", help="replay camera resolution WxH (not in the physics)")
    args = ap.parse_args(argv)
    try:
        w, h = (int(v) for v in args.camera.lower().split("x"))
    except ValueError:
        ap.error(f"--camera {args.camera!r}: expected WxH, e.g. 64x36")
    out = run(args.dirs, (w, h))
    if not out["episodes"]:
        print("[replay] no episodes found", file=sys.stderr)
        return 1
    return 0 if all(r["outcome_matches"] for r in out["episodes"]) else 1


if __name__ == "__main__":
    sys.exit(main())
