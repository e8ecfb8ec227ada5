"""ManiWAV-style augmentation of training windows: recorded no-event audio added, gain, microphone dropout,
small time shifts (audio level) and SpecAugment masks (on the normalised log-mel).

Off by default and in the paper's preset (the paper trains without it). The audio-level transforms change a
window's audio, so a run with them computes every training window's features afresh (the feature cache
serves validation only). Choices and their defaults: ``docs/estimator.md``, "Augmentation".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vibeact import schema


@dataclass
class AugmentConfig:
    """What each training window may get; every draw is per window (per microphone where it says so)."""

    enabled: bool = False
    #: probability that a window gets a recorded no-event window (another frame's audio: servo and arm noise
    #: with no onset or slip on any finger) added
    noise_prob: float = 0.5
    #: that window's gain [dB], uniform in the range
    noise_gain_db: tuple[float, float] = (-12.0, 0.0)
    #: no-event windows kept for it (drawn once per run from the training frames)
    noise_bank: int = 256
    #: the window's gain [dB], uniform, the same for its 8 microphones
    gain_db: tuple[float, float] = (-6.0, 6.0)
    #: probability that a microphone is silenced (per microphone)
    channel_dropout: float = 0.1
    #: the audio moves by up to this much either way, uniform in samples; the vacated end is silence
    max_shift_s: float = 0.005
    #: SpecAugment, per microphone: this many time masks of up to ``time_mask_frames`` frames and frequency
    #: masks of up to ``freq_mask_bins`` mel bins, set to 0 (the training mean after normalisation)
    time_masks: int = 1
    time_mask_frames: int = 2
    freq_masks: int = 2
    freq_mask_bins: int = 8

    def __post_init__(self) -> None:
        for name in ("noise_prob", "channel_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"augment.{name} = {getattr(self, name)}: expected a probability in [0, 1]")
        for name in ("noise_gain_db", "gain_db"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"augment.{name} = {getattr(self, name)}: expected (low, high) with low <= high")
        if self.max_shift_s < 0 or min(self.time_masks, self.time_mask_frames, self.freq_masks,
                                        self.freq_mask_bins, self.noise_bank) < 0:
            raise ValueError("augment: shifts, mask counts, mask widths and the bank size must be >= 0")


# ── the transforms, on explicit draws (tested against naive loops) ─────────────────────────────────────


def apply_gain(audio: torch.Tensor, gain_db: torch.Tensor) -> torch.Tensor:
    """``audio`` (B, M, S) × 10^(gain_db / 20), ``gain_db`` (B,)."""
    return audio * torch.pow(10.0, gain_db / 20.0).to(audio.dtype)[:, None, None]


def add_noise(audio: torch.Tensor, noise: torch.Tensor, gain_db: torch.Tensor, use: torch.Tensor) -> torch.Tensor:
    """``audio`` + 10^(gain_db / 20) · ``noise`` where ``use`` (B,) is true; ``noise`` (B, M, S)."""
    scale = torch.where(use, torch.pow(10.0, gain_db / 20.0), torch.zeros_like(gain_db)).to(audio.dtype)
    return audio + scale[:, None, None] * noise


def drop_channels(audio: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """``audio`` (B, M, S) with the microphones where ``keep`` (B, M) is false silenced."""
    return audio * keep.to(audio.dtype)[:, :, None]


def shift(audio: torch.Tensor, pad: torch.Tensor, samples: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each window moved by ``samples[b]`` (B,): ``out[..., t] = audio[..., t - k]``, silence (and ``pad``
    true) where ``t - k`` leaves the window. ``pad`` (B, S)."""
    n = audio.shape[-1]
    src = torch.arange(n, device=audio.device)[None, :] - samples[:, None]  # (B, S)
    inside = (src >= 0) & (src < n)
    idx = src.clamp(0, n - 1)
    moved = torch.gather(audio, 2, idx[:, None, :].expand_as(audio)) * inside[:, None, :].to(audio.dtype)
    moved_pad = torch.gather(pad, 1, idx) | ~inside
    return moved, moved_pad


def mask_spectrogram(logmel: torch.Tensor, starts: torch.Tensor, widths: torch.Tensor, axis: int) -> torch.Tensor:
    """``logmel`` (B, M, T, F) with masks set to 0: mask ``j`` of microphone ``(b, m)`` covers
    ``[starts[b, m, j], starts + widths)`` along ``axis`` (2: frames, 3: mel bins); ``starts``, ``widths``
    (B, M, J)."""
    n = logmel.shape[axis]
    pos = torch.arange(n, device=logmel.device)
    covered = ((pos >= starts[..., None]) & (pos < (starts + widths)[..., None])).any(dim=2)  # (B, M, n)
    covered = covered[:, :, :, None] if axis == 2 else covered[:, :, None, :]
    return logmel.masked_fill(covered, 0.0)


# ── the augmenter ──────────────────────────────────────────────────────────────────────────────────────


def no_event_frames(onset: np.ndarray, slip: np.ndarray, episode_from: Sequence[int], episode_to: Sequence[int],
                    window_frames: int) -> np.ndarray:
    """Window indices whose window (the frame and the ``window_frames - 1`` before it, within its episode)
    holds no onset and no slip on any finger; ``onset``, ``slip`` (frames, fingers) label columns."""
    event = (onset > 0.5).any(axis=1) | (slip > 0.5).any(axis=1)
    out = []
    for a, b in zip(episode_from, episode_to, strict=True):
        ev = np.concatenate([[0], np.cumsum(event[a:b])])
        ends = np.arange(1, b - a + 1)
        starts = np.maximum(ends - window_frames, 0)
        out.append(a + np.flatnonzero(ev[ends] - ev[starts] == 0))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


class Augmenter:
    """Draws and applies :class:`AugmentConfig`'s transforms to training batches, from its own generator."""

    def __init__(self, cfg: AugmentConfig, noise: torch.Tensor | None, seed: int) -> None:
        self.cfg = cfg
        self.noise = noise if noise is not None and len(noise) else None
        self.gen = torch.Generator().manual_seed(seed)

    def _uniform(self, shape: Sequence[int], lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(tuple(shape), generator=self.gen)

    def audio(self, audio: torch.Tensor, pad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The audio-level transforms: noise, gain, microphone dropout, shift (in that order)."""
        c, (b, m, _) = self.cfg, audio.shape
        if self.noise is not None and c.noise_prob > 0:
            pick = torch.randint(len(self.noise), (b,), generator=self.gen)
            use = torch.rand(b, generator=self.gen) < c.noise_prob
            audio = add_noise(audio, self.noise[pick].to(audio.device), self._uniform((b,), *c.noise_gain_db)
                              .to(audio.device), use.to(audio.device))
        if c.gain_db != (0.0, 0.0):
            audio = apply_gain(audio, self._uniform((b,), *c.gain_db).to(audio.device))
        if c.channel_dropout > 0:
            audio = drop_channels(audio, (torch.rand(b, m, generator=self.gen) >= c.channel_dropout)
                                  .to(audio.device))
        k = round(c.max_shift_s * schema.AUDIO_SAMPLE_RATE)
        if k > 0:
            audio, pad = shift(audio, pad, torch.randint(-k, k + 1, (b,), generator=self.gen).to(audio.device))
        return audio, pad

    def spectrogram(self, logmel: torch.Tensor) -> torch.Tensor:
        """SpecAugment time and frequency masks on the normalised log-mel (B, M, T, F)."""
        c, (b, m, t, f) = self.cfg, logmel.shape
        for axis, count, width, size in ((2, c.time_masks, c.time_mask_frames, t), (3, c.freq_masks,
                                                                                    c.freq_mask_bins, f)):
            if count and width:
                widths = torch.randint(0, width + 1, (b, m, count), generator=self.gen)
                starts = (torch.rand(b, m, count, generator=self.gen) * (size - widths + 1)).long()
                logmel = mask_spectrogram(logmel, starts.to(logmel.device), widths.to(logmel.device), axis)
        return logmel

    def features(self, model, batch: dict, logmel_key: str, amplitude_key: str) -> dict:
        """``batch`` (raw audio and labels) → the same batch with augmented features under the given keys."""
        audio, pad = self.audio(batch[schema.AUDIO_KEY], batch[schema.AUDIO_PAD_KEY])
        with torch.no_grad():
            logmel, amp = model.features(audio, pad)
        return {**batch, logmel_key: self.spectrogram(logmel), amplitude_key: amp}
