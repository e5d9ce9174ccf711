"""The attention-before-touch example of a closed-loop run (paper Fig. 5): ``AttentionRecorder``, an ``on_step``
hook of the rollout loops that keeps one replanning frame with attention weights before tactile activation."""
from __future__ import annotations

import numpy as np

from tacit_pipeline.evaluation.rollout_config import RolloutConfig
from tacit_pipeline.evaluation.trial_log import _numpy, tactile_now


class AttentionRecorder:
    """``on_step`` hook that keeps one replanning frame for the attention-before-touch figure
    (paper Fig. 5): the first frame at or after ``at_time`` seconds with attention weights
    and no tactile activation yet. ``example`` is then a dict for
    ``report.render.render_report(attention_example=...)``: ``rgb, intrinsics, extrinsic,
    camera_points (n_camera, 3), weights (n_camera,), object_position, centroid, peak, time``.
    Camera points are the first ``n_camera`` rows of ``obs["point_cloud"]`` (INTERFACES.md).

    Over several trials the example is the one their run order gives (a touch in a trial ends the search, as
    if the trials ran one after the other), whether they run in sequence or in lockstep: the rollout loops
    take a per-trial view (``for_trial``), and ``example`` reads the views in run order."""

    def __init__(self, env, n_camera: int, at_time: float, config: RolloutConfig = RolloutConfig()):
        self.env, self.n_camera, self.at_time, self.config = env, n_camera, at_time, config
        self._views: list[_AttentionView] = []
        self._direct: _AttentionView | None = None

    def for_trial(self, env) -> "_AttentionView":
        """The hook of one trial run in ``env`` (the next in run order)."""
        view = _AttentionView(self, env)
        self._views.append(view)
        return view

    def __call__(self, step: int, frame: dict, obs: dict, out: dict) -> None:
        if self._direct is None:  # called as a plain hook: one view for every frame it is given
            self._direct = self.for_trial(self.env)
        self._direct(step, frame, obs, out)

    @property
    def example(self) -> dict | None:
        for view in self._views:
            if view.example is not None:
                return view.example
            if view.touched:
                return None
        return None


class _AttentionView:
    """``AttentionRecorder``'s state for one trial: touched yet, and its example frame."""

    def __init__(self, owner: AttentionRecorder, env):
        self.owner, self.env = owner, env
        self.example: dict | None = None
        self.touched = False

    def __call__(self, step: int, frame: dict, obs: dict, out: dict) -> None:
        rec = self.owner
        self.touched = self.touched or tactile_now(frame, rec.config)
        if self.example is not None or self.touched or out is None or "attention_weights" not in out:
            return
        if float(frame["time"]) < rec.at_time:
            return
        calib = self.env.calibration()
        cloud = _numpy(obs["point_cloud"])
        n_camera = rec.n_camera
        self.example = {
            "rgb": np.asarray(frame["camera/rgb"]), "intrinsics": np.asarray(calib["intrinsics"]),
            "extrinsic": np.asarray(calib["extrinsic"]), "camera_points": cloud[: n_camera, :3].copy(),
            "weights": _numpy(out["attention_weights"]).reshape(-1, n_camera)[0].copy(),
            "object_position": np.asarray(self.env.object_position(), dtype=np.float64),
            "centroid": _numpy(out["attention_centroid"]).reshape(-1,
                                                                  3)[0].copy() if "attention_centroid" in out else None,
            "peak": _numpy(out["attention_peak"]).reshape(-1, 3)[0].copy() if "attention_peak" in out else None,
            "time": float(frame["time"]), "step": int(step),
        }
