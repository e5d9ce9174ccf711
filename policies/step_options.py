"""Speed options of the CPU training step, and the rule that picks one on the machine that runs
(docs/performance.md, "Training-step options").

Options (``STEP_OPTIONS``): the eager fp32 ``baseline``; ``max_pool`` (``PolicyConfig.pointnet_pool="max"``:
DP3's torch.max pooling, the same forward, a backward without amax's tie-mask copies); ``bf16``
(``TrainConfig.autocast_bf16``: forward and loss under bfloat16 autocast); both. Each one changes the weights
a run ends with (bf16 rounding; the gradient on exact ties), so it is part of the checkpoint's identity (the
``TrainConfig`` and its ``PolicyConfig``), of a stored run's settings and of the run profile's directory name:
a table never pools runs of two options into one cell.

The rule, written down before the side-by-side learning curve ran:

- An option is *eligible* where a side-by-side learning curve (the same task, policy, training seed, budgets,
  schedule and trial design as the baseline's curve) shows closed-loop results not worse
  (``curve_not_worse``): at the largest budget, successes (ball: placed) and lifted each at least the
  baseline's minus ``CurveRule.margin`` trials, and at no snapshot fewer successes than the baseline with a
  two-sided Fisher p below ``CurveRule.alpha``. ``ELIGIBLE`` lists the options that passed, with the curve
  that showed it.
- ``auto`` takes the eligible option with the largest speed-up measured on this CPU (``measure_speedups``:
  one training step, batch 16, one thread, the minimum over interleaved rounds), where that speed-up is at
  least ``MIN_SPEEDUP``; otherwise the baseline. With no eligible option ``auto`` is the baseline and
  nothing is measured.
- Threads: one torch thread per training process where steps run side by side (``run_all`` sets
  OMP_NUM_THREADS=1: three steps on two cores, a second thread per process only oversubscribes them);
  torch's default (every core) for a step run alone.
"""
from __future__ import annotations

import dataclasses
import statistics
import time
from dataclasses import dataclass

AUTO = "auto"
BASELINE = "baseline"


@dataclass(frozen=True)
class StepOption:
    """What one option sets: the PointNet pooling and bf16 autocast of the training step."""

    pointnet_pool: str = "amax"
    autocast_bf16: bool = False


STEP_OPTIONS: dict[str, StepOption] = {
    BASELINE: StepOption(),
    "max_pool": StepOption(pointnet_pool="max"),
    "bf16": StepOption(autocast_bf16=True),
    "max_pool+bf16": StepOption(pointnet_pool="max", autocast_bf16=True),
}

MIN_SPEEDUP = 1.10  # auto takes an eligible option only where it is at least this much faster here


@dataclass(frozen=True)
class CurveRule:
    """``curve_not_worse``'s thresholds (ours, fixed before the curve ran)."""

    margin: int = 2  # trials of the largest budget's success and stage the option may trail the baseline by
    alpha: float = 0.05  # a snapshot with fewer successes at a two-sided Fisher p below this fails the option
    stage: str = "stage_lifted"  # the intermediate stage held to the margin (ball: lifted)


# option -> the side-by-side curve that showed it not worse (``curve_not_worse``); only these may be chosen.
# max_pool+bf16: TACIT on ball, seed 1, 8,000-step cosine, snapshots 2k/4k/8k of 20 trials, against the baseline's
# curve of the same design (reports/ball/learning_curves/relative_8k.csv): placed 1/5/7 against 1/7/6, lifted
# 8/18/20 against 5/13/19 (tests/test_step_options.py recomputes the verdict from the committed tables)
ELIGIBLE: dict[str, str] = {
    "max_pool+bf16": "reports/ball/learning_curves/tacit_max_pool_bf16_8k.csv against relative_8k.csv (tacit)",
}


def option_of(knobs: dict) -> str:
    """The option a training run used, from its identity's knobs (``checkpoint.identity_knobs``: ``autocast_bf16``
    and ``policy.pointnet_pool``); ``custom`` where no option sets them so."""
    found = StepOption(pointnet_pool=str((knobs.get("policy") or {}).get("pointnet_pool", "amax")),
                       autocast_bf16=bool(knobs.get("autocast_bf16", False)))
    return next((name for name, o in STEP_OPTIONS.items() if o == found), "custom")


def check_option(name: str) -> str:
    if name != AUTO and name not in STEP_OPTIONS:
        raise ValueError(f"train step option {name!r}: expected {AUTO} or one of {', '.join(STEP_OPTIONS)}")
    return name


def apply_step_option(cfg, name: str):
    """``cfg`` (a ``TrainConfig``) with option ``name`` (one of ``STEP_OPTIONS``) set on it and its policy."""
    opt = STEP_OPTIONS[check_option(name)]
    policy = dataclasses.replace(cfg.policy, pointnet_pool=opt.pointnet_pool).validate()
    return dataclasses.replace(cfg, policy=policy, autocast_bf16=opt.autocast_bf16).validate()


def curve_not_worse(option: list[dict], baseline: list[dict], rule: CurveRule = CurveRule()) -> tuple[bool, str]:
    """The curve rule over the rows of two learning-curve tables (``learning_curve.csv``: ``steps``, ``trials``,
    ``success`` and the stage ``rule.stage``), an option's and the baseline's at the same budgets: True where
    the option is not worse, with the reason in one line."""
    from scipy.stats import fisher_exact

    base = {int(r["steps"]): r for r in baseline}
    opt = {int(r["steps"]): r for r in option}
    if not opt or set(opt) != set(base):
        return False, f"budgets {sorted(opt)} against the baseline's {sorted(base)}: expected the same budgets"
    for steps in sorted(opt):
        o, b = opt[steps], base[steps]
        n = int(o["trials"])
        if n != int(b["trials"]):
            return False, f"{steps} steps: {n} trials against {int(b['trials'])}: expected the same design"
        k_o, k_b = int(o["success"]), int(b["success"])
        if k_o < k_b:
            p = fisher_exact([[k_o, n - k_o], [k_b, n - k_b]])[1]
            if p < rule.alpha:
                return False, f"{steps} steps: success {k_o} against {k_b} (Fisher p = {p:.3f})"
    last = max(opt)
    for col in ("success", rule.stage):
        if int(opt[last][col]) < int(base[last][col]) - rule.margin:
            return False, (f"{last} steps: {col} {int(opt[last][col])} against {int(base[last][col])}: expected at "
                           f"least {int(base[last][col]) - rule.margin}")
    return True, (f"{last} steps: success {int(opt[last]['success'])} against {int(base[last]['success'])}, "
                  f"{rule.stage} {int(opt[last][rule.stage])} against {int(base[last][rule.stage])} of "
                  f"{int(opt[last]['trials'])}; no snapshot significantly worse")


def choose_step_option(speedups: dict[str, float], eligible=None, min_speedup: float = MIN_SPEEDUP) -> str:
    """``auto``'s choice: the eligible option (``ELIGIBLE``) with the largest measured speed-up over the
    baseline where it is at least ``min_speedup``; else the baseline."""
    eligible = ELIGIBLE if eligible is None else eligible
    best = max(((v, k) for k, v in speedups.items() if k in eligible), default=None)
    return best[1] if best is not None and best[0] >= min_speedup else BASELINE


def measure_speedups(options, policy: str = "tacit", profile: str = "cpu", batch_size: int = 16,
                     rounds: int = 5, steps: int = 2) -> dict[str, float]:
    """Speed-up over the baseline of one training step of ``policy`` under each option, on this CPU: one torch
    thread, a synthetic batch with the paper's cloud sizes, rounds interleaved in alternating order, the
    minimum per option (the figure a shared machine disturbs least)."""
    import torch

    from .config import policy_config
    from .policy import VisuotactileDiffusionPolicy
    from .synthetic import batch_stats, synthetic_batch

    names = [BASELINE] + [o for o in options if o != BASELINE]
    batch = synthetic_batch(policy, profile, batch_size)
    runs = {}
    for name in names:
        torch.manual_seed(0)
        p = VisuotactileDiffusionPolicy(dataclasses.replace(policy_config(policy, profile, 1),
                                                            pointnet_pool=STEP_OPTIONS[name].pointnet_pool))
        p.set_normalizer(batch_stats(batch))
        runs[name] = (p, torch.optim.Adam(p.parameters(), lr=1e-4))

    def step(name: str, k: int) -> float:
        p, opt = runs[name]
        g = torch.Generator().manual_seed(0)
        t0 = time.perf_counter()
        for _ in range(k):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=STEP_OPTIONS[name].autocast_bf16):
                loss = p.compute_loss(batch, generator=g)["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return (time.perf_counter() - t0) / k

    threads0 = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for name in names:
            step(name, 1)  # warm-up
        times = {name: [] for name in names}
        for r in range(rounds):
            for name in (names if r % 2 == 0 else names[::-1]):
                times[name].append(step(name, steps))
    finally:
        torch.set_num_threads(threads0)
    base = min(times[BASELINE])
    return {name: base / min(v) for name, v in times.items() if name != BASELINE} | \
        {f"{name}_median": statistics.median(times[BASELINE]) / statistics.median(v)
         for name, v in times.items() if name != BASELINE}


def resolve_step_option(name: str, measure=measure_speedups) -> tuple[str, dict[str, float]]:
    """The option a run uses for setting ``name`` and the speed-ups measured to choose it: a named option is
    itself (nothing measured); ``auto`` is ``choose_step_option`` over the eligible options' speed-ups on this
    CPU (none eligible: the baseline, nothing measured)."""
    if check_option(name) != AUTO:
        return name, {}
    if not ELIGIBLE:
        return BASELINE, {}
    speedups = measure(tuple(ELIGIBLE))
    return choose_step_option({k: v for k, v in speedups.items() if k in STEP_OPTIONS}), speedups


def machine_key() -> dict:
    """What a measured choice holds for: this CPU (model and the ISA flags that decide bf16's speed), its
    logical cores and the torch version."""
    from tacit_pipeline.common.provenance import cpu_info, torch_version

    cpu = cpu_info()
    return {"cpu": cpu["model"], "isa": list(cpu["isa"]), "cores": cpu["logical_cores"], "torch": torch_version()}


def machine_choice(path, name: str, measure=measure_speedups) -> str:
    """``resolve_step_option`` of ``name``, with an ``auto`` choice kept in the JSON file ``path`` for this machine
    (``machine_key``) and these eligible options: measured once, so that every process of a study (its planner,
    each training step) reads the same option and the checkpoints and stored runs agree. Written atomically."""
    import fcntl
    import json
    from pathlib import Path

    from tacit_pipeline.common.atomic import atomic_write_bytes

    if check_option(name) != AUTO or not ELIGIBLE:
        return resolve_step_option(name, measure)[0]
    path, key = Path(path), {**machine_key(), "eligible": sorted(ELIGIBLE)}

    def kept() -> str | None:
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return record["chosen"] if record.get("key") == key and record.get("chosen") in STEP_OPTIONS else None

    if (chosen := kept()) is not None:
        return chosen
    path.parent.mkdir(parents=True, exist_ok=True)
    # steps starting side by side: the first measures, the others wait on its lock file and read its choice
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        if (chosen := kept()) is not None:
            return chosen
        chosen, speedups = resolve_step_option(name, measure)
        record = {"key": key, "speedups": speedups, "min_speedup": MIN_SPEEDUP, "chosen": chosen}
        atomic_write_bytes(path, (json.dumps(record, indent=1) + "\n").encode())
    return chosen
