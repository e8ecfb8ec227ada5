"""Log-mel and amplitude features of the estimator (vibeact.audio.features)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torchaudio

from vibeact import schema
from vibeact.audio.features import (
    AMPLITUDE_SCALARS,
    FeatureConfig,
    FeatureStats,
    LogMel,
    TactileFeatures,
    amplitude_scalars,
    compute_feature_stats,
    frame_pad_mask,
)
from vibeact.errors import VibeactDataError

RATE = 48_000
WINDOW = 9_600  # the tests state the rig's numbers themselves
FRAMES, MELS = 19, 64


def _noise(*shape: int, scale: float = 0.01, seed: int = 0) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed)) * scale


def _sine(freq: float, amp: float, n: int = WINDOW) -> torch.Tensor:
    t = torch.arange(n, dtype=torch.float64) / RATE
    return (amp * torch.sin(2 * math.pi * freq * t)).float()


def test_config_matches_the_paper():
    cfg = FeatureConfig()
    assert (cfg.sample_rate, cfg.window_samples, cfg.n_fft, cfg.hop_length, cfg.n_mels, cfg.f_min) == (
        RATE, WINDOW, 2048, 512, 64, 500.0)
    assert cfg.frames == 1 + WINDOW // 512 == FRAMES
    assert cfg.amin == 1e-10 and cfg.ref == 1.0
    assert FeatureConfig.from_json(cfg.to_json()) == cfg


def test_logmel_shape_and_direct_torchaudio_computation():
    audio = _noise(3, 8, WINDOW)
    mel = LogMel()(audio)
    assert mel.shape == (3, 8, FRAMES, MELS)
    # the same numbers from torch.stft + torchaudio's mel filterbank, written out here
    spec = torch.stft(audio.reshape(-1, WINDOW), n_fft=2048, hop_length=512, window=torch.hann_window(2048),
                      center=True, pad_mode="reflect", return_complex=True).abs() ** 2  # (24, 1025, 19)
    fb = torchaudio.functional.melscale_fbanks(n_freqs=1025, f_min=500.0, f_max=RATE / 2, n_mels=MELS,
                                               sample_rate=RATE, norm=None, mel_scale="htk")
    power = torch.einsum("nft,fm->ntm", spec, fb)
    expected = (10 * torch.log10(power.clamp(min=1e-10))).reshape(3, 8, FRAMES, MELS)
    torch.testing.assert_close(mel, expected, atol=1e-3, rtol=0)


def test_absolute_db_rises_20_db_per_factor_10():
    audio = _noise(2, 8, WINDOW, scale=1e-3)
    feats = TactileFeatures()
    mel1, amp1 = feats.raw(audio)
    mel10, amp10 = feats.raw(audio * 10)
    torch.testing.assert_close(mel10 - mel1, torch.full_like(mel1, 20.0), atol=1e-3, rtol=0)
    torch.testing.assert_close(amp10 - amp1, torch.full_like(amp1, 20.0), atol=1e-3, rtol=0)


def test_no_per_window_normalisation():
    """A silent window reads the floor (−100 dB), not 0 dB as a max-referenced spectrum would."""
    mel = LogMel()(torch.zeros(1, 8, WINDOW))
    assert torch.all(mel == -100.0)
    amp = amplitude_scalars(torch.zeros(1, 8, WINDOW))
    assert torch.all(amp == -100.0)


def test_amplitude_scalars_of_known_signals():
    cfg = FeatureConfig()
    high = _sine(6000.0, 0.1)
    low = _sine(600.0, 0.1)
    recent = torch.zeros(WINDOW)
    recent[-2400:] = _sine(6000.0, 0.1, 2400)
    amp = amplitude_scalars(torch.stack([high, low, recent]), cfg)
    names = {n: i for i, n in enumerate(AMPLITUDE_SCALARS)}
    rms_db = 20 * math.log10(0.1 / math.sqrt(2))
    assert amp[0, names["rms_db"]] == pytest.approx(rms_db, abs=0.01)
    assert amp[0, names["recent_rms_db"]] == pytest.approx(rms_db, abs=0.05)
    assert amp[0, names["peak_db"]] == pytest.approx(20 * math.log10(0.1), abs=0.01)
    assert amp[0, names["high_band_rms_db"]] == pytest.approx(rms_db, abs=0.01)  # all of it above 2 kHz
    assert amp[1, names["high_band_rms_db"]] < rms_db - 40  # a 600 Hz tone has (almost) none
    # energy only in the last 50 ms: the window RMS is a quarter of the power, the recent RMS all of it
    assert amp[2, names["recent_rms_db"]] == pytest.approx(rms_db, abs=0.05)
    assert amp[2, names["rms_db"]] == pytest.approx(rms_db - 10 * math.log10(4), abs=0.05)


def test_pad_mask_forces_zeros_and_marks_frames():
    audio = _noise(2, 8, WINDOW)
    pad = torch.zeros(2, WINDOW, dtype=torch.bool)
    pad[0, :5000] = True
    zeroed = audio.clone()
    zeroed[0, :, :5000] = 0
    torch.testing.assert_close(LogMel()(audio, pad), LogMel()(zeroed))
    torch.testing.assert_close(amplitude_scalars(audio, pad=pad), amplitude_scalars(zeroed))
    frames = frame_pad_mask(pad)
    assert frames.shape == (2, FRAMES)
    assert frames[0].tolist() == [512 * t < 5000 for t in range(FRAMES)]
    assert not frames[1].any()


def test_feature_stats_stream_equals_one_pass():
    audio = _noise(10, 8, WINDOW, scale=0.003) * torch.linspace(0.5, 4, 8)[None, :, None]
    pad = torch.zeros(10, WINDOW, dtype=torch.bool)
    pad[0] = True  # a window wholly before the episode start: left out entirely
    pad[1, :3000] = True
    batches = [{schema.AUDIO_KEY: audio[a:b], schema.AUDIO_PAD_KEY: pad[a:b]} for a, b in [(0, 3), (3, 4), (4, 10)]]
    stats = compute_feature_stats(batches)

    mel = LogMel()(audio, pad).double()
    amp = amplitude_scalars(audio, pad=pad).double()
    ok = ~frame_pad_mask(pad)
    for mic in range(8):
        values = mel[:, mic][ok]  # (frames kept, 64)
        assert stats.logmel_mean[mic] == pytest.approx(values.mean().item(), abs=1e-6)
        assert stats.logmel_std[mic] == pytest.approx(values.std(unbiased=False).item(), abs=1e-6)
    kept = amp[1:]
    np.testing.assert_allclose(stats.amplitude_mean, kept.mean(0).numpy(), atol=1e-6)
    np.testing.assert_allclose(stats.amplitude_std, kept.std(0, unbiased=False).numpy(), atol=1e-6)
    assert stats.windows == 9 and stats.frames == int(ok.sum())
    # louder microphones have higher mean dB: the statistics are per microphone
    assert np.all(np.diff(stats.logmel_mean) > 0)
    # bare tensors work too, and a round trip through JSON keeps everything
    assert compute_feature_stats([audio[1:]]).windows == 9
    assert FeatureStats.from_json(stats.to_json()) == stats


def test_normalised_features_use_the_stats():
    audio = _noise(4, 8, WINDOW, scale=0.002)
    stats = compute_feature_stats([audio])
    mel, amp = TactileFeatures(stats=stats)(audio)
    assert mel.shape == (4, 8, FRAMES, MELS) and amp.shape == (4, 8, len(AMPLITUDE_SCALARS))
    torch.testing.assert_close(mel.mean(dim=(0, 2, 3)), torch.zeros(8), atol=1e-4, rtol=0)
    torch.testing.assert_close(mel.std(dim=(0, 2, 3), unbiased=False), torch.ones(8), atol=1e-4, rtol=0)


def test_stats_for_another_microphone_layout_are_refused():
    raw = FeatureStats().to_json()
    raw["microphones"] = list(reversed(raw["microphones"]))
    with pytest.raises(VibeactDataError, match="stats.microphones"):
        FeatureStats.from_json(raw, file="config.json")
    with pytest.raises(VibeactDataError, match="audio batch of the wrong shape"):
        compute_feature_stats([torch.zeros(2, 4, WINDOW)])


def test_stats_from_a_training_dataloader(ingested):
    from vibeact.data.dataset import open_dataset
    from vibeact.data.training import AudioWindowDataset

    ds = AudioWindowDataset(open_dataset(ingested.repo_id, root=ingested.root))
    loader = torch.utils.data.DataLoader(ds, batch_size=32, shuffle=False)
    stats = compute_feature_stats(loader, max_batches=2)
    assert 0 < stats.windows <= 2 * 32
    assert all(np.isfinite(stats.logmel_mean)) and all(s > 0 for s in stats.logmel_std)
