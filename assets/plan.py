"""Which selections `make run` (default), `make reproduce` (both robot-like tasks, every policy and seed),
`make curves`, `make sim` (the simulation benchmark, Tables IV and V) and `make study` (Tables IV, V and
VI at the paper's design, resumable: ``assets/study.py``, docs/study.md) materialise.

A plan is a list of stages; a stage is a list of steps that may run side by side (one
core each); a step is one `dagster asset materialize -m assets.definitions --select SEL
[--partition P]` call. Partition keys of the policy x seed assets read "<policy>|<seed>";
``ALL_EPISODES`` stands for every registered episode partition of the task, which
``run_all`` turns into one `--partition-range first...last` run once the raw step has
registered them.
"""
from __future__ import annotations

from policies.config import POLICY_NAMES
from tacit_pipeline.common.tasks import task_names
from tacit_pipeline.evaluation.blind_replay import BLIND

from .training import SEEDS

DEFAULT_POLICIES = ("a1_dp3", "a2_vt_fusion", "tacit")  # seed 1 of A1, A2 and TACIT on the robot-like tasks (make run)
CURVE_POLICIES = ("a1_dp3", "a2_vt_fusion", "tacit", "tacit_oracle")  # learning curves on ball (make curves)
SIM_POLICIES = ("a1_dp3", "a2_vt_fusion", "tacit")  # Table IV / V columns: A1, A2, TACIT, training seed 1
PLANS = ("default", "reproduce", "curves", "sim", "study")
ALL_EPISODES = "<every episode>"

Step = tuple[str, "str | None"]


def data_stages(tasks: tuple[str, ...]) -> list[list[Step]]:
    """Raw demonstrations, every episode partition (one backfill run per task), labels / coverage / set."""
    return [
        [(f"{t}/raw_demonstrations", None) for t in tasks],
        [(f"{t}/episode_labels", ALL_EPISODES) for t in tasks],  # one single-run backfill per task
        [(",".join(f"{t}/{a}" for a in ("labels", "label_coverage", "training_set")), None) for t in tasks],
    ]


def blind_steps(tasks: tuple[str, ...], heldout: bool) -> list[Step]:
    """The object-blind reference's rollouts of ``tasks`` (assets.blind: no training, one cheap step per task), its
    held-out split too where the plan rolls out held-out trials, so that every report has its row."""
    names = ("blind_rollouts", "blind_heldout_rollouts") if heldout else ("blind_rollouts",)
    return [(",".join(f"{t}/{n}" for n in names), None) for t in tasks]


def stages(name: str = "default", parts=None) -> list[list[Step]]:
    """The stages of plan ``name``; ``parts`` selects parts of the study plan (``study.PARTS``; None:
    all). The study plan here lists every step; ``run_all`` leaves out the cells already stored."""
    if name not in PLANS:
        raise ValueError(f"plan {name!r}: expected one of {PLANS}")
    if name == "study":
        from .resources import TacitSettings
        from .study import study_plan, study_settings

        return study_plan(study_settings(TacitSettings()), parts, resume=False).stages
    if parts:
        raise ValueError(f"plan {name!r}: parts select steps of the study plan only, got {parts!r}")
    benchmark, robot_like = task_names(benchmark=True), task_names(benchmark=False)  # the task registry's
    if name == "sim":  # the simulation benchmark, A1, A2, TACIT at seed 1
        out = data_stages(benchmark)
        out.append([(f"{t}/policy,{t}/rollouts,{t}/heldout_rollouts", f"{p}|1")
                    for t in benchmark for p in SIM_POLICIES])
        out.append(blind_steps(benchmark, heldout=True))
        out.append([("benchmark/report", None)])
        return out
    out = data_stages(robot_like)
    if name == "default":
        # Table II's ball and peg columns, Table III's rows and the approach table of both tasks
        out.append([(f"{t}/policy,{t}/rollouts", f"{p}|1") for t in robot_like for p in DEFAULT_POLICIES])
        out.append(blind_steps(robot_like, heldout=False))
        out.append([(f"{t}/report", None) for t in robot_like])
    elif name == "curves":
        out.append([("ball/learning_curves", p) for p in CURVE_POLICIES])
        out.append([("ball/learning_curves", BLIND.policy)])  # the object-blind row beside the curves
        out.append([("ball/report", None)])
    elif name == "reproduce":
        out.append([(f"{t}/policy,{t}/rollouts,{t}/heldout_rollouts", f"{p}|{s}")
                    for t in robot_like for p in POLICY_NAMES for s in SEEDS])
        out.append(blind_steps(robot_like, heldout=True))
        out.append([(f"{t}/report", None) for t in robot_like])
    return out
