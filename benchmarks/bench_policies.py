"""Policy speed, measured side by side in one run on the same batch and machine.

Figures:
  train_samples_per_s  - A2 and TACIT training throughput (forward, backward, Adam step) at
                         batch 16 with the paper's clouds (600 camera + 900 tactile points);
                         goal: TACIT's step cost <= 1.05 x A2's.
  replan_ms            - latency of one replan (encode + 10 DDIM steps, batch 1) of the
                         given profile (goal <= 50 ms on the 2-core CPU) and of the paper profile.
  step_options         - one A1 and one TACIT training step (batch 16) of the eager fp32
                         baseline beside each speed option, side by side:
                         ms/step (min and median over interleaved rounds), the ratio to the
                         baseline, and the loss after the same steps relative to the baseline's
                         (0 = bit-identical). Options: ``pointnet_pool="max"`` (PolicyConfig),
                         ``autocast_bf16`` (TrainConfig), both, and (A1 only) the baseline at
                         2 torch threads (on this shared 2-core machine 1 thread is the regime
                         of ``make run``). torch.compile is not among them: on this CPU it took
                         about 3 min to compile an A1 step and ran it slower than eager.
  arms_step            - one A1 and one TACIT training step (batch 16, one thread) for one arm
                         beside two arms (the handover's 46-D, 600 + 1,800 points, A1 2,400,
                         two heads), and the two-arm / one-arm ratio.
Timed rounds alternate between the two policies; step cost is the minimum over rounds (the
median is reported beside it), replan latency the median.

Usage: python -m benchmarks.bench_policies [cpu|paper] [--device auto|cpu|cuda]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Callable

import torch

from policies import make_policy
from policies.step_options import STEP_OPTIONS as TRAIN_STEP_OPTIONS
from policies.synthetic import batch_stats as _stats
from policies.synthetic import synthetic_batch


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _to(batch: dict, device: torch.device) -> dict:
    return {k: (_to(v, device) if isinstance(v, dict) else v.to(device)) for k, v in batch.items()}


CPU = torch.device("cpu")


def timed_steps(p, opt, batch: dict, k: int, device: torch.device = CPU) -> float:
    """Seconds per training step (loss, backward, Adam step) over ``k`` steps of policy ``p`` on ``batch``,
    the diffusion noise seeded alike for every policy."""
    g = torch.Generator(device=device).manual_seed(0)
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(k):
        loss = p.compute_loss(batch, generator=g)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    _sync(device)
    return (time.perf_counter() - t0) / k


def train_step_seconds(names: tuple[str, ...], profile: str, device: torch.device, batch_size: int = 16,
                       steps: int = 2, rounds: int = 15) -> dict[str, dict[str, float]]:
    """Seconds per training step of each policy (min and median over rounds), rounds
    interleaved in alternating order, same batch. The min is the figure least disturbed by
    other processes on a shared machine."""
    batch = synthetic_batch("tacit", profile, batch_size)
    stats = _stats(batch)
    batch = _to(batch, device)
    runs = {}
    for name in names:
        torch.manual_seed(0)
        p = make_policy(name, profile).to(device)
        p.set_normalizer(stats)
        opt = torch.optim.Adam(p.parameters(), lr=1e-4)
        runs[name] = (p, opt)

    def step(name: str, k: int) -> float:
        return timed_steps(*runs[name], batch, k, device)

    times = interleaved_times(list(names), step, steps, rounds)
    return {name: {"min": min(v), "median": statistics.median(v)} for name, v in times.items()}


def interleaved_times(keys: list, step: Callable, steps: int, rounds: int) -> dict:
    """Seconds per step of each key over ``rounds`` rounds, the keys' order alternating between rounds (so a
    drift of the shared machine's load falls on every key alike), after one warm-up step each; the torch
    thread count is restored afterwards (``step`` may set its own)."""
    threads0 = torch.get_num_threads()
    try:
        for key in keys:
            step(key, 1)  # warm-up (the same for every key, so loss sequences stay comparable)
        times = {key: [] for key in keys}
        for r in range(rounds):
            for key in (keys if r % 2 == 0 else list(reversed(keys))):
                times[key].append(step(key, steps))
    finally:
        torch.set_num_threads(threads0)
    return times


# name -> (PolicyConfig changes, bf16 autocast, torch threads): the training-step options of
# policies.step_options at one thread, and the baseline at two threads; "baseline" is the eager fp32 step
STEP_OPTIONS: dict[str, tuple[dict, bool, int]] = {
    **{name: ({"pointnet_pool": o.pointnet_pool}, o.autocast_bf16, 1) for name, o in TRAIN_STEP_OPTIONS.items()},
    "baseline@2threads": ({}, False, 2),
}


def step_options(names: tuple[str, ...] = ("a1_dp3", "tacit"), options: tuple[str, ...] = tuple(STEP_OPTIONS),
                 profile: str = "cpu", batch_size: int = 16, steps: int = 2, rounds: int = 5) -> dict:
    """ms per training step of each (policy, option), rounds interleaved (order alternating),
    same batch and seeds; min and median over rounds, ratio to the baseline, and the relative
    loss difference from the baseline after the same sequence of steps. CPU only."""
    import dataclasses

    from policies.config import policy_config
    from policies.policy import VisuotactileDiffusionPolicy

    batch = synthetic_batch("tacit", profile, batch_size)
    stats = _stats(batch)
    runs = {}
    for i, name in enumerate(names):
        for opt_name in options:
            changes, _, threads = STEP_OPTIONS[opt_name]
            if threads != 1 and i > 0:
                continue  # the thread-count comparison on the first policy only (it is the slowest row)
            torch.manual_seed(0)
            p = VisuotactileDiffusionPolicy(dataclasses.replace(policy_config(name, profile, 1), **changes))
            p.set_normalizer(stats)
            runs[(name, opt_name)] = (p, torch.optim.Adam(p.parameters(), lr=1e-4), [])

    def step(key, k: int) -> float:
        p, opt, losses = runs[key]
        _, bf16, threads = STEP_OPTIONS[key[1]]
        torch.set_num_threads(threads)
        g = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(k):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss = p.compute_loss(batch, generator=g)["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        return (time.perf_counter() - t0) / k

    times = interleaved_times(list(runs), step, steps, rounds)
    out = {}
    for name in names:
        base = times[(name, "baseline")] if (name, "baseline") in times else None
        base_loss = runs[(name, "baseline")][2][-1] if base else None
        for opt_name in options:
            if (name, opt_name) not in times:
                continue
            v = times[(name, opt_name)]
            row = {"min_ms": 1e3 * min(v), "median_ms": 1e3 * statistics.median(v),
                   "threads": STEP_OPTIONS[opt_name][2], "final_loss": runs[(name, opt_name)][2][-1]}
            if base:
                row["speedup_min"] = min(base) / min(v)
                row["speedup_median"] = statistics.median(base) / statistics.median(v)
                row["loss_rel_diff"] = abs(row["final_loss"] - base_loss) / abs(base_loss)
            out[f"{name}/{opt_name}"] = row
    return out


def arms_step_ms(names: tuple[str, ...] = ("a1_dp3", "tacit"), profile: str = "cpu", batch_size: int = 16,
                 steps: int = 2, rounds: int = 5) -> dict:
    """ms per training step (one torch thread, the regime of side-by-side steps) of each policy for one arm
    (23-D, 600 + 900 points, A1 1,500) and two arms (46-D, 600 + 1,800, A1 2,400, two heads), rounds
    interleaved; min and median over rounds and the two-arm / one-arm ratio of the mins. CPU only."""
    runs = {}
    for name in names:
        for arms in (1, 2):
            batch = synthetic_batch(name, profile, batch_size, arms=arms)
            torch.manual_seed(0)
            p = make_policy(name, profile, arms=arms)
            p.set_normalizer(_stats(batch))
            runs[(name, arms)] = (p, torch.optim.Adam(p.parameters(), lr=1e-4), batch)

    def step(key, k: int) -> float:
        torch.set_num_threads(1)
        return timed_steps(*runs[key], k)

    times = interleaved_times(list(runs), step, steps, rounds)
    out = {}
    for name in names:
        row = {f"arms{a}_{f}_ms": 1e3 * fn(times[(name, a)]) for a in (1, 2)
               for f, fn in (("min", min), ("median", statistics.median))}
        row["two_over_one_arm"] = min(times[(name, 2)]) / min(times[(name, 1)])
        out[name] = row
    return out


def replan_ms(profile: str, device: torch.device, reps: int = 10, name: str = "tacit") -> float:
    """Median milliseconds of one ``predict_action`` (encode + DDIM steps) at batch 1."""
    batch = synthetic_batch(name, profile, 1)
    torch.manual_seed(0)
    p = make_policy(name, profile).to(device).eval()
    p.set_normalizer(_stats(batch))
    obs = _to(batch, device)["obs"]
    p.predict_action(obs)  # warm-up
    out = []
    for _ in range(reps):
        _sync(device)
        t0 = time.perf_counter()
        p.predict_action(obs)
        _sync(device)
        out.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(out)


def run(profile: str = "cpu", device: str = "auto", paper_reps: int = 3) -> dict:
    dev = torch.device("cuda" if device == "auto" and torch.cuda.is_available()
                       else ("cpu" if device == "auto" else device))
    timing = train_step_seconds(("a2_vt_fusion", "tacit"), profile, dev)
    sec = {k: v["min"] for k, v in timing.items()}
    bs = 16
    result = {
        "device": str(dev) if dev.type == "cpu" else torch.cuda.get_device_name(dev),
        "threads": torch.get_num_threads(),
        "profile": profile,
        "train_step_s": timing,
        "train_samples_per_s": {k: bs / v for k, v in sec.items()},
        "tacit_over_a2_step_cost": sec["tacit"] / sec["a2_vt_fusion"],
        "tacit_over_a2_step_cost_median": timing["tacit"]["median"] / timing["a2_vt_fusion"]["median"],
        f"replan_ms_{profile}": replan_ms(profile, dev),
    }
    if profile != "paper":
        result["replan_ms_paper"] = replan_ms("paper", dev, reps=paper_reps)
    if dev.type == "cpu":
        result["step_options"] = step_options(profile=profile)
        result["arms_step"] = arms_step_ms(profile=profile)
    print(f"policies on {result['device']} ({result['threads']} threads), profile {profile}, batch {bs}:")
    for k, v in result["train_samples_per_s"].items():
        print(f"  train {k:<14} {v:8.1f} samples/s  ({sec[k] * 1e3:.1f} ms/step min, "
              f"{timing[k]['median'] * 1e3:.1f} median)")
    print(f"  TACIT / A2 step cost  {result['tacit_over_a2_step_cost']:.3f} min-based, "
          f"{result['tacit_over_a2_step_cost_median']:.3f} median-based  (goal <= 1.05)")
    for key in (k for k in result if k.startswith("replan_ms")):
        print(f"  {key:<22} {result[key]:8.1f} ms  (batch 1, 10 DDIM steps)")
    if "step_options" in result:
        print(f"  training-step options (batch {bs}; ratio = baseline / option; "
              "loss after the same steps vs baseline):")
        for key, r in result["step_options"].items():
            print(f"    {key:<28} {r['min_ms']:7.1f} ms min {r['median_ms']:7.1f} median  "
                  f"x{r.get('speedup_min', 1):.2f} min-based x{r.get('speedup_median', 1):.2f} median-based  "
                  f"loss rel diff {r.get('loss_rel_diff', 0):.1e}"
                  f"  ({r['threads']} thread{'s' if r['threads'] > 1 else ''})")
    if "arms_step" in result:
        print(f"  one arm vs two arms (handover), batch {bs}, 1 thread:")
        for name, r in result["arms_step"].items():
            print(f"    {name:<10} one arm {r['arms1_min_ms']:7.1f} ms min {r['arms1_median_ms']:7.1f} median  "
                  f"two arms {r['arms2_min_ms']:7.1f} ms min {r['arms2_median_ms']:7.1f} median  "
                  f"x{r['two_over_one_arm']:.2f} min-based")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("profile", nargs="?", default="cpu", choices=["cpu", "paper"])
    ap.add_argument("--device", default="auto")
    args = ap.parse_args(argv)
    run(args.profile, args.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
