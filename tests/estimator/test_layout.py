"""The channels-last encoder computes the reference (NCHW) layout's outputs and gradients with the same
weights, and its checkpoints load."""

from __future__ import annotations

import torch

from vibeact.estimator.model import Architecture, TactileEstimator


def _pair(variant: str, arch: Architecture | None = None) -> tuple[TactileEstimator, TactileEstimator]:
    torch.manual_seed(0)
    fast = TactileEstimator(variant, architecture=arch)
    ref = TactileEstimator(variant, architecture=arch)
    ref.load_state_dict(fast.state_dict())
    for enc in ref.encoders:
        enc.channels_last = False
    assert all(enc.channels_last for enc in fast.encoders)  # the default
    return fast, ref


def test_channels_last_gives_the_reference_outputs(randomize_batchnorm):
    fast, ref = _pair("ie_ih")
    randomize_batchnorm(fast, torch.Generator().manual_seed(1))
    ref.load_state_dict(fast.state_dict())
    g = torch.Generator().manual_seed(2)
    logmel, amp = torch.randn(5, 8, 19, 64, generator=g), torch.randn(5, 8, 4, generator=g)
    with torch.no_grad():
        a, b = fast.eval().from_features(logmel, amp), ref.eval().from_features(logmel, amp)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-6)


def test_channels_last_gives_the_reference_gradients():
    """In float64: in float32 the two layouts round differently (about 1e-6 relative), and where two
    neighbours of a max-pool pair are closer than that the argmax flips and routes a gradient elsewhere (seen
    with one thread: 7 % of the largest gradient); float64 leaves no such near ties, so only the layout
    logic is compared."""
    fast, ref = _pair("se_ih", Architecture(dropout=0.0))  # no dropout: the same function in train mode
    fast, ref = fast.double(), ref.double()
    g = torch.Generator().manual_seed(3)
    logmel, amp = torch.randn(4, 8, 19, 64, generator=g), torch.randn(4, 8, 4, generator=g)
    for m in (fast, ref):
        out = m.train().from_features(logmel.double(), amp.double())
        (out["onset_logit"].sum() + out["slip_logit"].square().sum() + out["magnitude"].sum()).backward()
    for (name, p), q in zip(fast.named_parameters(), ref.parameters(), strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-9, atol=1e-12, msg=name)


def test_a_trained_checkpoint_loads_with_either_layout(tmp_path):
    fast, ref = _pair("se_sh")
    fast.save_pretrained(tmp_path / "ckpt")
    loaded = TactileEstimator.from_pretrained(str(tmp_path / "ckpt"))
    x = torch.randn(2, 8, loaded.feature_config.window_samples) * 0.02
    with torch.no_grad():
        want = ref.eval()(x)
        got = loaded(x)
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=1e-4, atol=1e-6)


def test_every_conv_block_runs_channels_last():
    """The one-channel log-mel is NCHW and NHWC at once; unless it gets NHWC strides the first conv's output,
    and so every block after it, comes out NCHW and the layout choice does nothing."""
    fast, ref = _pair("ie_ih")
    seen: dict[str, list[bool]] = {"fast": [], "ref": []}
    for name, model in (("fast", fast), ("ref", ref)):
        for block in model.encoders[0].conv:
            block[0].register_forward_hook(
                lambda mod, inp, out, k=name: seen[k].append(
                    out.is_contiguous(memory_format=torch.channels_last) and not out.is_contiguous()))
        with torch.no_grad():
            model.eval().from_features(torch.randn(3, 8, 19, 64), torch.randn(3, 8, 4))
    assert seen["fast"] == [True, True, True]
    assert seen["ref"] == [False, False, False]
