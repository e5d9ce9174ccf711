"""The closed-loop protocol's config (paper §IV-C, §IV-D): ``RolloutConfig``, read by the rollout loops
(``rollout``, ``lockstep``), the per-step log (``trial_log``) and the attention recorder."""
from __future__ import annotations

from dataclasses import dataclass

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.common.tasks import EVAL_SEEDS, ROBOT_RATE

DEFAULT_LOCKSTEP = 10  # trials per lockstep loop: the fastest width measured (docs/performance.md)


@dataclass(frozen=True)
class RolloutConfig:
    """Closed-loop protocol (paper §IV-C, §IV-D; "ours" where the paper leaves it open)."""

    horizon_s: float = PROTOCOL.horizon_s  # policy-execution horizon (paper)
    fps: float = ROBOT_RATE.control_hz  # control rate (paper: hardware 20 Hz; closed loop: the task's own)
    # executed actions per policy call before replanning; None: the policy's own (its ``n_action_steps``
    # attribute; closed-loop evaluation passes the checkpoint's)
    n_action_steps: int | None = None
    placements: tuple[int, ...] = (0, 1, 2, 3, 4)  # evaluated placement regions (paper: five)
    trials_per_placement: int = 2  # per session (paper)
    session_seeds: tuple[int, ...] = EVAL_SEEDS  # one per session (paper's evaluation seeds)
    active_depth: float = PROTOCOL.active_depth  # m, taxel activation depth (closed loop: the checkpoint's)
    sensed_tips: tuple[int, ...] = (0, 1, 2)  # fingertip_poses rows of thumb, index, middle
    stop_on_success: bool = True  # end the trial once success is decided (ours)
    # trials one worker steps together, the policy called once per replan on the batch of those replanning
    # (run_lockstep; 1: one trial at a time). Default: the fastest width measured (docs/performance.md)
    lockstep: int = DEFAULT_LOCKSTEP
    # which frames the camera renders (sim.env camera modes): "on_demand", only those whose image is used (the
    # replanning frames), each frame's noise from its own generator; "every_frame", every frame with those
    # generators (the same log bit for bit); "recorded", every frame from the reset's one noise stream as a
    # demonstration (the loop before sensors on demand, kept to measure it side by side)
    camera: str = "on_demand"

    @property
    def n_steps(self) -> int:
        """Actions executed over the horizon (600 at 30 s x 20 Hz)."""
        return int(round(self.horizon_s * self.fps))
