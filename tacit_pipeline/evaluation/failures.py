"""The paper's failure categories of one trial (§IV-D, §V-A: read from video there; here derived from the stages
the trial's log records): ``last_stage`` names the furthest stage of the task's chain reached and
``failure_category`` sorts a failed trial into wrong location (pre-arrival), not secured, not completed or out
of time while holding. The stage chains and the secured stages are the simulator's (``sim.stages``); the rules
are in ``docs/evaluation.md``."""
from __future__ import annotations

from tacit_pipeline.sim.stages import SECURED_STAGES, STAGE_CHAINS

# the paper's failure categories (§IV-D, §V-A: from video there; here from the stages), for a failed trial
FAILURE_CATEGORIES = ("wrong_location", "not_secured", "not_completed", "out_of_time_holding", "unstaged")


def last_stage(task: str, stages: dict) -> str | None:
    """The last stage along the task's chain (``sim.stages.STAGE_CHAINS``) a trial reached, ``"none"`` when it
    reached none, or None when ``stages`` (name -> bool) lacks one of the chain's stages."""
    chain = STAGE_CHAINS.get(task)
    if chain is None or any(s not in stages for s in chain):
        return None
    hit = [s for s in chain if bool(stages[s])]
    return hit[-1] if hit else "none"


def failure_category(task: str, reached: bool, success: bool, stages: dict, held_at_end: bool | None) -> str:
    """Failure category of one trial (Paper §IV-D/§V-A, derived from the stages; ours in detail):
    ``"success"``; ``"wrong_location"`` (pre-arrival: the palm never within ``EvalConfig.reach_radius`` in the
    reach window, as ``metrics.failure_phase``); after arrival ``"not_secured"`` (no stage of
    ``sim.stages.SECURED_STAGES[task]`` reached: the hand reached the grasp region but never secured the object),
    ``"out_of_time_holding"`` (secured, and at the trial's last frame a hand still holds an object:
    ``held_at_end``, the horizon ran out during the grasp), ``"not_completed"`` (secured, let go, not placed /
    inserted); ``"unstaged"`` when the trial's log lacks the stages or contacts these need (a post-arrival
    failure left unsplit)."""
    if success:
        return "success"
    if not reached:
        return "wrong_location"
    secured = SECURED_STAGES.get(task)
    if secured is None or any(s not in stages for s in secured):
        return "unstaged"
    if not any(bool(stages[s]) for s in secured):
        return "not_secured"
    if held_at_end is None:
        return "unstaged"
    return "out_of_time_holding" if held_at_end else "not_completed"
