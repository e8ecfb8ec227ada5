"""The estimator's dropout: nn.Dropout's maths with a mask drawn four elements to a 64-bit random word."""

from __future__ import annotations

import math

import pytest
import torch

from vibeact.estimator.model import Dropout, keep_mask


@pytest.mark.parametrize("p", [0.2, 0.5, 0.05])
def test_each_lane_of_a_word_keeps_one_minus_p(p):
    """A lane with a stuck bit (e.g. the top bit of a non-negative int64) would keep 1 - p only on average over
    the four lanes; every lane must keep 1 - p on its own."""
    x = torch.empty(400_000 * 4)
    keep, q = keep_mask(x, p)
    assert abs(q - (1 - p)) <= 2.0 ** -17
    lanes = keep.view(-1, 4).double().mean(0)
    sigma = math.sqrt(p * (1 - p) / 400_000)
    assert torch.all((lanes - (1 - p)).abs() < 5 * sigma), lanes


def test_neighbouring_lanes_are_independent():
    """One lane copied into its neighbours would keep each lane at 1 - p but keep pairs together far more often
    than (1 - p)^2."""
    keep, q = keep_mask(torch.empty(400_000 * 4), 0.5)
    lanes = keep.view(-1, 4).double()
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0)):
        both = float((lanes[:, a] * lanes[:, b]).mean())
        assert abs(both - q * q) < 5 * math.sqrt(q * q * (1 - q * q) / 400_000), (a, b, both)


def test_a_drop_rate_below_the_lanes_resolution_uses_torchs_sampler():
    torch.manual_seed(0)
    y = Dropout(1e-6).train()(torch.ones(1_000_000))
    assert int((y == 0).sum()) <= 10  # 1 expected; the 16-bit lanes would drop about 15


def test_keep_mask_follows_the_layout_and_is_seeded():
    x = torch.zeros(3, 5, 7, 4).contiguous(memory_format=torch.channels_last)
    keep, _ = keep_mask(x, 0.2)
    assert keep.shape == x.shape and keep.stride() == x.stride()
    torch.manual_seed(7)
    a, _ = keep_mask(x, 0.2)
    torch.manual_seed(7)
    b, _ = keep_mask(x, 0.2)
    assert torch.equal(a, b)
    assert not torch.equal(a, keep_mask(x, 0.2)[0])


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_dropout_zeroes_or_rescales_and_is_unbiased(dtype):
    torch.manual_seed(0)
    drop = Dropout(0.2).train()
    x = (torch.rand(64, 32, 19, 8) + 0.5).to(dtype).contiguous(memory_format=torch.channels_last)
    x.requires_grad_()
    y = drop(x)
    assert y.dtype == dtype and y.is_contiguous(memory_format=torch.channels_last)
    kept = y != 0
    assert float(kept.float().mean()) == pytest.approx(0.8, abs=0.005)
    # the kept elements are x / q with q the mask's keep probability (0.8 to within 2**-17)
    torch.testing.assert_close(y[kept].float(), (x[kept] / 0.8).float(), rtol=1e-2 if dtype == torch.bfloat16
                               else 1e-5, atol=0)
    y.backward(torch.ones_like(y))
    torch.testing.assert_close(x.grad.float(), kept.float() / 0.8, rtol=1e-2 if dtype == torch.bfloat16
                               else 1e-5, atol=0)
    # the expectation is the input: each output is 1.25 w.p. 0.8, else 0 (sd 0.5), so 2e5 draws average to
    # 1 within 5 standard errors
    one = torch.ones(200_000)
    assert float(drop(one).mean()) == pytest.approx(1.0, abs=5 * 0.5 / math.sqrt(200_000))


def test_dropout_is_the_identity_outside_training_and_at_zero():
    x = torch.randn(4, 9)
    assert torch.equal(Dropout(0.2).eval()(x), x)
    assert torch.equal(Dropout(0.0).train()(x), x)
    assert torch.equal(Dropout(1.0).train()(x), torch.zeros_like(x))
