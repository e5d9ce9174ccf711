"""The five policies of paper §IV-C over one DP3 backbone (PointNet + FiLM UNet + DDIM).

``VisuotactileDiffusionPolicy`` is configured by ``PolicyConfig``: A1 encodes the XYZ-only
camera cloud; A2 the six-channel visuotactile cloud; the TACIT family adds one attention head
per hand whose 16-D features join the conditioning (§III-B, Eq. 11); TACIT and TACIT-contact
add the attention loss with lambda_att = 0.05, A2.5 keeps the branch with lambda_att = 0.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler
from torch import nn

from .attention import AttentionHead, attention_bce, joint_objective
from .config import PolicyConfig, policy_config
from .normalizer import Normalizer, field_dims
from .pointnet import PointNetEncoder
from .unet import ConditionalUnet1D


def observation_feature(encoding: torch.Tensor, agent_pos: torch.Tensor) -> torch.Tensor:
    """Paper §III-B: z_obs = [PointNet encoding (64), proprioception (23 * arms)] (87-D one arm)."""
    return torch.cat([encoding, agent_pos], dim=-1)


def conditioning(z_obs: torch.Tensor, attention_features: list[torch.Tensor]) -> torch.Tensor:
    """Paper §III-B, Eq. 11: z = [z_obs, c_1, ..., c_arms] (103-D one arm)."""
    return torch.cat([z_obs, *attention_features], dim=-1)


def initial_noise(shape: tuple[int, ...], generator, like: torch.Tensor) -> torch.Tensor:
    """The DDIM start x_T ~ N(0, I) of shape (B, ...): from one generator (or the global RNG) for the whole
    batch, or from a list of B generators, sample i's noise drawn from generator i alone (as it would be at
    batch 1), so a sample does not depend on the batch it shares."""
    if not isinstance(generator, (list, tuple)):
        return torch.randn(shape, generator=generator, device=like.device, dtype=like.dtype)
    if len(generator) != shape[0]:
        raise ValueError(f"policy sampling: generator: expected one per sample ({shape[0]}), got {len(generator)}")
    return torch.cat([torch.randn((1, *shape[1:]), generator=g, device=like.device, dtype=like.dtype)
                      for g in generator])


class VisuotactileDiffusionPolicy(nn.Module):
    # predict_action takes a list of generators, one per batch sample (lockstep.run_lockstep batches trials)
    per_sample_generators = True

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config.validate()
        c = self.config
        self.normalizer = Normalizer(field_dims(c.state_dim, c.action_dim), eps=c.norm_eps)
        self.encoder = PointNetEncoder(c.point_channels, c.pointnet_hidden, c.encoder_dim, c.pointnet_pool)
        self.heads = nn.ModuleList(
            [AttentionHead(c.point_channels, c.attn_hidden, c.attn_summary_dim, c.attn_feature_dim, c.attn_temperature)
             for _ in range(c.arms)] if c.use_attention else [])
        self.unet = ConditionalUnet1D(c.action_dim, c.cond_dim, c.diffusion_step_embed_dim, c.down_dims,
                                      c.kernel_size, c.n_groups)
        self.scheduler = DDIMScheduler(
            num_train_timesteps=c.num_train_timesteps, beta_start=c.beta_start, beta_end=c.beta_end,
            beta_schedule=c.beta_schedule, clip_sample=c.clip_sample, set_alpha_to_one=c.set_alpha_to_one,
            steps_offset=c.steps_offset, prediction_type=c.prediction_type)

    # ------------------------------------------------------------------ helpers
    @property
    def name(self) -> str:
        return self.config.name

    @property
    def n_action_steps(self) -> int:
        return self.config.n_action_steps

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def set_normalizer(self, stats: dict[str, dict[str, np.ndarray]]) -> None:
        self.normalizer.set_stats(stats)

    def get_normalizer(self) -> dict[str, dict[str, np.ndarray]]:
        return self.normalizer.get_stats()

    def parameter_counts(self) -> dict[str, int]:
        count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
        out = {"encoder": count(self.encoder), "attention": count(self.heads), "unet": count(self.unet)}
        out["attention_phi"] = sum(count(h.phi) for h in self.heads)
        out["total"] = count(self)
        return out

    def _tensor(self, x: Any, dtype=torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x, dtype=dtype, device=self.device)

    def _batched(self, obs: dict) -> dict:
        """The encoder's inputs as tensors on the model's device; one unbatched observation
        (``observation_from_frame``'s (N, C) cloud and (23 * arms,) state) becomes a batch of 1."""
        c = self.config
        if c.cloud_key not in obs or "agent_pos" not in obs:
            raise ValueError(f"policy {c.name}: obs: expected keys {c.cloud_key!r} and 'agent_pos', got {sorted(obs)}")
        cloud, pos = self._tensor(obs[c.cloud_key]), self._tensor(obs["agent_pos"])
        single = cloud.ndim == 2 and pos.ndim == 1
        if single:
            cloud, pos = cloud[None], pos[None]
        out = {c.cloud_key: cloud, "agent_pos": pos}
        if c.oracle_object:
            if "object_position" not in obs:
                raise ValueError(f"policy {c.name}: obs: expected key 'object_position' (oracle conditioning needs "
                                 f"the true object position; simulator data only)")
            obj = self._tensor(obs["object_position"])
            out["object_position"] = obj[None] if single else obj
        self._check_obs(out)
        return out

    def _check_obs(self, obs: dict) -> None:
        c = self.config
        cloud, pos = obs[c.cloud_key], obs["agent_pos"]
        if tuple(cloud.shape[1:]) != (c.n_points, c.point_channels):
            raise ValueError(f"policy {c.name}: obs[{c.cloud_key!r}]: expected (B, {c.n_points}, {c.point_channels}), "
                             f"got {tuple(cloud.shape)}")
        if tuple(pos.shape[1:]) != (c.state_dim,) or pos.shape[0] != cloud.shape[0]:
            raise ValueError(f"policy {c.name}: obs['agent_pos']: expected (B, {c.state_dim}), got {tuple(pos.shape)}")
        if "object_position" in obs and tuple(obs["object_position"].shape) != (cloud.shape[0], 3):
            raise ValueError(f"policy {c.name}: obs['object_position']: expected (B, 3), "
                             f"got {tuple(obs['object_position'].shape)}")

    def _to_frame(self, action: torch.Tensor, obs: dict) -> torch.Tensor:
        """Absolute (B, horizon, D) actions in the policy's ``action_frame`` (relative: minus s_t)."""
        if self.config.action_frame == "absolute":
            return action
        return action - self._batched(obs)["agent_pos"][:, None, :]

    def _from_frame(self, chunk: torch.Tensor, obs: dict) -> torch.Tensor:
        """The inverse of ``_to_frame``: a predicted chunk back to absolute joint targets."""
        if self.config.action_frame == "absolute":
            return chunk
        return chunk + self._batched(obs)["agent_pos"][:, None, :]

    # ------------------------------------------------------------------ encoder
    def encode(self, obs: dict) -> tuple[torch.Tensor, list[dict[str, torch.Tensor]]]:
        """Observation -> (conditioning vector (B, cond_dim), per-head attention outputs)."""
        c = self.config
        obs = self._batched(obs)
        cloud = obs[c.cloud_key]
        pos = self.normalizer.normalize("agent_pos", obs["agent_pos"])
        xyz_field = "dp3_xyz" if c.cloud_key == "dp3_point_cloud" else "point_xyz"
        points = self.normalizer.normalize_cloud(cloud, xyz_field, c.force_channel)
        z_obs = observation_feature(self.encoder(points), pos)
        if not c.use_attention:
            return z_obs, []
        visual = cloud[..., c.visual_mask_channel] > 0.5
        oracle = None
        if c.oracle_object:  # the true object position, normalised like the cloud's XYZ
            oracle = self.normalizer.normalize(xyz_field, obs["object_position"])
        heads = [head(points, visual, c.n_camera, oracle) for head in self.heads]
        return conditioning(z_obs, [h["feature"] for h in heads]), heads

    # ------------------------------------------------------------------ training
    def compute_loss(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Diffusion loss on every sampled frame (+ lambda_att x attention BCE on supervised frames)."""
        c = self.config
        cond, heads = self.encode(batch["obs"])
        action = self._tensor(batch["action"])
        if tuple(action.shape[1:]) != (c.horizon, c.action_dim):
            raise ValueError(f"policy {c.name}: batch['action']: expected (B, {c.horizon}, {c.action_dim}), "
                             f"got {tuple(action.shape)}")
        x0 = self.normalizer.normalize("action", self._to_frame(action, batch["obs"]))
        b = x0.shape[0]
        noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        t = torch.randint(0, c.num_train_timesteps, (b,), generator=generator, device=x0.device).long()
        noisy = self.scheduler.add_noise(x0, noise, t)
        pred = self.unet(noisy, t, cond)
        if c.prediction_type == "sample":
            target = x0
        elif c.prediction_type == "epsilon":
            target = noise
        else:
            raise ValueError(f"policy {c.name}: prediction_type {c.prediction_type!r}: expected sample or epsilon")
        out = {"diffusion": F.mse_loss(pred, target)}
        if c.use_attention:
            logits = torch.stack([h["logits"][:, :c.n_camera] for h in heads], dim=1)  # (B, arms, M)
            cam = torch.stack([h["logits"][:, :c.n_camera] > float("-inf") for h in heads], dim=1)
            tgt = self._tensor(batch["attn_target"])
            mask = self._tensor(batch["attn_mask"], dtype=torch.bool)
            if tuple(tgt.shape[1:]) != (c.arms, c.n_camera) or tuple(mask.shape[1:]) != (c.arms,):
                raise ValueError(f"policy {c.name}: batch attn_target/attn_mask: expected (B, {c.arms}, {c.n_camera}) "
                                 f"and (B, {c.arms}), got {tuple(tgt.shape)} and {tuple(mask.shape)}")
            attn = attention_bce(logits, tgt, mask, cam)
            out["attention"] = attn if c.lambda_att != 0 else attn.detach()
            out["loss"] = joint_objective(out["diffusion"], out["attention"], c.lambda_att)
        else:
            out["loss"] = out["diffusion"]
        return out

    # ------------------------------------------------------------------ inference
    def train(self, mode: bool = True):
        self.__dict__.setdefault("_traced", {}).clear()  # traced copies hold frozen weights
        return super().train(mode)

    def load_state_dict(self, *args, **kwargs):
        self.__dict__.setdefault("_traced", {}).clear()
        return super().load_state_dict(*args, **kwargs)

    def _inference_unet(self, traj: torch.Tensor, t: torch.Tensor, cond: torch.Tensor):
        """The UNet for DDIM sampling: in eval mode with ``trace_inference``, a TorchScript
        trace frozen with the current weights (same arithmetic, far less Python overhead per
        call: about 2.4x faster per denoising step at batch 1 on CPU), cached per input shape but the batch
        size (the trace records the batch size as a size, not a constant: one trace serves the batches of
        trials in lockstep, however many remain); otherwise the module itself. Cleared by ``train()`` and
        ``load_state_dict``."""
        if self.training or not self.config.trace_inference:
            return self.unet
        cache = self.__dict__.setdefault("_traced", {})
        key = (tuple(traj.shape[1:]), tuple(cond.shape[1:]), traj.dtype, str(traj.device))
        if key not in cache:
            with warnings.catch_warnings():  # tracer notes on shape checks: shapes but the batch are fixed per key
                warnings.simplefilter("ignore")
                traced = torch.jit.trace(self.unet, (traj, t.to(traj.device), cond), check_trace=False)
                cache[key] = torch.jit.freeze(traced.eval())
        return cache[key]

    @torch.no_grad()
    def attention_weights(self, obs: dict) -> torch.Tensor:
        """Eq. 8 weights w of each hand's head over the camera points of ``obs``, (B, arms, n_camera)
        (a batch of 1 for one unbatched observation): the encoder alone, no diffusion sampling; the
        same weights as ``predict_action``'s ``attention_weights``. For viewers and diagnostics."""
        c = self.config
        if not c.use_attention:
            raise ValueError(f"policy {c.name}: attention weights: expected a policy with an attention head "
                             f"(tacit, tacit_contact, a2_5_attention_unsupervised), got use_attention False")
        _, heads = self.encode(obs)
        return torch.stack([h["weights"][:, :c.n_camera] for h in heads], dim=1)

    @torch.no_grad()
    def predict_action(self, obs: dict, generator: torch.Generator | list[torch.Generator] | None = None
                       ) -> dict[str, torch.Tensor]:
        """DDIM sampling (10 steps) of the 20-step action chunk, returned in original units. ``generator``: one
        for the batch, or one per sample (``initial_noise``; DDIM at eta 0 draws no further noise)."""
        c = self.config
        cond, heads = self.encode(obs)
        b = cond.shape[0]
        traj = initial_noise((b, c.horizon, c.action_dim), generator, cond)
        self.scheduler.set_timesteps(c.num_inference_steps, device=cond.device)
        unet = self._inference_unet(traj, self.scheduler.timesteps[0], cond)
        for t in self.scheduler.timesteps:
            model_out = unet(traj, t, cond)
            traj = self.scheduler.step(model_out, t, traj, generator=generator).prev_sample
        out = {"action": self._from_frame(self.normalizer.unnormalize("action", traj), obs)}
        if c.use_attention:
            xyz = self._batched(obs)[c.cloud_key][:, :c.n_camera, :3]
            w = torch.stack([h["weights"][:, :c.n_camera] for h in heads], dim=1)  # (B, arms, M)
            out["attention_weights"] = w
            out["attention_centroid"] = torch.einsum("bam,bmc->bac", w, xyz)
            peak = w.argmax(dim=-1)  # (B, arms)
            out["attention_peak"] = torch.gather(xyz, 1, peak.reshape(b, -1, 1).expand(-1, -1, 3)).reshape(b, c.arms, 3)
        return out


def make_policy(name: str, profile: str | PolicyConfig = "cpu", arms: int = 1) -> VisuotactileDiffusionPolicy:
    """Build policy ``name`` (a1_dp3, a2_vt_fusion, a2_5_attention_unsupervised, tacit, tacit_contact, or the
    diagnostic tacit_oracle)."""
    return VisuotactileDiffusionPolicy(policy_config(name, profile, arms))
