"""Estimator input features of a 200 ms fingertip audio window: absolute log-mel and amplitude scalars.

One module, used by training and by inference (the estimator calls it inside its ``forward``), so the two
can never compute different features.

Log-mel (per microphone)
    torchaudio ``MelSpectrogram`` at 48 kHz: Hann window, ``n_fft`` 2048, hop 512, ``center=True`` with
    reflect padding, power 2, 64 HTK mel bands from 500 Hz to Nyquist, no filter normalisation. With
    ``center=True`` a window of 9600 samples gives ``1 + 9600 // 512 = 19`` frames, frame ``t`` centred on
    sample ``512 t``. Power is turned into **absolute** dB with a fixed reference: ``10 log10(max(p, amin))
    - 10 log10(ref)`` with ``amin = 1e-10`` and ``ref = 1`` (digital full scale), and no per-window max
    normalisation (``top_db=None``), so a window ten times louder reads 20 dB higher. Output per window:
    ``(8, 19, 64)`` = (microphone, time, mel).

Amplitude scalars (per microphone, all in dB re full scale, floored at ``amin``)
    ``rms_db``
        RMS over the whole 200 ms window: the window's vibration energy.
    ``recent_rms_db``
        RMS over the last 50 ms: the labels belong to the window's *end*, and slip that started or stopped
        inside the window is better told by its most recent part.
    ``peak_db``
        Peak absolute sample: impacts and stick-slip bursts are impulsive; the crest (peak minus RMS)
        separates them from steady sliding noise.
    ``high_band_rms_db``
        RMS above 2 kHz (ideal brick-wall high-pass through the window's FFT, Parseval-exact): friction
        noise is broadband and rises with sliding speed, while the structure-borne noise of the arm and the
        hand's motors sits mostly below 2 kHz.

    Why they exist: slip *magnitude* scales with the vibration energy. The log-mel keeps the absolute level
    (dataset-wide, not per-window, normalisation), but only implicitly after the encoder: ReLU, max-pooling
    over frequency, average pooling over mels and attention pooling over time favour spectral shape and
    timing over total energy. The magnitude head therefore also receives these four energy measures
    directly (dataset-normalised like the log-mel), a near-linear handle on log speed.

Normalisation
    :class:`FeatureStats` holds dataset-wide per-microphone mean / std of the log-mel dB values (one scalar
    pair per microphone, over all frames and mel bands) and of each amplitude scalar (a pair per microphone
    and scalar), computed from the training split by :func:`compute_feature_stats`, which streams over a
    DataLoader. The statistics are saved with the model (in its JSON config).

Padding
    Samples before an episode's start are zeros (the pad mask of a training sample says which). They are
    used as they are — silence — so training and a streaming buffer that starts with zeros agree; passing
    the mask forces those samples to zero. :func:`compute_feature_stats` leaves padded frames (whose centre
    sample is padding) and fully padded windows out of the statistics.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torchaudio
from torch import nn

from vibeact import schema
from vibeact.errors import VibeactDataError

#: Names of the amplitude scalars, in the order of the last feature axis.
AMPLITUDE_SCALARS = ("rms_db", "recent_rms_db", "peak_db", "high_band_rms_db")
NUM_AMPLITUDE_SCALARS = len(AMPLITUDE_SCALARS)


@dataclass(frozen=True)
class FeatureConfig:
    """Feature settings (saved in every estimator checkpoint)."""

    sample_rate: int = schema.AUDIO_SAMPLE_RATE
    window_samples: int = schema.AUDIO_WINDOW_SAMPLES
    n_fft: int = 2048
    hop_length: int = 512
    n_mels: int = 64
    f_min: float = 500.0
    f_max: float | None = None  # None: Nyquist
    mel_scale: str = "htk"
    amin: float = 1e-10  # power floor before dB
    ref: float = 1.0  # fixed dB reference power (full scale)
    recent_s: float = 0.05  # span of recent_rms_db
    high_band_hz: float = 2000.0  # lower edge of high_band_rms_db

    @property
    def frames(self) -> int:
        """STFT frames of one window (``center=True``)."""
        return 1 + self.window_samples // self.hop_length

    @property
    def recent_samples(self) -> int:
        return round(self.recent_s * self.sample_rate)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: Mapping) -> FeatureConfig:
        known = cls.__dataclass_fields__
        return cls(**{k: v for k, v in dict(raw).items() if k in known})


def _db(power: torch.Tensor, cfg: FeatureConfig) -> torch.Tensor:
    return 10.0 * torch.log10(torch.clamp(power, min=cfg.amin)) - 10.0 * math.log10(max(cfg.amin, cfg.ref))


class LogMel(nn.Module):
    """``(..., samples)`` audio → ``(..., frames, n_mels)`` absolute log-mel dB (time before mel)."""

    def __init__(self, config: FeatureConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or FeatureConfig()
        self.mel = torchaudio.transforms.MelSpectrogram(
            sample_rate=cfg.sample_rate, n_fft=cfg.n_fft, hop_length=cfg.hop_length, n_mels=cfg.n_mels,
            f_min=cfg.f_min, f_max=cfg.f_max, power=2.0, center=True, pad_mode="reflect", norm=None,
            mel_scale=cfg.mel_scale,
        )
        # the window and the mel filterbank follow from the config: keep them out of checkpoints' weights
        for module in (self.mel.spectrogram, self.mel.mel_scale):
            for name, buf in list(module.named_buffers(recurse=False)):
                module.register_buffer(name, buf.contiguous().clone(), persistent=False)
        self.to_db = torchaudio.transforms.AmplitudeToDB(stype="power", top_db=None)
        self.to_db.amin = cfg.amin
        self.to_db.ref_value = cfg.ref
        self.to_db.db_multiplier = math.log10(max(cfg.amin, cfg.ref))

    def forward(self, audio: torch.Tensor, pad: torch.Tensor | None = None) -> torch.Tensor:
        audio = _apply_pad(audio, pad)
        return self.to_db(self.mel(audio)).transpose(-1, -2)


def _apply_pad(audio: torch.Tensor, pad: torch.Tensor | None) -> torch.Tensor:
    if pad is None:
        return audio
    pad = pad.to(torch.bool)
    while pad.dim() < audio.dim():  # (B, samples) → (B, 1, samples): one mask for all microphones
        pad = pad.unsqueeze(-2)
    return audio.masked_fill(pad, 0.0)


def amplitude_scalars(audio: torch.Tensor, config: FeatureConfig | None = None,
                      pad: torch.Tensor | None = None) -> torch.Tensor:
    """``(..., samples)`` audio → ``(..., 4)`` dB scalars in the order of :data:`AMPLITUDE_SCALARS`."""
    cfg = config or FeatureConfig()
    audio = _apply_pad(audio, pad)
    n = audio.shape[-1]
    power = audio.square()
    mean_power = power.mean(-1)
    recent_power = power[..., -min(cfg.recent_samples, n):].mean(-1)
    peak_power = power.amax(-1)
    spectrum = torch.fft.rfft(audio, dim=-1).abs().square()
    freqs = torch.fft.rfftfreq(n, d=1.0 / cfg.sample_rate, device=audio.device)
    # Parseval: mean(x^2) = (|X_0|^2 + 2 sum_k |X_k|^2 (+ |X_N/2|^2 once, N even)) / N^2
    weight = torch.where(freqs > cfg.high_band_hz, 2.0, 0.0).to(spectrum.dtype)
    if n % 2 == 0 and freqs[-1] > cfg.high_band_hz:
        weight[-1] = 1.0
    high_power = (spectrum * weight).sum(-1) / (n * n)
    return _db(torch.stack([mean_power, recent_power, peak_power, high_power], dim=-1), cfg)


def frame_pad_mask(pad: torch.Tensor, config: FeatureConfig | None = None) -> torch.Tensor:
    """``(..., samples)`` sample pad mask → ``(..., frames)``: True where a frame's centre sample is padding."""
    cfg = config or FeatureConfig()
    centres = torch.arange(cfg.frames, device=pad.device) * cfg.hop_length
    return pad.to(torch.bool)[..., centres.clamp(max=pad.shape[-1] - 1)]


# ── dataset-wide normalisation ─────────────────────────────────────────────────────────────────────────


@dataclass
class FeatureStats:
    """Per-microphone mean / std of the log-mel dB values and of the amplitude scalars.

    ``logmel_mean``/``logmel_std``: ``(8,)``; ``amplitude_mean``/``amplitude_std``: ``(8, 4)``; ``frames`` and
    ``windows``: how many (unpadded) frames and windows they were computed from (0: identity statistics).
    """

    logmel_mean: list[float] = field(default_factory=lambda: [0.0] * schema.NUM_MICROPHONES)
    logmel_std: list[float] = field(default_factory=lambda: [1.0] * schema.NUM_MICROPHONES)
    amplitude_mean: list[list[float]] = field(
        default_factory=lambda: [[0.0] * NUM_AMPLITUDE_SCALARS for _ in range(schema.NUM_MICROPHONES)])
    amplitude_std: list[list[float]] = field(
        default_factory=lambda: [[1.0] * NUM_AMPLITUDE_SCALARS for _ in range(schema.NUM_MICROPHONES)])
    frames: int = 0
    windows: int = 0

    @property
    def fitted(self) -> bool:
        return self.windows > 0

    def to_json(self) -> dict:
        return {
            "microphones": list(schema.MICROPHONES),
            "amplitude_scalars": list(AMPLITUDE_SCALARS),
            "logmel_mean": [float(v) for v in self.logmel_mean],
            "logmel_std": [float(v) for v in self.logmel_std],
            "amplitude_mean": [[float(v) for v in row] for row in self.amplitude_mean],
            "amplitude_std": [[float(v) for v in row] for row in self.amplitude_std],
            "frames": int(self.frames),
            "windows": int(self.windows),
        }

    @classmethod
    def from_json(cls, raw: Mapping, *, file: str | None = None) -> FeatureStats:
        raw = dict(raw)
        mics = raw.get("microphones", list(schema.MICROPHONES))
        if list(mics) != list(schema.MICROPHONES):
            raise VibeactDataError("feature statistics for another microphone layout", file=file,
                                   field="stats.microphones", expected=str(list(schema.MICROPHONES)),
                                   found=str(mics))
        stats = cls(
            logmel_mean=[float(v) for v in raw["logmel_mean"]],
            logmel_std=[float(v) for v in raw["logmel_std"]],
            amplitude_mean=[[float(v) for v in row] for row in raw["amplitude_mean"]],
            amplitude_std=[[float(v) for v in row] for row in raw["amplitude_std"]],
            frames=int(raw.get("frames", 0)),
            windows=int(raw.get("windows", 0)),
        )
        shapes = {"logmel_mean": (schema.NUM_MICROPHONES,), "logmel_std": (schema.NUM_MICROPHONES,),
                  "amplitude_mean": (schema.NUM_MICROPHONES, NUM_AMPLITUDE_SCALARS),
                  "amplitude_std": (schema.NUM_MICROPHONES, NUM_AMPLITUDE_SCALARS)}
        for name, shape in shapes.items():
            found = np.asarray(getattr(stats, name)).shape
            if found != shape:
                raise VibeactDataError("feature statistics of the wrong shape", file=file, field=f"stats.{name}",
                                       expected=str(shape), found=str(found))
        return stats


class _Moments:
    """Streaming per-group mean / variance (Chan et al. pairwise merge, float64)."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.n = np.zeros(shape)
        self.mean = np.zeros(shape)
        self.m2 = np.zeros(shape)

    def add(self, values: np.ndarray, mask: np.ndarray, axis: tuple[int, ...]) -> None:
        """Merge ``values`` where ``mask`` (broadcastable), reducing over ``axis``."""
        mask = np.broadcast_to(mask, values.shape)
        n = mask.sum(axis=axis)
        safe = np.maximum(n, 1)
        mean = np.where(mask, values, 0.0).sum(axis=axis) / safe
        m2 = np.where(mask, (values - np.expand_dims(mean, axis)) ** 2, 0.0).sum(axis=axis)
        total = self.n + n
        delta = mean - self.mean
        frac = np.divide(n, total, out=np.zeros_like(total), where=total > 0)
        self.mean = self.mean + delta * frac
        self.m2 = self.m2 + m2 + delta**2 * self.n * frac
        self.n = total

    def std(self, floor: float) -> np.ndarray:
        var = np.divide(self.m2, self.n, out=np.ones_like(self.m2), where=self.n > 0)
        return np.maximum(np.sqrt(var), floor)


def compute_feature_stats(
    batches: Iterable,
    config: FeatureConfig | None = None,
    *,
    max_batches: int | None = None,
    std_floor: float = 1e-3,
    progress: bool = False,
) -> FeatureStats:
    """Dataset-wide normalisation statistics, streamed over a DataLoader of the training split.

    ``batches`` yields either dicts holding ``schema.AUDIO_KEY`` (``(B, 8, samples)``) and optionally
    ``schema.AUDIO_PAD_KEY`` (``(B, samples)``), as an :class:`~vibeact.data.training.AudioWindowDataset`
    DataLoader does, or bare audio tensors. Padded frames and fully padded windows are left out.
    """
    cfg = config or FeatureConfig()
    logmel = LogMel(cfg)
    mel_moments = _Moments((schema.NUM_MICROPHONES,))
    amp_moments = _Moments((schema.NUM_MICROPHONES, NUM_AMPLITUDE_SCALARS))
    iterator = iter(batches)
    if progress:
        from tqdm.auto import tqdm

        iterator = iter(tqdm(iterator, desc="feature stats", total=max_batches))
    for i, batch in enumerate(iterator):
        if max_batches is not None and i >= max_batches:
            break
        if isinstance(batch, Mapping):
            audio, pad = batch[schema.AUDIO_KEY], batch.get(schema.AUDIO_PAD_KEY)
        else:
            audio, pad = batch, None
        audio = torch.as_tensor(audio, dtype=torch.float32)
        if audio.dim() != 3 or audio.shape[1] != schema.NUM_MICROPHONES:
            raise VibeactDataError("audio batch of the wrong shape", field=schema.AUDIO_KEY,
                                   expected=f"(B, {schema.NUM_MICROPHONES}, samples)", found=str(tuple(audio.shape)))
        if pad is None:
            pad = torch.zeros(audio.shape[0], audio.shape[-1], dtype=torch.bool)
        pad = torch.as_tensor(pad, dtype=torch.bool)
        with torch.no_grad():
            mel = logmel(audio, pad).double().numpy()  # (B, 8, T, M)
            amp = amplitude_scalars(audio, cfg, pad).double().numpy()  # (B, 8, 4)
        frame_ok = ~frame_pad_mask(pad, cfg).numpy()  # (B, T)
        window_ok = ~pad.all(-1).numpy()  # (B,)
        mel_moments.add(mel, frame_ok[:, None, :, None], axis=(0, 2, 3))
        amp_moments.add(amp, window_ok[:, None, None], axis=(0,))
    return FeatureStats(
        logmel_mean=mel_moments.mean.tolist(),
        logmel_std=mel_moments.std(std_floor).tolist(),
        amplitude_mean=amp_moments.mean.tolist(),
        amplitude_std=amp_moments.std(std_floor).tolist(),
        frames=int(mel_moments.n[0] // cfg.n_mels),
        windows=int(amp_moments.n[0, 0]),
    )


class TactileFeatures(nn.Module):
    """Raw audio ``(B, 8, samples)`` → normalised log-mel ``(B, 8, frames, n_mels)`` and amplitude ``(B, 8, 4)``.

    The statistics are non-persistent buffers (they follow ``.to(device)``); a checkpoint stores them in
    its JSON config rather than among the weights.
    """

    def __init__(self, config: FeatureConfig | None = None, stats: FeatureStats | None = None) -> None:
        super().__init__()
        self.config = config or FeatureConfig()
        self.logmel = LogMel(self.config)
        self.register_buffer("logmel_mean", torch.zeros(schema.NUM_MICROPHONES), persistent=False)
        self.register_buffer("logmel_std", torch.ones(schema.NUM_MICROPHONES), persistent=False)
        self.register_buffer("amplitude_mean", torch.zeros(schema.NUM_MICROPHONES, NUM_AMPLITUDE_SCALARS),
                             persistent=False)
        self.register_buffer("amplitude_std", torch.ones(schema.NUM_MICROPHONES, NUM_AMPLITUDE_SCALARS),
                             persistent=False)
        self.stats = FeatureStats()
        self.set_stats(stats or FeatureStats())

    def set_stats(self, stats: FeatureStats) -> None:
        self.stats = stats
        for name in ("logmel_mean", "logmel_std", "amplitude_mean", "amplitude_std"):
            buf = getattr(self, name)
            buf.copy_(torch.as_tensor(getattr(stats, name), dtype=buf.dtype))

    def raw(self, audio: torch.Tensor, pad: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Unnormalised dB features: log-mel ``(B, 8, frames, n_mels)``, amplitude ``(B, 8, 4)``."""
        return self.logmel(audio, pad), amplitude_scalars(audio, self.config, pad)

    def forward(self, audio: torch.Tensor, pad: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        mel, amp = self.raw(audio, pad)
        mel = (mel - self.logmel_mean[:, None, None]) / self.logmel_std[:, None, None]
        amp = (amp - self.amplitude_mean) / self.amplitude_std
        return mel, amp
