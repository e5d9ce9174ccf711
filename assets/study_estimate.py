"""The study's time estimate: measured per-step figures, and what a plan step costs at them.

Every input is one named measurement below with the command or run that measured it; nothing else
enters the estimate. It is an upper bound on the closed loop (every trial is counted at its whole
horizon, as a failing trial runs; a success stops early) and omits what was not measured: a Dagster
step's start-up, an evaluation session's env build and policy trace, trial resets. Rates measured on
one machine under one load hold there only; `make bench` measures them again on another.
"""
from __future__ import annotations

from dataclasses import dataclass

from .plan import ALL_EPISODES, Step
from .resources import TacitSettings


@dataclass(frozen=True)
class Measured:
    """One measured figure: its value, unit and where it comes from (the command that measured it)."""

    value: float
    unit: str
    source: str


_FRUIT_RUN = ("`make sim`'s estimate inputs, measured on fruit at the 424 x 240 camera, `cpu` profile, 2-core machine "
              "under a load average of 2.6-3.8 (README 'Time of make sim')")
_HANDOVER_RUN = ("`make sim`'s estimate inputs, measured on handover at the 424 x 240 camera, `cpu` profile, 2-core "
                 "machine (README 'Time of make sim', handover row)")
_MAKE_RUN = "`make run` from a fresh clone on the 2-core machine (README 'Latest results': stage times)"
_MAKE_RUN_2 = ("`make run` from a fresh clone (ball and peg, three steps side by side) on a 2-core AMD EPYC "
               "with AVX-512, docs/reproducibility.md")
MEASURED: dict[str, Measured] = {
    "ball_control_step_s": Measured(
        0.0030, "core-s per closed-loop control step, TACIT (camera on demand, 10 trials in lockstep), one thread",
        _MAKE_RUN_2 + ": TACIT ball's 30 trials, 18,030 control steps in 81 s wall beside two other steps "
        "(x 2/3 of a core), session start-up included"),
    "fruit_control_step_s": Measured(
        0.0264, "s per closed-loop control step (2 fruit trials of 4 s, 242 steps in 6.4 s), one thread",
        _FRUIT_RUN),
    "handover_control_step_s": Measured(
        0.0442, "s per closed-loop control step (TACIT, 120 steps of 4 s in 5.3 s), one thread", _HANDOVER_RUN),
    "train_step_s_a1": Measured(0.21, "core-s per training step, A1, batch 16, one thread, one arm",
                                _MAKE_RUN_2 + ": ball A1, 1,950 steps in 615 s wall beside two other steps (x 2/3 of a "
                                "core); the ball learning curve to 8,000 steps gave the same (0.207)"),
    "train_step_s_tacit": Measured(0.22, "core-s per training step, TACIT, batch 16, one thread, one arm",
                                   _MAKE_RUN_2 + ": ball TACIT, 1,950 steps in 651 s wall beside two other steps "
                                   "(x 2/3 of a core); the learning curve gave 0.211"),
    "two_arm_train_factor": Measured(
        1.73, "two-arm / one-arm training-step time (largest of 1.53-1.73)",
        "three runs of `make bench`'s `arms_step` (synthetic batch 16, one thread, idle machine)"),
    "ball_raw_demo_s": Measured(10.8, "s per simulated ball demonstration with its expert replay "
                                      "(raw stage 1.8 min for 10)", _MAKE_RUN),
    "ball_episode_labels_s": Measured(4.2, "s per ball episode's labels (episode partitions 0.7 min for 10)",
                                      _MAKE_RUN),
    "ball_aggregates_s": Measured(36.0, "s for ball's labels, coverage and training set (0.6 min)", _MAKE_RUN),
    "fruit_raw_demo_s": Measured(14.6, "s per simulated fruit demonstration (2 in 29.2 s)", _FRUIT_RUN),
    "expert_replay_s": Measured(1.0, "s per demonstration replayed open loop",
                                "`python -m benchmarks.expert_replay data/ball/raw data/peg/raw` (README: about 1 s "
                                "each)"),
    "fruit_episode_labels_s": Measured(7.3, "s per fruit episode's labels", _FRUIT_RUN),
    "fruit_aggregates_s_per_episode": Measured(7.95, "s per episode of labels, coverage and training set "
                                                     "(15.9 s for 2 episodes, partitions reused)", _FRUIT_RUN),
    "handover_raw_demo_s": Measured(22.5, "s per simulated handover demonstration (2 in 45 s)", _HANDOVER_RUN),
    "handover_episode_labels_s": Measured(7.0, "s per handover episode's labels (about 7 s)", _HANDOVER_RUN),
    "report_s": Measured(18.0, "s for a report step (0.3 min)", _MAKE_RUN),
}
# which measured rates a task's steps use: its own where measured, else the named task's (stated in --list)
CONTROL_STEP = {"ball": "ball_control_step_s", "fruit": "fruit_control_step_s", "cube": "fruit_control_step_s",
                "peg_grid": "fruit_control_step_s", "handover": "handover_control_step_s"}
RAW_DEMO = {"ball": "ball_raw_demo_s", "fruit": "fruit_raw_demo_s", "cube": "fruit_raw_demo_s",
            "peg_grid": "fruit_raw_demo_s", "handover": "handover_raw_demo_s"}
EPISODE_LABELS = {"ball": "ball_episode_labels_s", "fruit": "fruit_episode_labels_s",
                  "cube": "fruit_episode_labels_s", "peg_grid": "fruit_episode_labels_s",
                  "handover": "handover_episode_labels_s"}
# A1's step was measured apart; A2, A2.5 and TACIT-contact train TACIT's network or a smaller one (no attention
# head), so they are counted at TACIT's measured rate
TRAIN_STEP = {"a1_dp3": "train_step_s_a1"}
TRAIN_STEP_DEFAULT = "train_step_s_tacit"
RAW_WITH_REPLAY = ("ball",)  # tasks whose measured raw time includes the expert replay
AGGREGATES_PER_STEP = {"ball": "ball_aggregates_s"}  # measured for the whole step; others per episode
AGGREGATES_PER_EPISODE = "fruit_aggregates_s_per_episode"


def rate(name: str) -> float:
    return MEASURED[name].value


@dataclass(frozen=True)
class Estimate:
    """Core-seconds of one step at the measured rates, and how they were counted (``basis``); ``None``
    seconds: no measurement covers the step."""

    seconds: float | None
    basis: str


def _ms(name: str) -> str:
    return f"{1000 * rate(name):.1f} ms"


def training_estimate(settings: TacitSettings, task: str, policy: str) -> Estimate:
    from .stored_runs import arms, planned_train_config

    steps = planned_train_config(settings).total_steps
    name = TRAIN_STEP.get(policy, TRAIN_STEP_DEFAULT)
    per = rate(name) * (rate("two_arm_train_factor") if arms(task) == 2 else 1.0)
    factor = f" x {rate('two_arm_train_factor'):.2f} (two arms)" if arms(task) == 2 else ""
    return Estimate(steps * per, f"training {steps:,} steps x {rate(name):.2f} s{factor}")


def rollout_estimate(settings: TacitSettings, task: str, policy: str, seed: int, split: str) -> Estimate:
    from .stored_runs import expected_run

    run = expected_run(settings, task, policy, seed, split)
    name = CONTROL_STEP.get(task)
    if name is None:
        return Estimate(None, f"{split}: {run.trials} trials, no measured control-step time for {task}")
    return Estimate(run.trials * run.horizon_steps * rate(name),
                    f"{split} {run.trials} trials x {run.horizon_steps} steps x {_ms(name)}")


def blind_estimate(settings: TacitSettings, selection: str) -> Estimate:
    """An object-blind reference step (``assets.blind``): its trials at the measured control-step time (an upper
    bound: the replay costs no policy time), after raw demonstrations where the step simulates them."""
    from tacit_pipeline.evaluation.blind_replay import BLIND

    from .blind import BLIND_SPLITS
    from .stored_runs import planned_design

    parts = []
    for key in selection.split(","):
        task, _, name = key.partition("/")
        if name == "raw_demonstrations":
            parts.append(data_estimate(settings, key))
            continue
        design = planned_design(settings, task, BLIND.design_policy, BLIND_SPLITS[name])
        trials = len(design["placements"]) * design["trials_per_placement"] * len(design["session_seeds"])
        steps = int(round(design["horizon_s"] * design["control_rate_hz"]))
        rate_name = CONTROL_STEP.get(task)
        if rate_name is None:
            return Estimate(None, f"{BLIND_SPLITS[name]}: {trials} trials, no measured control-step time for {task}")
        parts.append(Estimate(trials * steps * rate(rate_name), f"blind {BLIND_SPLITS[name]} {trials} trials x "
                                                                 f"{steps} steps x {_ms(rate_name)}"))
    if any(p.seconds is None for p in parts):
        return Estimate(None, "; ".join(p.basis for p in parts))
    return Estimate(sum(p.seconds for p in parts), " + ".join(p.basis for p in parts))


def data_estimate(settings: TacitSettings, selection: str) -> Estimate:
    """A data step of ``plan.data_stages``: raw demonstrations, the episode-labels backfill, or labels,
    coverage and training set."""
    task, asset = selection.split(",")[0].split("/")
    n = settings.demos(task)
    if task not in RAW_DEMO:
        return Estimate(None, f"{task}: no measured data rates")
    if asset == "raw_demonstrations":
        replay = rate("expert_replay_s") if settings.expert_replay and task not in RAW_WITH_REPLAY else 0.0
        per = f"({rate(RAW_DEMO[task]):.1f} s + {replay:.1f} s replay)" if replay else f"{rate(RAW_DEMO[task]):.1f} s"
        return Estimate(n * (rate(RAW_DEMO[task]) + replay), f"{n} demonstrations x {per}")
    if asset == "episode_labels":
        return Estimate(n * rate(EPISODE_LABELS[task]), f"{n} episodes x {rate(EPISODE_LABELS[task]):.1f} s")
    if task in AGGREGATES_PER_STEP:
        name = AGGREGATES_PER_STEP[task]
        return Estimate(rate(name), f"{rate(name):.0f} s as measured")
    return Estimate(n * rate(AGGREGATES_PER_EPISODE), f"{n} episodes x {rate(AGGREGATES_PER_EPISODE):.2f} s")


def step_estimate(settings: TacitSettings, step: Step, trained: bool = False) -> Estimate:
    """Core-seconds of one plan step (``trained``: the checkpoint exists here, training resumes at once)."""
    from .study import rollout_cells

    selection, partition = step
    if "/blind_" in selection:
        return blind_estimate(settings, selection)
    if selection.endswith("/report"):
        return Estimate(rate("report_s"), f"report {rate('report_s'):.0f} s")
    cells = rollout_cells(selection, partition)
    if not cells:
        if partition is None or partition == ALL_EPISODES:
            return data_estimate(settings, selection)
        return Estimate(None, "not a step the study estimate covers")
    task, policy, seed = cells[0][:3]
    parts = [Estimate(0.0, "checkpoint present") if trained else training_estimate(settings, task, policy)]
    parts += [rollout_estimate(settings, task, policy, seed, split) for *_, split in cells]
    if any(p.seconds is None for p in parts):
        return Estimate(None, "; ".join(p.basis for p in parts))
    return Estimate(sum(p.seconds for p in parts), " + ".join(p.basis for p in parts))


def wall_seconds(stage_seconds: list[list[float]], parallel: int) -> float:
    """Wall time of stages run one after another, each stage's steps ``parallel`` at a time on as many
    cores: per stage the larger of its core-seconds over ``parallel`` and its longest step."""
    return sum(max(sum(s) / max(1, parallel), max(s)) for s in stage_seconds if s)


def measurements_text() -> list[str]:
    """One line per measurement the estimate uses: name, value, unit, source."""
    return [f"{k} = {m.value:g}: {m.unit}; {m.source}" for k, m in MEASURED.items()]
