"""Closed loop from a demonstration's start (Paper §IV-D closed-loop protocol).

A policy is run closed loop from exactly a recorded simulated demonstration's initial state
(the env reset to the demonstration's placement and seed, as ``sim.replay``) for the
demonstration's length, and its palm trajectory is compared with the demonstration's frame
by frame. Where the two part, and how fast, shows compounding error and distribution shift:
a policy that tracks the demonstration from its own start and still fails elsewhere has a
generalisation problem; one that leaves it early has an action-pathway or closed-loop one.

The rollout itself is ``rollout.run_trial`` (same control loop, replanning and noise
seeding as every evaluation trial), with early stop off so both trajectories have the same
length. Frame t of the run is compared with recorded frame t (frame t = the observation
before action t, ``sim.expert.generate_demo``).
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from tacit_pipeline.episodes.format import Episode
from tacit_pipeline.evaluation.metrics import EvalConfig, min_fingertip_distance, reach
from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trial
from tacit_pipeline.evaluation.trial_log import AXES


@dataclass(frozen=True)
class DemoStartConfig:
    """Knobs of the demonstration-start diagnostic (ours; the paper has no such diagnostic)."""

    deviation_threshold_mm: float = 50.0  # "the run has left the demonstration" (a third of the 150 mm reach radius)
    report_times_s: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 12.0)  # deviation reported at these times
    horizon_s: float | None = None  # None: the demonstration's length
    # control loop (early stop is turned off); the camera as the recording rendered it (every frame from the
    # reset's one noise stream), so the run's first image is the demonstration's
    rollout: RolloutConfig = field(default_factory=lambda: RolloutConfig(camera="recorded"))
    eval: EvalConfig = field(default_factory=EvalConfig)  # reach radius and window


@dataclass(frozen=True)
class DemoStartResult:
    """Policy run vs demonstration from the same initial state (positions m, deviations mm)."""

    episode_id: str
    time: np.ndarray  # (T,) s
    demo_palm: np.ndarray  # (T, 3)
    policy_palm: np.ndarray  # (T, 3)
    deviation_mm: np.ndarray  # (T,) 3-D palm distance policy - demo
    threshold_mm: float
    first_exceed_s: float | None  # first time the deviation exceeds the threshold (None: never)
    deviation_at_s: dict[float, float]  # report time -> deviation (mm); NaN beyond the run
    max_deviation_mm: float
    final_deviation_mm: float
    reach: bool  # of the policy run (paper §IV-D: palm within 150 mm of the object in 12 s)
    success: bool
    min_fingertip_distance_mm: float
    demo_success: bool
    log: object = None  # the run's trial log (pandas DataFrame)

    def summary(self) -> dict:
        """The scalars (for a table or asset metadata)."""
        out = {
            "episode_id": self.episode_id,
            "frames": int(len(self.time)),
            "threshold_mm": self.threshold_mm,
            "first_exceed_s": self.first_exceed_s,
            "max_deviation_mm": self.max_deviation_mm,
            "final_deviation_mm": self.final_deviation_mm,
            "reach": self.reach,
            "success": self.success,
            "min_fingertip_distance_mm": self.min_fingertip_distance_mm,
            "demo_success": self.demo_success,
        }
        out.update({f"deviation_at_{t:g}s_mm": v for t, v in self.deviation_at_s.items()})
        return out


def palm_deviation_mm(demo_palm, policy_palm) -> np.ndarray:
    """Per-frame 3-D distance (mm) between two palm trajectories of equal length (T, 3)."""
    a = np.asarray(demo_palm, dtype=np.float64)
    b = np.asarray(policy_palm, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(f"palm trajectories: expected two (T, 3) arrays of one shape, got {a.shape} and {b.shape}")
    return 1e3 * np.linalg.norm(b - a, axis=1)


def first_exceedance_time(time, deviation_mm, threshold_mm: float) -> float | None:
    """First time at which the deviation is strictly above the threshold (None: never)."""
    idx = np.flatnonzero(np.asarray(deviation_mm, dtype=np.float64) > float(threshold_mm))
    return float(np.asarray(time, dtype=np.float64)[idx[0]]) if idx.size else None


def deviation_at_times(time, deviation_mm, times_s) -> dict[float, float]:
    """Deviation at the first frame at or after each report time (NaN if the run is shorter)."""
    t = np.asarray(time, dtype=np.float64)
    d = np.asarray(deviation_mm, dtype=np.float64)
    out = {}
    for ts in times_s:
        idx = np.flatnonzero(t >= float(ts) - 1e-9)
        out[float(ts)] = float(d[idx[0]]) if idx.size else float("nan")
    return out


def demo_start_target(ep: Episode):
    """(reset target, seed) of a simulated demonstration (as ``sim.replay``)."""
    from tacit_pipeline.sim.replay import episode_seed, reset_target

    return reset_target(ep), episode_seed(ep)


def run_from_demo_start(
    env,
    policy: Callable,
    obs_builder: Callable,
    ep: Episode,
    config: DemoStartConfig = DemoStartConfig(),
    meta: dict | None = None,
) -> DemoStartResult:
    """Run ``policy`` closed loop (``rollout.run_trial``) from ``ep``'s initial state (its
    placement and seed) for its length (or ``config.horizon_s``) and compare the palm
    trajectory with the recorded one. ``env`` is a SimEnv of ``ep.task``."""
    target, seed = demo_start_target(ep)
    fps = float(ep.fps)
    n_steps = ep.n_frames - 1 if config.horizon_s is None else int(round(config.horizon_s * fps))
    if n_steps < 1:
        raise ValueError(
            f"episode {ep.episode_id}: field 'time': expected >= 2 frames (or horizon_s > 0), got {ep.n_frames} frames"
        )
    rc = dataclasses.replace(config.rollout, horizon_s=n_steps / fps, fps=fps, stop_on_success=False)
    log = run_trial(env, policy, obs_builder, target, seed, dict(meta or {}, episode_id=ep.episode_id), rc)
    T = min(len(log), ep.n_frames)
    time = log["time"].to_numpy(np.float64)[:T]
    demo_palm = np.asarray(ep.palm_pose, dtype=np.float64)[:T, 0, :3, 3]
    policy_palm = log[[f"palm_{a}" for a in AXES]].to_numpy(np.float64)[:T]
    dev = palm_deviation_mm(demo_palm, policy_palm)
    obj = log[[f"obj_{a}" for a in AXES]].to_numpy(np.float64)
    tips = np.stack(
        [log[[f"tip{k}_{a}" for a in AXES]].to_numpy(np.float64) for k in range(len(rc.sensed_tips))], axis=1
    )
    full_t = log["time"].to_numpy(np.float64)
    return DemoStartResult(
        episode_id=ep.episode_id,
        time=time,
        demo_palm=demo_palm,
        policy_palm=policy_palm,
        deviation_mm=dev,
        threshold_mm=float(config.deviation_threshold_mm),
        first_exceed_s=first_exceedance_time(time, dev, config.deviation_threshold_mm),
        deviation_at_s=deviation_at_times(time, dev, config.report_times_s),
        max_deviation_mm=float(dev.max()),
        final_deviation_mm=float(dev[-1]),
        reach=bool(reach(full_t, log[[f"palm_{a}" for a in AXES]].to_numpy(np.float64), obj, config.eval)),
        success=bool(log["success"].iloc[0]),
        min_fingertip_distance_mm=1e3 * float(min_fingertip_distance(full_t, tips, obj, config.eval)),
        demo_success=bool(ep.attrs.get("success", False)),
        log=log,
    )


def plot_demo_start(result: DemoStartResult, title: str | None = None) -> bytes:
    """PNG bytes: palm x, y, z of the demonstration and the policy run against time, and the
    3-D deviation with its threshold and first exceedance (matplotlib Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 4)
    t = result.time
    for i, a in enumerate(AXES):
        ax = axes[i]
        ax.plot(t, result.demo_palm[:, i], label="demonstration", color="black")
        ax.plot(t, result.policy_palm[:, i], label="policy", color="tab:orange")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"palm {a} (m)")
        if i == 0:
            ax.legend(fontsize=7)
    ax = axes[3]
    ax.plot(t, result.deviation_mm, color="tab:red")
    ax.axhline(result.threshold_mm, color="grey", ls="--", lw=1, label=f"{result.threshold_mm:g} mm")
    if result.first_exceed_s is not None:
        ax.axvline(result.first_exceed_s, color="grey", ls=":", lw=1, label=f"exceeds at {result.first_exceed_s:.2f} s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("palm deviation (mm)")
    ax.legend(fontsize=7)
    outcome = f"reach {'yes' if result.reach else 'no'}, success {'yes' if result.success else 'no'}"
    fig.suptitle(f"{title + ': ' if title else ''}{result.episode_id} from its start ({outcome})", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
