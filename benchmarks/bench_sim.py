"""Simulator benchmark: seconds to generate one ~20 s (400-frame) demonstration."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def run(task: str = "ball", seed: int = 0, out: Path | None = None) -> dict:
    from tacit_pipeline.episodes.format import write_episode
    from tacit_pipeline.sim.config import SimConfig
    from tacit_pipeline.sim.expert import generate_demo

    cfg = SimConfig()
    t0 = time.perf_counter()
    ep = generate_demo(task, 0, seed, cfg)
    gen = time.perf_counter() - t0
    out = Path(out or tempfile.mkdtemp(prefix="tacit_bench_"))
    t0 = time.perf_counter()
    path = write_episode(out, ep)
    write = time.perf_counter() - t0
    frames = ep.n_frames
    per400 = gen / frames * 400
    print(f"[sim] {task}: {frames} frames ({frames / ep.fps:.1f} s of demonstration) generated in {gen:.1f} s "
          f"-> {per400:.1f} s per 400 frames (goal <= 30 s, ratio {per400 / 30:.2f}); write {write:.2f} s; "
          f"success={ep.attrs.get('success')}")
    return dict(task=task, frames=frames, generate_s=gen, per_400_frames_s=per400, write_s=write, path=str(path))
