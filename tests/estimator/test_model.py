"""The per-finger estimator (Table S.1): shapes, variants, parameter counts, prediction layout, training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vibeact import metrics, schema
from vibeact.audio.features import compute_feature_stats
from vibeact.estimator import Architecture, TactileEstimator, TactileLoss
from vibeact.estimator.model import FingerHeads, MicrophoneEncoder

WINDOW = 9_600
B = 3


@pytest.fixture(scope="module")
def audio() -> torch.Tensor:
    return torch.randn(B, 8, WINDOW, generator=torch.Generator().manual_seed(0)) * 0.01


def test_layer_shapes_follow_table_s1():
    arch = Architecture()
    enc, heads = MicrophoneEncoder(arch).eval(), FingerHeads(arch).eval()
    x = torch.randn(B, 1, 19, 64)
    expected = [(B, 32, 19, 32), (B, 64, 19, 16), (B, 128, 19, 8)]
    for block, shape in zip(enc.conv, expected, strict=True):
        x = block(x)
        assert x.shape == shape
    x = enc.mel_pool(x)
    assert x.shape == (B, 128, 19, 1)
    x = enc.temporal(x.squeeze(-1))
    assert x.shape == (B, 128, 19)
    w = enc.attention.weights(x)
    assert w.shape == (B, 19)
    torch.testing.assert_close(w.sum(-1), torch.ones(B))
    x = enc.attention(x)
    assert x.shape == (B, 128)
    pair = torch.stack([x, x], dim=1)  # a finger's two microphones
    h = heads.fusion(pair.flatten(1))
    assert h.shape == (B, 128)
    amp = torch.randn(B, 2, 4)
    onset, slip, mag = heads(pair, amp)
    assert onset.shape == slip.shape == mag.shape == (B,)
    # the magnitude head is one Linear 136 → 1 (fusion embedding + 2 mics × 4 amplitude scalars) in mm/s;
    # forward hands it on in m/s
    assert isinstance(heads.magnitude, torch.nn.Linear)
    assert (heads.magnitude.in_features, heads.magnitude.out_features) == (128 + 8, 1)
    lin = torch.cat([h, amp.flatten(1)], 1) @ heads.magnitude.weight.t() + heads.magnitude.bias
    torch.testing.assert_close(mag, lin[:, 0] / 1000)


def test_dropout_after_every_convolution():
    arch = Architecture()
    enc = MicrophoneEncoder(arch)
    blocks = [*enc.conv, *enc.temporal]
    assert len(blocks) == 5  # three conv blocks, two temporal convs (Table S.1)
    for block in blocks:
        kinds = [type(m).__name__ for m in block]
        assert kinds[0] in ("Conv2d", "Conv1d") and kinds[-1] == "Dropout" and block[-1].p == 0.2
    # the attention score conv is not followed by dropout (it is not a "convolution block")
    assert sum(isinstance(m, torch.nn.Dropout) for m in enc.modules()) == 5
    # in training mode the temporal block's dropout zeroes about p of its ReLU-positive outputs
    torch.manual_seed(0)
    block = enc.temporal[0].train()
    x = torch.randn(64, 128, 19)
    with torch.no_grad():
        pre = block[2](block[1](block[0](x)))
        out = block(x)
    positive = pre > 0
    dropped = float(((out == 0) & positive).sum() / positive.sum())
    assert dropped == pytest.approx(0.2, abs=0.02)


def test_gates_scale_the_spectrograms_before_the_encoder(audio):
    model = TactileEstimator("ie_ih").eval()
    with torch.no_grad():
        model.gate_logits.copy_(torch.linspace(-2.0, 2.0, 8))
        logmel, _ = model.features(audio)
        emb = model.embeddings(logmel)
        g = torch.sigmoid(torch.linspace(-2.0, 2.0, 8))
        for mic in range(schema.NUM_MICROPHONES):
            enc = model.encoders[mic // schema.MICS_PER_FINGER]
            expected = enc(logmel[:, mic:mic + 1] * g[mic])  # a naive per-microphone gate-then-encode
            torch.testing.assert_close(emb[:, mic], expected, atol=1e-5, rtol=1e-4)
        # not the old layout (gate × embedding): the encoder is not linear in its input
        assert not torch.allclose(emb[:, 0], model.encoders[0](logmel[:, 0:1]) * g[0], atol=1e-3)


def test_shapes_inside_the_full_forward(audio):
    model = TactileEstimator("ie_ih").eval()
    seen: dict[str, tuple] = {}
    enc = model.encoders[0]

    def record(name):
        def hook(_module, _inputs, out) -> None:
            seen.setdefault(name, tuple(out.shape))
        return hook

    hooks = [m.register_forward_hook(record(name))
             for name, m in [("conv1", enc.conv[0]), ("conv2", enc.conv[1]), ("conv3", enc.conv[2]),
                             ("mel_pool", enc.mel_pool), ("temporal", enc.temporal), ("attention", enc.attention),
                             ("fusion", model.heads[0].fusion)]]
    out = model(audio)
    for hook in hooks:
        hook.remove()
    n = 2 * B  # the finger's two microphones go through its encoder together
    assert seen == {"conv1": (n, 32, 19, 32), "conv2": (n, 64, 19, 16), "conv3": (n, 128, 19, 8),
                    "mel_pool": (n, 128, 19, 1), "temporal": (n, 128, 19), "attention": (n, 128),
                    "fusion": (B, 128)}
    assert set(out) == {"onset_logit", "slip_logit", "magnitude"}
    assert all(v.shape == (B, 4) for v in out.values())


@pytest.mark.parametrize("variant", ["ie_ih", "se_ih", "se_sh"])
def test_variants_forward_and_backward(variant, audio):
    model = TactileEstimator(variant)
    out = model(audio)
    assert all(v.shape == (B, 4) and torch.isfinite(v).all() for v in out.values())
    (out["onset_logit"].sum() + out["slip_logit"].sum() + out["magnitude"].sum()).backward()
    assert model.gate_logits.grad is not None and torch.all(model.gate_logits.grad != 0)


def test_parameter_counts():
    counts = {v: TactileEstimator(v).parameter_counts() for v in ("ie_ih", "se_ih", "se_sh")}
    assert counts["ie_ih"]["total"] > counts["se_ih"]["total"] > counts["se_sh"]["total"]
    per_finger = counts["ie_ih"]["per_finger"]
    assert len(set(per_finger)) == 1
    assert per_finger[0] == pytest.approx(455_000, rel=0.02)  # the paper's Table S.1 build
    assert counts["ie_ih"]["total"] == 4 * per_finger[0]
    # the shared variants: one encoder; se_sh also one head set
    assert counts["se_ih"]["encoders"] == counts["se_sh"]["encoders"] == counts["ie_ih"]["encoders"] // 4
    assert counts["se_sh"]["heads"] == counts["se_ih"]["heads"] // 4
    assert counts["se_sh"]["total"] == per_finger[0] - 2 + 8  # one finger's network with all 8 gates
    summary = TactileEstimator("ie_ih").summary()
    assert "(2, 32, 19, 32)" in summary and f"{per_finger[0]:,}" in summary


def test_microphone_gates_scale_each_microphone(audio):
    model = TactileEstimator("se_sh").eval()
    with torch.no_grad():
        base = model(audio)
        model.gate_logits[0:2] = -30.0  # index finger's microphones off
        off = model(audio)
        # the index finger's slip logit no longer depends on its audio
        other = audio.clone()
        other[:, 0:2] *= 3.0
        off2 = model(other)
    assert not torch.allclose(base["slip_logit"][:, 0], off["slip_logit"][:, 0])
    torch.testing.assert_close(off["slip_logit"][:, 0], off2["slip_logit"][:, 0], atol=1e-5, rtol=0)
    torch.testing.assert_close(off["slip_logit"][:, 1:], base["slip_logit"][:, 1:])


def test_predict_probabilities_and_legacy_vector(audio):
    model = TactileEstimator("se_sh")
    head = model.heads[0]
    with torch.no_grad():
        head.slip.weight.zero_()
        head.onset.weight.zero_()
        head.slip.bias.fill_(5.0)  # every finger slips
        head.onset.bias.fill_(-5.0)  # no onset
    model.train()
    pred = model.predict(audio)
    assert model.training  # mode restored
    assert pred["tactile"].shape == (B, schema.TACTILE_DIM)
    assert torch.all(pred["slip_prob"] > 0.99) and torch.all(pred["onset_prob"] < 0.01)
    for i, finger in enumerate(schema.FINGERS):
        assert torch.all(pred["tactile"][:, schema.tactile_index(finger, "slip")] == 1.0)
        assert torch.all(pred["tactile"][:, schema.tactile_index(finger, "onset")] == 0.0)
        m = pred["tactile"][:, schema.tactile_index(finger, "slip_magnitude")]
        torch.testing.assert_close(m, pred["magnitude"][:, i].clamp(0, 0.05))
    with torch.no_grad():
        head.slip.bias.fill_(-5.0)
    assert torch.all(model.predict(audio)["tactile"][:, 1::3] == 0.0)  # no slip: no magnitude


def test_wrong_audio_shape_is_refused():
    with pytest.raises(ValueError, match="audio of the wrong shape"):
        TactileEstimator("se_sh")(torch.zeros(2, 4, WINDOW))
    with pytest.raises(ValueError, match="variant"):
        TactileEstimator("shared")


# ── a short training run ────────────────────────────────────────────────────────────────────────────


def _slip_windows(n: int, g: torch.Generator):
    """Windows of background noise; in half of them the index finger slips, and its two microphones carry
    high-frequency friction noise whose amplitude is proportional to the slip speed."""
    audio = torch.randn(n, 8, WINDOW, generator=g) * 1e-3
    slip = (torch.rand(n, generator=g) < 0.5).float()
    speed = torch.where(slip > 0, 0.008 + 0.042 * torch.rand(n, generator=g), 0.004 * torch.rand(n, generator=g))
    burst = torch.randn(n, 2, WINDOW, generator=g)
    burst = burst - torch.roll(burst, 1, -1)  # first difference: a high-pass
    audio[:, 0:2] += burst * (0.3 * speed * slip)[:, None, None]
    labels = {k: torch.zeros(n, 4) for k in (schema.LABEL_ONSET_KEY, schema.LABEL_SLIP_KEY,
                                             schema.LABEL_SLIP_SPEED_KEY)}
    labels[schema.LABEL_SLIP_KEY][:, 0] = slip
    labels[schema.LABEL_SLIP_SPEED_KEY][:, 0] = speed
    return audio, labels


def _scores(model, audio, labels) -> metrics.FingerScores:
    pred = model.predict(audio)
    s = metrics.FingerScores()
    s.add(labels[schema.LABEL_ONSET_KEY][:, 0].numpy(), pred["onset_prob"][:, 0].numpy(),
          labels[schema.LABEL_SLIP_KEY][:, 0].numpy(), pred["slip_prob"][:, 0].numpy(),
          labels[schema.LABEL_SLIP_SPEED_KEY][:, 0].numpy(), pred["magnitude"][:, 0].numpy())
    return s


@pytest.fixture
def one_thread():
    """Small kernels run faster on one thread, and much faster when other processes share the CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_short_training_run_learns_slip_and_speed(one_thread):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    train_audio, train_labels = _slip_windows(256, g)
    val_audio, val_labels = _slip_windows(128, g)
    # the real layer structure at a quarter of the widths, dropout off, so 120 small CPU steps suffice
    arch = Architecture(conv_channels=(8, 16, 32), temporal_channels=(32, 32), fusion_dim=32, dropout=0.0)
    model = TactileEstimator("se_sh", architecture=arch)
    model.set_feature_stats(compute_feature_stats(train_audio.split(128)))
    loss_fn = TactileLoss()

    def val_loss() -> float:
        model.eval()
        with torch.no_grad():
            value = float(loss_fn(model(val_audio), val_labels)["loss"])
        model.train()
        return value

    before = val_loss()
    steps = 120
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    order = torch.Generator().manual_seed(1)
    for _ in range(steps):
        idx = torch.randint(0, len(train_audio), (8,), generator=order)
        loss = loss_fn(model(train_audio[idx]), {k: v[idx] for k, v in train_labels.items()})["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    after = val_loss()
    assert after < 0.3 * before

    scores = _scores(model, val_audio, val_labels)
    slipping = val_labels[schema.LABEL_SLIP_KEY][:, 0] > 0.5
    # trivial baselines: never slipping (F1 = 0); the training set's mean slipping speed for every frame
    never = metrics.FingerScores()
    zeros = np.zeros(len(val_audio))
    never.add(zeros, zeros, val_labels[schema.LABEL_SLIP_KEY][:, 0].numpy(), zeros,
              val_labels[schema.LABEL_SLIP_SPEED_KEY][:, 0].numpy(), zeros)
    mean_speed = train_labels[schema.LABEL_SLIP_SPEED_KEY][train_labels[schema.LABEL_SLIP_KEY][:, 0] > 0.5, 0].mean()
    baseline_mae = float((val_labels[schema.LABEL_SLIP_SPEED_KEY][slipping, 0] - mean_speed).abs().mean()) * 1000
    assert never.slip_f1 == 0.0
    assert scores.slip_f1 > 0.6
    assert scores.slip_mae_mm_s < 0.5 * baseline_mae


def test_pad_mask_is_applied_inside_forward(audio):
    model = TactileEstimator("se_sh").eval()
    pad = torch.zeros(B, WINDOW, dtype=torch.bool)
    pad[:, :4000] = True
    zeroed = audio.clone()
    zeroed[:, :, :4000] = 0.0
    with torch.no_grad():
        a, b = model(audio, pad), model(zeroed)
    for key in a:
        torch.testing.assert_close(a[key], b[key])
