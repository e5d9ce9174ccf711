"""1-D conditional UNet with FiLM (the structure of diffusion_policy's / DP3's ConditionalUnet1D).

The denoiser of the DP3 backbone (paper §IV-C): a sinusoidal diffusion-step embedding is
concatenated with the global observation feature; every residual block is FiLM-modulated by
that vector (per-channel scale and bias). Down path: two residual blocks per level and a
strided-conv downsample (except the last level); two mid blocks; up path: skip concatenation,
two residual blocks and a transposed-conv upsample.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class GemmConv1d(nn.Conv1d):
    """``nn.Conv1d`` (same parameters) computed as unfold + one GEMM.

    On CPU, PyTorch's im2col path for short sequences and wide channels (our 20-step
    horizon at batch 1) is several times slower than a plain ``linear`` over the unfolded
    windows; the result is the same convolution.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.groups != 1 or self.dilation[0] != 1 or self.padding_mode != "zeros":
            return super().forward(x)
        k, pad, stride = self.kernel_size[0], self.padding[0], self.stride[0]
        cols = F.pad(x, (pad, pad)).unfold(2, k, stride)  # (B, C, L_out, K)
        b, c, l_out, _ = cols.shape
        cols = cols.permute(0, 2, 1, 3).reshape(b, l_out, c * k)
        return F.linear(cols, self.weight.reshape(self.out_channels, c * k), self.bias).transpose(1, 2)


class SinusoidalPosEmb(nn.Module):
    """Transformer-style sinusoidal embedding of the (integer) diffusion step."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise ValueError(f"unet: diffusion_step_embed_dim {dim}: expected an even number")
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * (-math.log(10000.0) / (half - 1)))
        arg = t.float()[:, None] * freq[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, n_groups: int):
        super().__init__(GemmConv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
                         nn.GroupNorm(n_groups, c_out), nn.Mish())


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks; the first one's output is FiLM-modulated by the condition vector."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.blocks = nn.ModuleList([Conv1dBlock(c_in, c_out, kernel_size, n_groups),
                                     Conv1dBlock(c_out, c_out, kernel_size, n_groups)])
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.residual = GemmConv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()
        self.c_out = c_out

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = self.blocks[0](x)
        scale, bias = self.cond_encoder(cond).unsqueeze(-1).chunk(2, dim=1)
        out = scale * out + bias
        out = self.blocks[1](out)
        return out + self.residual(x)


class ConditionalUnet1D(nn.Module):
    def __init__(self, input_dim: int, global_cond_dim: int, diffusion_step_embed_dim: int = 128,
                 down_dims: tuple[int, ...] = (512, 1024, 2048), kernel_size: int = 5, n_groups: int = 8):
        super().__init__()
        dsed = diffusion_step_embed_dim
        self.step_encoder = nn.Sequential(SinusoidalPosEmb(dsed), nn.Linear(dsed, 4 * dsed), nn.Mish(),
                                          nn.Linear(4 * dsed, dsed))
        cond_dim = dsed + global_cond_dim
        dims = [input_dim, *down_dims]
        in_out = list(zip(dims[:-1], dims[1:]))
        block = lambda a, b: ConditionalResidualBlock1D(a, b, cond_dim, kernel_size, n_groups)  # noqa: E731
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(in_out):
            last = i == len(in_out) - 1
            self.down.append(nn.ModuleList([block(a, b), block(b, b),
                                            GemmConv1d(b, b, 3, 2, 1) if not last else nn.Identity()]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        self.up = nn.ModuleList()
        for a, b in reversed(in_out[1:]):
            self.up.append(nn.ModuleList([block(2 * b, a), block(a, a), nn.ConvTranspose1d(a, a, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   GemmConv1d(down_dims[0], input_dim, 1))
        self.global_cond_dim = global_cond_dim

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        """sample (B, T, input_dim), timestep (B,) or scalar, global_cond (B, global_cond_dim) -> (B, T, input_dim)."""
        b = sample.shape[0]
        t = torch.as_tensor(timestep, device=sample.device)
        if t.ndim == 0:
            t = t.expand(b)
        cond = torch.cat([self.step_encoder(t), global_cond], dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(res2(res1(x, cond), cond))
        return self.final(x).transpose(1, 2)
