"""The tactile estimator: fingertip audio window → per-finger contact onset, slip presence and slip speed.

Per finger, the subnetwork of the paper's Table S.1 (shapes for a batch of ``B`` windows)::

    finger's 2 microphones, normalised log-mel          (B, 2, 19, 64)   + amplitude scalars (B, 2, 4)
    microphone gating  × sigmoid(g_mic), one learnable gate per microphone  (B, 2, 19, 64)
    per microphone (encoder weights shared by the two microphones of the finger):
      conv block 1   Conv3x3 1→32,  BN, ReLU, MaxPool(1,2), Dropout 0.2   (B, 32, 19, 32)
      conv block 2   Conv3x3 32→64, BN, ReLU, MaxPool(1,2), Dropout 0.2   (B, 64, 19, 16)
      conv block 3   Conv3x3 64→128,BN, ReLU, MaxPool(1,2), Dropout 0.2   (B, 128, 19, 8)
      mel pooling    adaptive average over mels to 1                     (B, 128, 19, 1) → (B, 128, 19)
      temporal block Conv1d k5 128→256, BN, ReLU, Dropout 0.2             (B, 256, 19)
                     Conv1d k5 256→128, BN, ReLU, Dropout 0.2             (B, 128, 19)
      attention      score Linear 128→1 per step (the table's Conv1d k1), softmax over time, weighted sum  (B, 128)
    fusion           concat 2×128 → Linear 256→128, ReLU                  (B, 128)
    onset head       Linear 128→1                                         logit (sigmoid → probability)
    slip head        Linear 128→1                                         logit
    magnitude head   [fusion 128, amplitude 2×4] → Linear 136→1           slip speed in mm/s

The gates act on the spectrograms before the encoder, as the paper's text puts it ("a learnable
microphone-gating layer first suppresses noisy channels, after which the gated spectrograms are processed by
a convolutional encoder"); they start at sigmoid(0) = 0.5 (our choice; the paper gives no initial value). The
magnitude head is the table's single linear layer and its output is read in mm/s; ``forward`` returns
``magnitude`` in m/s (head output × :data:`MAGNITUDE_UNIT`) like every speed in vibeact. Choices and
deviations: ``docs/estimator.md``.

About 455K parameters per finger. Variants (``TactileEstimator(variant=...)``):

``"ie_ih"``  independent encoders, independent heads: four full subnetworks (the paper's model)
``"se_ih"``  one encoder shared by all eight microphones, independent fusion + heads per finger
``"se_sh"``  shared encoder and one fusion + heads module shared by the four fingers

The microphone gates are per microphone (8 numbers) in every variant. ``forward`` takes raw audio
``(B, 8, 9600)`` and computes the features inside (:mod:`vibeact.audio.features`), so training and
inference run the same code. Checkpoints: :mod:`vibeact.estimator.checkpoint`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from vibeact import schema, tactile
from vibeact.audio.features import NUM_AMPLITUDE_SCALARS, FeatureConfig, FeatureStats, TactileFeatures
from vibeact.errors import VibeactDataError
from vibeact.estimator import checkpoint as ckpt

VARIANTS = ("ie_ih", "se_ih", "se_sh")
OUTPUT_KEYS = ("onset_logit", "slip_logit", "magnitude")
#: The magnitude head's output unit [m/s]: it predicts slip speed in mm/s (Table S.1).
MAGNITUDE_UNIT = 0.001


@dataclass(frozen=True)
class Architecture:
    """Layer sizes of one finger subnetwork (defaults: Table S.1)."""

    conv_channels: tuple[int, ...] = (32, 64, 128)
    conv_kernel: int = 3
    temporal_channels: tuple[int, ...] = (256, 128)
    temporal_kernel: int = 5
    dropout: float = 0.2
    fusion_dim: int = 128

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, raw: Mapping | None) -> Architecture:
        raw = dict(raw or {})
        known = {f.name: f for f in dataclasses.fields(cls)}
        out = {}
        for k, v in raw.items():
            if k in known:
                out[k] = tuple(v) if isinstance(v, list) else v
        return cls(**out)

    @property
    def embed_dim(self) -> int:
        return self.temporal_channels[-1]


# ── building blocks ────────────────────────────────────────────────────────────────────────────────────

#: keep masks are drawn in 16-bit lanes: the drop probability is ``p`` rounded to a multiple of 2**-16
_LANE = 1 << 16


def keep_mask(x: torch.Tensor, p: float) -> tuple[torch.Tensor, float]:
    """A boolean keep mask shaped and laid out like ``x`` (each element kept independently with probability
    ``q`` = ``1 - p`` rounded to a multiple of 2**-16), and ``q``. Drawn from torch's generator, four elements
    per 64-bit random word."""
    kept = min(max(round((1.0 - p) * _LANE), 1), _LANE - 1)
    words = torch.empty((x.numel() + 3) // 4, dtype=torch.int64, device=x.device).random_(-(1 << 63), None)
    keep = words.view(torch.int16)[: x.numel()] < kept - _LANE // 2
    if x.dim() == 4 and not x.is_contiguous() and x.is_contiguous(memory_format=torch.channels_last):
        n, c, h, w = x.shape
        return keep.view(n, h, w, c).permute(0, 3, 1, 2), kept / _LANE
    return keep.view(x.shape), kept / _LANE


class Dropout(nn.Dropout):
    """Element-wise dropout, ``nn.Dropout``'s maths (zero with probability ``p``, scale the rest by 1 / (1 - p))
    with the mask of :func:`keep_mask`: torch's Bernoulli sampler was a quarter of a CPU training step
    (``docs/estimator.md``, "Training throughput"). Outside training, or at ``p = 0``, the identity."""

    #: False: torch's own sampler (``nn.Dropout``), for the benchmark's baseline rows
    fast_mask: bool = True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        if not self.fast_mask or self.p < 1.0 / _LANE:  # below a lane's resolution: torch's sampler
            return super().forward(x)
        if self.p == 1.0:
            return x * 0.0
        keep, q = keep_mask(x, self.p)
        return x * (keep.to(x.dtype) * (1.0 / q))


class ConvBlock(nn.Sequential):
    """3×3 conv, BatchNorm, ReLU, frequency-only max-pool (1, 2), dropout: (N, Cin, T, F) → (N, Cout, T, F/2)."""

    def __init__(self, cin: int, cout: int, kernel: int = 3, dropout: float = 0.2) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, kernel, padding=kernel // 2),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            nn.MaxPool2d((1, 2)),
            Dropout(dropout),
        )


class TemporalBlock(nn.Sequential):
    """Conv1d, BatchNorm, ReLU, dropout: (N, Cin, T) → (N, Cout, T) (the paper's dropout after every conv)."""

    def __init__(self, cin: int, cout: int, kernel: int = 5, dropout: float = 0.2) -> None:
        super().__init__(
            nn.Conv1d(cin, cout, kernel, padding=kernel // 2),
            nn.BatchNorm1d(cout),
            nn.ReLU(inplace=True),
            Dropout(dropout),
        )


class AttentionPool(nn.Module):
    """Learned score per time step, softmax over time, weighted sum: (N, C, T) → (N, C)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.score = nn.Linear(channels, 1)

    def weights(self, x: torch.Tensor) -> torch.Tensor:
        """Attention weights (N, T), summing to 1 over time."""
        return torch.softmax(self.score(x.transpose(1, 2)).squeeze(-1), dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("nct,nt->nc", x, self.weights(x))


def _as_channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` (N, C, H, W) with channels-last strides. A one-channel tensor is contiguous in both layouts and
    ``contiguous(memory_format=channels_last)`` leaves its NCHW strides, which make the first conv (and so every
    layer after it) run NCHW: such a tensor is given the NHWC strides as a view."""
    if x.shape[1] == 1 and x.is_contiguous():
        return x.as_strided(x.shape, (x.stride(0), 1, x.stride(2), x.stride(3)))
    return x.contiguous(memory_format=torch.channels_last)


class MicrophoneEncoder(nn.Module):
    """One microphone's log-mel ``(N, 1, T, F)`` → embedding ``(N, 128)``.

    Submodules in order: ``conv`` (the conv blocks), ``mel_pool``, ``temporal``, ``attention``.
    """

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        chans = (1, *arch.conv_channels)
        self.conv = nn.Sequential(*[ConvBlock(a, b, arch.conv_kernel, arch.dropout)
                                    for a, b in zip(chans[:-1], chans[1:], strict=True)])
        self.mel_pool = nn.AdaptiveAvgPool2d((None, 1))
        tchans = (arch.conv_channels[-1], *arch.temporal_channels)
        self.temporal = nn.Sequential(*[TemporalBlock(a, b, arch.temporal_kernel, arch.dropout)
                                        for a, b in zip(tchans[:-1], tchans[1:], strict=True)])
        self.attention = AttentionPool(arch.embed_dim)

    #: run the conv blocks on channels-last (NHWC) activations: oneDNN's native layout on CPU, so no layout
    #: reorder around every conv (measured in benchmarks/estimator.py); the same maths as NCHW
    channels_last: bool = True

    def sequence(self, x: torch.Tensor) -> torch.Tensor:
        """Per-step features before attention pooling: (N, 1, T, F) → (N, 128, T)."""
        if self.channels_last:
            x = _as_channels_last(x)
        return self.temporal(self.mel_pool(self.conv(x)).squeeze(-1).contiguous())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.attention(self.sequence(x))


class FingerHeads(nn.Module):
    """Fusion of a finger's two microphone embeddings, and the onset / slip / magnitude heads."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        e = arch.embed_dim
        self.fusion = nn.Sequential(nn.Linear(schema.MICS_PER_FINGER * e, arch.fusion_dim), nn.ReLU(inplace=True))
        self.onset = nn.Linear(arch.fusion_dim, 1)
        self.slip = nn.Linear(arch.fusion_dim, 1)
        self.magnitude = nn.Linear(arch.fusion_dim + schema.MICS_PER_FINGER * NUM_AMPLITUDE_SCALARS, 1)

    def forward(self, embeddings: torch.Tensor, amplitude: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``embeddings`` (N, 2, 128), ``amplitude`` (N, 2, 4) → onset logit, slip logit, magnitude [m/s], each
        (N,)."""
        h = self.fusion(embeddings.flatten(1))
        mag_mm_s = self.magnitude(torch.cat([h, amplitude.flatten(1)], dim=1))
        return self.onset(h).squeeze(-1), self.slip(h).squeeze(-1), mag_mm_s.squeeze(-1) * MAGNITUDE_UNIT


def _count(modules) -> int:
    seen: dict[int, int] = {}
    for m in modules:
        for p in (m.parameters() if isinstance(m, nn.Module) else [m]):
            seen[id(p)] = p.numel()
    return sum(seen.values())


# ── the estimator ─────────────────────────────────────────────────────────────────────────────────────


class TactileEstimator(
    nn.Module,
    PyTorchModelHubMixin,
    library_name="vibeact",
    tags=["vibeact", "tactile", "audio", "robotics"],
):
    """Audio ``(B, 8, 9600)`` → per-finger onset / slip logits and slip speed, ``(B, 4)`` each.

    Parameters
    ----------
    variant
        ``"ie_ih"``, ``"se_ih"`` or ``"se_sh"`` (see the module docstring).
    features
        :class:`~vibeact.audio.features.FeatureConfig` (or its JSON dict).
    stats
        :class:`~vibeact.audio.features.FeatureStats` (or its JSON dict); identity until fitted.
    architecture
        :class:`Architecture` (or its JSON dict).
    schema_version, microphones, fingers
        Identity of the schema the model was made for; refused unless they match this vibeact's
        (a checkpoint's config fills them in).
    """

    def __init__(
        self,
        variant: str = "ie_ih",
        features: FeatureConfig | dict | None = None,
        stats: FeatureStats | dict | None = None,
        architecture: Architecture | dict | None = None,
        schema_version: str = schema.SCHEMA_VERSION,
        microphones: list[str] | tuple[str, ...] = schema.MICROPHONES,
        fingers: list[str] | tuple[str, ...] = schema.FINGERS,
        **_ignored: Any,  # other config.json fields (format, vibeact_version, ...)
    ) -> None:
        super().__init__()
        if variant not in VARIANTS:
            raise ValueError(f"variant {variant!r}: expected one of {VARIANTS}")
        ckpt.validate_config({"schema_version": schema_version, "microphones": list(microphones),
                              "fingers": list(fingers)})
        self.variant = variant
        self.schema_version = str(schema_version)  # the schema the model was made for (kept on re-save)
        self.feature_config = features if isinstance(features, FeatureConfig) else FeatureConfig.from_json(
            features or {})
        if isinstance(stats, Mapping):
            stats = FeatureStats.from_json(stats)
        self.architecture = (architecture if isinstance(architecture, Architecture)
                             else Architecture.from_json(architecture))
        self.features = TactileFeatures(self.feature_config, stats)
        arch = self.architecture
        n_enc = schema.NUM_FINGERS if variant == "ie_ih" else 1
        n_heads = 1 if variant == "se_sh" else schema.NUM_FINGERS
        self.encoders = nn.ModuleList([MicrophoneEncoder(arch) for _ in range(n_enc)])
        self.heads = nn.ModuleList([FingerHeads(arch) for _ in range(n_heads)])
        #: one gate logit per microphone (schema.MICROPHONES order); sigmoid(0) = 0.5 at the start
        self.gate_logits = nn.Parameter(torch.zeros(schema.NUM_MICROPHONES))
        self.m_max = tactile.DEFAULT_PARAMS.m_max
        self.checkpoint_file: str | None = None  # config.json this model was loaded from, if any

    # ── config ──
    @property
    def stats(self) -> FeatureStats:
        return self.features.stats

    def set_feature_stats(self, stats: FeatureStats) -> None:
        """Install dataset-wide normalisation statistics (saved with the model)."""
        self.features.set_stats(stats)

    def config_dict(self) -> dict:
        """The JSON config written beside the weights."""
        return {
            **ckpt.identity_fields(),
            "schema_version": self.schema_version,
            "variant": self.variant,
            "features": self.feature_config.to_json(),
            "stats": self.stats.to_json(),
            "architecture": self.architecture.to_json(),
            "outputs": {"onset_logit": "logit", "slip_logit": "logit", "magnitude": "m/s (head: mm/s)"},
        }

    # ── forward ──
    def gates(self) -> torch.Tensor:
        """Microphone gates in (0, 1), (8,)."""
        return torch.sigmoid(self.gate_logits)

    def embeddings(self, logmel: torch.Tensor) -> torch.Tensor:
        """Normalised log-mel (B, 8, T, F) → gated (:meth:`gates`) → microphone embeddings (B, 8, 128)."""
        b = logmel.shape[0]
        x = (logmel * self.gates()[:, None, None]).unsqueeze(2)  # (B, 8, 1, T, F)
        if len(self.encoders) == 1:
            emb = self.encoders[0](x.flatten(0, 1)).view(b, schema.NUM_MICROPHONES, -1)
        else:
            per = schema.MICS_PER_FINGER
            emb = torch.stack([enc(x[:, per * i:per * (i + 1)].flatten(0, 1)).view(b, per, -1)
                               for i, enc in enumerate(self.encoders)], dim=1).flatten(1, 2)
        return emb

    def forward(self, audio: torch.Tensor, pad: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Raw audio (B, 8, samples) [and its pad mask (B, samples)] → ``onset_logit``, ``slip_logit``,
        ``magnitude`` [m/s], each (B, 4) in finger order."""
        if audio.dim() != 3 or audio.shape[1] != schema.NUM_MICROPHONES:
            raise VibeactDataError("audio of the wrong shape", field=schema.AUDIO_KEY,
                                   expected=f"(B, {schema.NUM_MICROPHONES}, {self.feature_config.window_samples})",
                                   found=str(tuple(audio.shape)))
        logmel, amp = self.features(audio, pad)
        return self.from_features(logmel, amp)

    def from_features(self, logmel: torch.Tensor, amp: torch.Tensor) -> dict[str, torch.Tensor]:
        """The network on precomputed features: normalised log-mel (B, 8, T, F) and amplitude scalars (B, 8, 4)
        (what ``self.features`` returns) → the outputs of :meth:`forward`."""
        emb = self.embeddings(logmel)
        b, per = logmel.shape[0], schema.MICS_PER_FINGER
        emb = emb.view(b, schema.NUM_FINGERS, per, -1)
        amp = amp.view(b, schema.NUM_FINGERS, per, -1)
        if len(self.heads) == 1:
            outs = self.heads[0](emb.flatten(0, 1), amp.flatten(0, 1))
            outs = [o.view(b, schema.NUM_FINGERS) for o in outs]
        else:
            per_finger = [head(emb[:, i], amp[:, i]) for i, head in enumerate(self.heads)]
            outs = [torch.stack(o, dim=1) for o in zip(*per_finger, strict=True)]
        return dict(zip(OUTPUT_KEYS, outs, strict=True))

    @torch.no_grad()
    def predict(self, audio: torch.Tensor, pad: torch.Tensor | None = None, threshold: float = 0.5) -> dict:
        """Eval-mode prediction: ``onset_prob``, ``slip_prob``, ``magnitude`` [m/s] (B, 4) and ``tactile`` (B, 12).

        ``tactile`` follows ``schema.TACTILE_NAMES`` (finger-major ``[b, m, e]``): ``b = slip_prob > threshold``,
        ``m = b · clip(magnitude, 0, m_max)`` (the magnitude head is trained on slipping frames only, so it is
        read only where slip is detected), ``e = onset_prob > threshold``. The model's train/eval mode is
        restored afterwards.
        """
        was_training = self.training
        self.eval()
        try:
            out = self(audio, pad)
        finally:
            self.train(was_training)
        onset = torch.sigmoid(out["onset_logit"])
        slip = torch.sigmoid(out["slip_logit"])
        b = (slip > threshold).to(slip.dtype)
        e = (onset > threshold).to(onset.dtype)
        m = b * out["magnitude"].clamp(0.0, self.m_max)
        tactile_vec = torch.stack([b, m, e], dim=-1).flatten(1)  # (B, 4, 3) → (B, 12)
        return {"onset_prob": onset, "slip_prob": slip, "magnitude": out["magnitude"], "tactile": tactile_vec}

    # ── size ──
    def finger_modules(self, finger: int) -> list:
        """Modules and parameters that finger ``finger``'s outputs depend on."""
        enc = self.encoders[finger if len(self.encoders) > 1 else 0]
        head = self.heads[finger if len(self.heads) > 1 else 0]
        return [enc, head]

    def parameter_counts(self) -> dict[str, Any]:
        """Trainable parameters: ``total``, ``encoders``, ``heads``, ``gates``, ``per_finger`` (each finger's
        full subnetwork, shared parts counted in every finger, its two gates included)."""
        gates_per_finger = schema.MICS_PER_FINGER
        return {
            "variant": self.variant,
            "total": _count([self]),
            "encoders": _count(self.encoders),
            "heads": _count(self.heads),
            "gates": self.gate_logits.numel(),
            "per_finger": [_count(self.finger_modules(i)) + gates_per_finger for i in range(schema.NUM_FINGERS)],
        }

    def layer_shapes(self, batch: int = 1) -> list[tuple[str, tuple[int, ...], int]]:
        """(layer, output shape, parameters) of one finger's subnetwork, traced on zeros."""
        enc, head = self.finger_modules(0)
        cfg = self.feature_config
        rows: list[tuple[str, tuple[int, ...], int]] = []
        x = torch.zeros(batch * schema.MICS_PER_FINGER, 1, cfg.frames, cfg.n_mels)
        rows.append(("input log-mel (per mic)", tuple(x.shape), 0))
        rows.append(("microphone gating", tuple(x.shape), schema.MICS_PER_FINGER))
        was_training = self.training
        self.eval()
        with torch.no_grad():
            for i, block in enumerate(enc.conv):
                x = block(x)
                rows.append((f"conv block {i + 1}", tuple(x.shape), _count([block])))
            x = enc.mel_pool(x)
            rows.append(("mel pooling", tuple(x.shape), 0))
            x = x.squeeze(-1)
            for i, block in enumerate(enc.temporal):
                x = block(x)
                rows.append((f"temporal block {i + 1}", tuple(x.shape), _count([block])))
            x = enc.attention(x)
            rows.append(("attention pooling", tuple(x.shape), _count([enc.attention])))
            x = x.view(batch, schema.MICS_PER_FINGER, -1)
            rows.append(("mic embeddings", tuple(x.shape), 0))
            h = head.fusion(x.flatten(1))
            rows.append(("fusion", tuple(h.shape), _count([head.fusion])))
            rows.append(("onset head", (batch, 1), _count([head.onset])))
            rows.append(("slip head", (batch, 1), _count([head.slip])))
            rows.append(("magnitude head", (batch, 1), _count([head.magnitude])))
        self.train(was_training)
        return rows

    def summary(self) -> str:
        """Per-layer table of one finger's subnetwork and the parameter counts (for scripts and logs)."""
        counts = self.parameter_counts()
        lines = [f"TactileEstimator variant={self.variant}  total parameters {counts['total']:,}",
                 f"{'layer':<26} {'output shape':<20} {'params':>9}", "-" * 57]
        for name, shape, n in self.layer_shapes():
            lines.append(f"{name:<26} {str(shape):<20} {n:>9,}")
        lines.append("-" * 57)
        lines.append(f"per finger {counts['per_finger'][0]:,}  encoders {counts['encoders']:,}  "
                     f"heads {counts['heads']:,}  gates {counts['gates']}")
        return "\n".join(lines)

    # ── checkpoints (huggingface_hub mixin hooks) ──
    def _save_pretrained(self, save_directory: Path) -> None:
        from safetensors.torch import save_model

        save_directory = Path(save_directory)
        save_model(self, str(save_directory / ckpt.WEIGHTS_FILE))
        ckpt.write_config(save_directory / ckpt.CONFIG_FILE, self.config_dict())

    @classmethod
    def _from_pretrained(
        cls,
        *,
        model_id: str,
        revision: str | None,
        cache_dir: str | Path | None,
        force_download: bool,
        local_files_only: bool,
        token: str | bool | None,
        map_location: str = "cpu",
        strict: bool = True,  # accepted for the mixin's signature; loading is always strict
        **_config_fields: Any,  # the mixin passes config.json's fields; they are re-read and validated here
    ) -> TactileEstimator:
        hub = {"revision": revision, "cache_dir": cache_dir, "force_download": force_download,
               "local_files_only": local_files_only, "token": token}
        config_path = ckpt.resolve_file(model_id, ckpt.CONFIG_FILE, **hub)
        config = ckpt.read_config(config_path)  # refuses another schema major / microphone layout
        kwargs = {k: config[k] for k in ("variant", "features", "stats", "architecture", "schema_version",
                                         "microphones", "fingers") if k in config}
        model = cls(**kwargs)
        ckpt.load_weights(model, ckpt.resolve_file(model_id, ckpt.WEIGHTS_FILE, **hub), map_location)
        model.checkpoint_file = str(config_path)
        model.eval()
        return model

    def check_compatible(self, dataset_meta_or_audio_layout: Any) -> None:
        """Refuse a dataset (root, :class:`~vibeact.data.dataset.VibeactDataset`, its ``VibeactMeta``, the
        ``meta/vibeact.json`` dict or a ``schema.audio_info()`` layout) whose schema major version,
        microphone layout or sample rate differs from this checkpoint's (raises ``SchemaMismatchError``)."""
        ckpt.check_compatible(self.config_dict(), dataset_meta_or_audio_layout,
                              checkpoint_file=self.checkpoint_file)


def _main() -> None:  # pragma: no cover - `python -m vibeact.estimator.model`
    print(TactileEstimator("ie_ih").summary())
    print()
    for variant in VARIANTS:
        counts = TactileEstimator(variant).parameter_counts()
        print(f"{variant}: total {counts['total']:,}  encoders {counts['encoders']:,}  heads {counts['heads']:,}  "
              f"per finger {counts['per_finger'][0]:,}")


if __name__ == "__main__":  # pragma: no cover
    _main()
