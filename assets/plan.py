"""Which selections `make run` (default) and `make reproduce` (the full study) materialise.

A plan is a list of stages; a stage is a list of steps that may run side by side (one
core each); a step is one `dagster asset materialize -m assets.definitions --select SEL
[--partition P]` call. Partition keys of the policy x seed assets read "<policy>|<seed>";
``ALL_EPISODES`` stands for every registered episode partition of the task, which
``run_all`` turns into one `--partition-range first...last` run once the raw step has
registered them (issue 11).
"""
from __future__ import annotations

from policies.config import POLICY_NAMES

from .resources import TASKS
from .training import SEEDS

DEFAULT_POLICIES = ("a1_dp3", "a2_vt_fusion", "tacit")  # seed 1 of A1, A2 and TACIT on ball (issue #4)
CURVE_POLICIES = ("a1_dp3", "a2_vt_fusion", "tacit", "tacit_oracle")  # learning curves on ball (issue #8)
PLANS = ("default", "reproduce", "curves")
ALL_EPISODES = "<every episode>"

Step = tuple[str, "str | None"]


def stages(name: str = "default") -> list[list[Step]]:
    out: list[list[Step]] = [
        [(f"{t}/raw_demonstrations", None) for t in TASKS],
        [(f"{t}/episode_labels", ALL_EPISODES) for t in TASKS],  # one single-run backfill per task
        [(",".join(f"{t}/{a}" for a in ("labels", "label_coverage", "training_set")), None) for t in TASKS],
    ]
    if name == "default":
        out.append([("ball/policy,ball/rollouts", f"{p}|1") for p in DEFAULT_POLICIES])
        out.append([("ball/report", None)])
    elif name == "curves":
        out.append([("ball/learning_curves", p) for p in CURVE_POLICIES])
        out.append([("ball/report", None)])
    elif name == "reproduce":
        out.append([(f"{t}/policy,{t}/rollouts,{t}/heldout_rollouts", f"{p}|{s}")
                    for t in TASKS for p in POLICY_NAMES for s in SEEDS])
        out.append([(f"{t}/report", None) for t in TASKS])
    else:
        raise ValueError(f"plan {name!r}: expected one of {PLANS}")
    return out
