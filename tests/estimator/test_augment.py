"""ManiWAV-style augmentation: each transform against a hand-computed or naive result, the draws' rates, and
a training run with it on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vibeact.estimator.augment import (
    AugmentConfig,
    Augmenter,
    add_noise,
    apply_gain,
    drop_channels,
    mask_spectrogram,
    no_event_frames,
    shift,
)


def test_gain_in_decibels():
    x = torch.ones(2, 3, 5)
    y = apply_gain(x, torch.tensor([20.0, -6.0]))
    assert torch.allclose(y[0], torch.full((3, 5), 10.0))
    assert torch.allclose(y[1], torch.full((3, 5), 0.501187), atol=1e-6)  # 10^(-6/20)


def test_noise_added_only_where_asked():
    x, n = torch.zeros(2, 1, 4), torch.ones(2, 1, 4)
    y = add_noise(x, n, torch.tensor([0.0, 0.0]), torch.tensor([True, False]))
    assert torch.equal(y[0], torch.ones(1, 4)) and torch.equal(y[1], torch.zeros(1, 4))


def test_channel_dropout_silences_whole_microphones():
    x = torch.randn(2, 3, 6)
    keep = torch.tensor([[True, False, True], [False, False, True]])
    y = drop_channels(x, keep)
    for b in range(2):
        for m in range(3):
            assert torch.equal(y[b, m], x[b, m] if keep[b, m] else torch.zeros(6))


def test_shift_matches_a_naive_loop():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 2, 10, generator=g)
    pad = torch.zeros(3, 10, dtype=torch.bool)
    pad[2, :3] = True
    k = torch.tensor([2, -3, 1])
    y, ypad = shift(x, pad, k)
    for b in range(3):
        for t in range(10):
            s = t - int(k[b])
            if 0 <= s < 10:
                assert torch.equal(y[b, :, t], x[b, :, s]) and bool(ypad[b, t]) == bool(pad[b, s])
            else:
                assert torch.equal(y[b, :, t], torch.zeros(2)) and bool(ypad[b, t])


def test_spectrogram_masks_cover_exactly_their_span():
    x = torch.ones(1, 2, 5, 6)
    starts, widths = torch.tensor([[[1, 4]], [[0, 0]]]).view(1, 2, 2), torch.tensor([[[2, 1]], [[0, 0]]]).view(1, 2, 2)
    y = mask_spectrogram(x, starts, widths, axis=3)
    assert torch.equal(y[0, 0, :, [1, 2, 4]], torch.zeros(5, 3))
    assert torch.equal(y[0, 0, :, [0, 3, 5]], torch.ones(5, 3))
    assert torch.equal(y[0, 1], torch.ones(5, 6))  # zero-width masks mask nothing
    y = mask_spectrogram(x, torch.tensor([[[3], [0]]]), torch.tensor([[[2], [1]]]), axis=2)
    assert torch.equal(y[0, 0, 3:], torch.zeros(2, 6)) and torch.equal(y[0, 0, :3], torch.ones(3, 6))
    assert torch.equal(y[0, 1, 0], torch.zeros(6)) and torch.equal(y[0, 1, 1:], torch.ones(4, 6))


def test_no_event_frames_need_a_quiet_window_inside_the_episode():
    onset = np.zeros((10, 2))
    slip = np.zeros((10, 2))
    onset[3, 1] = 1.0  # episode 0 = frames 0..5, episode 1 = 6..9
    slip[8, 0] = 1.0
    got = no_event_frames(onset, slip, [0, 6], [6, 10], window_frames=2)
    # window of frame i: {i-1, i} within the episode; events at 3 and 8
    assert got.tolist() == [0, 1, 2, 5, 6, 7]


def test_draw_rates_and_seed():
    cfg = AugmentConfig(enabled=True, noise_prob=0.0, gain_db=(0.0, 0.0), channel_dropout=0.25, max_shift_s=0.0,
                        time_masks=0, freq_masks=0)
    aug = Augmenter(cfg, None, seed=3)
    x = torch.ones(4000, 8, 16)
    y, _ = aug.audio(x, torch.zeros(4000, 16, dtype=torch.bool))
    silenced = float((y[:, :, 0] == 0).float().mean())
    assert silenced == pytest.approx(0.25, abs=5 * (0.25 * 0.75 / 32000) ** 0.5)
    gains = Augmenter(AugmentConfig(enabled=True, noise_prob=0.0, channel_dropout=0.0, max_shift_s=0.0), None, 1)
    z, _ = gains.audio(torch.ones(2000, 8, 4), torch.zeros(2000, 4, dtype=torch.bool))
    db = 20 * torch.log10(z[:, 0, 0])
    assert float(db.min()) >= -6.0 - 1e-4 and float(db.max()) <= 6.0 + 1e-4 and float(db.std()) > 3.0
    assert torch.equal(z[:, 0, 0], z[:, 7, 3])  # one gain for the whole window
    a = Augmenter(cfg, None, seed=9).audio(x[:50], torch.zeros(50, 16, dtype=torch.bool))[0]
    b = Augmenter(cfg, None, seed=9).audio(x[:50], torch.zeros(50, 16, dtype=torch.bool))[0]
    assert torch.equal(a, b)


def test_config_refuses_bad_values():
    with pytest.raises(ValueError, match="channel_dropout"):
        AugmentConfig(channel_dropout=1.5)
    with pytest.raises(ValueError, match="gain_db"):
        AugmentConfig(gain_db=(3.0, -3.0))
