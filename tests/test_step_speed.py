"""Speed options of a training step: each keeps the loss curve of the eager
fp32 baseline, bit-identical where it only removes work, within a stated tolerance where it
changes the arithmetic."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from policies import train
from policies.pointnet import PointNetEncoder

from .policy_factories import tiny_policy_config, tiny_train_config, write_training_set

# bf16 keeps 8 mantissa bits (relative rounding 2^-9 ~ 0.2 % per op); over a 20-step tiny run
# the per-record loss stayed within 0.5 % of fp32 (measured). 2 % catches a broken cast (a loss
# computed in bf16 end to end, a skipped update) while allowing bf16's rounding.
BF16_LOSS_RTOL = 0.02


def _grads(enc: PointNetEncoder, points: torch.Tensor):
    enc.zero_grad(set_to_none=True)
    pts = points.clone().requires_grad_(True)
    out = enc(pts)
    (out * torch.linspace(-1, 1, out.shape[-1])).sum().backward()
    return out.detach(), pts.grad, [p.grad.clone() for p in enc.parameters()]


def _pair():
    torch.manual_seed(0)
    a = PointNetEncoder(6, (16, 32), 8, pool="amax")
    b = PointNetEncoder(6, (16, 32), 8, pool="max")
    b.load_state_dict(a.state_dict())
    return a, b


def test_max_pool_is_bit_identical_to_amax_without_ties():
    a, b = _pair()
    points = torch.randn(3, 50, 6, generator=torch.Generator().manual_seed(1))
    (oa, ga, pa), (ob, gb, pb) = _grads(a, points), _grads(b, points)
    assert torch.equal(oa, ob) and torch.equal(ga, gb)
    assert all(torch.equal(x, y) for x, y in zip(pa, pb))


def test_max_pool_with_duplicate_points_routes_the_tie_gradient_to_one_point():
    """Exact ties (a duplicated point): the same forward and the same weight gradients up to
    rounding; the input gradient of the tied pair sums to amax's (split evenly by amax)."""
    a, b = _pair()
    points = torch.randn(2, 20, 6, generator=torch.Generator().manual_seed(2))
    points[:, 7] = points[:, 3]
    (oa, ga, pa), (ob, gb, pb) = _grads(a, points), _grads(b, points)
    assert torch.equal(oa, ob)
    assert all(torch.allclose(x, y, atol=1e-6) for x, y in zip(pa, pb))
    assert torch.allclose(ga[:, 3] + ga[:, 7], gb[:, 3] + gb[:, 7], atol=1e-6)
    assert not torch.equal(ga, gb)  # amax split the tie, max did not
    with pytest.raises(ValueError, match="pool"):
        PointNetEncoder(6, pool="mean")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["a1_dp3", "tacit"])
def test_training_with_max_pool_gives_the_baseline_loss_curve(tmp_path, name):
    data = write_training_set(tmp_path / "train.zarr", tiny_policy_config(name), episode_lengths=(30, 25))
    base = tiny_train_config(steps=12, checkpoint_every=12, observe_every=1)
    fast = dataclasses.replace(base, policy=dataclasses.replace(base.policy, pointnet_pool="max"))
    r0 = train(name, data, tmp_path / "base", config=base, seed=3)
    r1 = train(name, data, tmp_path / "max", config=fast, seed=3)
    assert [h["loss"] for h in r0.loss_history] == [h["loss"] for h in r1.loss_history]
    w0 = torch.load(r0.checkpoint_path, weights_only=False)["model"]
    w1 = torch.load(r1.checkpoint_path, weights_only=False)["model"]
    assert all(torch.equal(w0[k], w1[k]) for k in w0)


@pytest.mark.slow
def test_bf16_autocast_keeps_the_loss_curve_within_tolerance(tmp_path):
    data = write_training_set(tmp_path / "train.zarr", tiny_policy_config("tacit"), episode_lengths=(30, 25))
    base = tiny_train_config(steps=20, checkpoint_every=20, observe_every=1)
    r0 = train("tacit", data, tmp_path / "fp32", config=base, seed=3)
    r1 = train("tacit", data, tmp_path / "bf16", config=dataclasses.replace(base, autocast_bf16=True), seed=3)
    l0 = np.array([h["loss"] for h in r0.loss_history])
    l1 = np.array([h["loss"] for h in r1.loss_history])
    assert l0.shape == l1.shape == (20,)
    assert not np.array_equal(l0, l1)  # the cast is in effect
    assert np.all(np.abs(l1 - l0) <= BF16_LOSS_RTOL * l0), np.abs(l1 - l0) / l0
