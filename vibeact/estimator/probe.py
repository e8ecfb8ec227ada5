"""Linear-probe baseline of the tactile estimator: log-mel band statistics → per-finger linear models.

Per finger, the features of its two microphones are, for every mel band, the mean and the standard deviation
of the normalised log-mel over the window's frames, plus the amplitude scalars: ``2 × (2 · 64 + 4) = 264``
numbers. On them, per finger, a logistic regression for onset and one for slip (L2-regularised, classes
weighted to balance, fitted by L-BFGS) and a ridge regression of the slip speed in mm/s on the slipping
frames. The probe has the estimator's interface (``features``, ``from_features``, ``m_max``), so
:func:`vibeact.estimator.train.evaluate_all` scores it like the network. Choices: ``docs/estimator.md``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from vibeact import schema, tactile
from vibeact.audio.features import NUM_AMPLITUDE_SCALARS, FeatureConfig, FeatureStats, TactileFeatures
from vibeact.data.training import AudioWindowDataset
from vibeact.estimator.model import MAGNITUDE_UNIT, OUTPUT_KEYS


def band_statistics(logmel: torch.Tensor, amp: torch.Tensor) -> torch.Tensor:
    """Normalised log-mel (B, 8, T, F) and amplitude scalars (B, 8, 4) → per-finger features (B, 4, D)."""
    b = logmel.shape[0]
    mean, std = logmel.mean(dim=2), logmel.std(dim=2, unbiased=False)  # (B, 8, F) each
    per_mic = torch.cat([mean, std, amp], dim=-1)  # (B, 8, 2F + 4)
    return per_mic.view(b, schema.NUM_FINGERS, -1)


class LinearProbe(nn.Module):
    """Band statistics → onset / slip logits and slip speed per finger (see the module docstring)."""

    def __init__(self, features: FeatureConfig | None = None, stats: FeatureStats | None = None) -> None:
        super().__init__()
        self.features = TactileFeatures(features, stats)
        cfg = self.features.config
        dim = schema.MICS_PER_FINGER * (2 * cfg.n_mels + NUM_AMPLITUDE_SCALARS)
        f = schema.NUM_FINGERS
        self.register_buffer("center", torch.zeros(f, dim))
        self.register_buffer("scale", torch.ones(f, dim))
        #: per finger, columns onset logit, slip logit, speed [mm/s]
        self.register_buffer("weight", torch.zeros(f, dim, 3))
        self.register_buffer("bias", torch.zeros(f, 3))
        self.m_max = tactile.DEFAULT_PARAMS.m_max

    def from_features(self, logmel: torch.Tensor, amp: torch.Tensor) -> dict[str, torch.Tensor]:
        x = (band_statistics(logmel, amp) - self.center) / self.scale
        out = torch.einsum("bfd,fdk->bfk", x, self.weight) + self.bias
        return dict(zip(OUTPUT_KEYS, (out[..., 0], out[..., 1], out[..., 2] * MAGNITUDE_UNIT), strict=True))

    def forward(self, audio: torch.Tensor, pad: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return self.from_features(*self.features(audio, pad))

    @torch.no_grad()
    def fit(self, x: torch.Tensor, onset: torch.Tensor, slip: torch.Tensor, speed: torch.Tensor, *,
            l2: float = 1e-2, iterations: int = 200) -> LinearProbe:
        """Fit on per-finger features ``x`` (N, 4, D) and labels (N, 4): onset, slip (0/1), slip speed [m/s]."""
        self.center.copy_(x.mean(dim=0))
        self.scale.copy_(x.std(dim=0, unbiased=False).clamp_min(1e-6))
        z = (x - self.center) / self.scale
        for f in range(schema.NUM_FINGERS):
            for k, y in ((0, onset[:, f]), (1, slip[:, f])):
                self.weight[f, :, k], self.bias[f, k] = logistic_regression(z[:, f], y > 0.5, l2, iterations)
            on = slip[:, f] > 0.5
            self.weight[f, :, 2], self.bias[f, 2] = ridge_regression(z[on, f], speed[on, f] / MAGNITUDE_UNIT, l2)
        return self


def logistic_regression(x: torch.Tensor, y: torch.Tensor, l2: float, iterations: int
                        ) -> tuple[torch.Tensor, torch.Tensor]:
    """Class-balanced L2 logistic regression of boolean ``y`` (N,) on ``x`` (N, D): weights (D,), bias ()."""
    n, d = x.shape
    pos = int(y.sum())
    if pos in (0, n):  # one class only: a constant logit that predicts it
        return torch.zeros(d), torch.tensor(10.0 if pos else -10.0)
    yf = y.float()
    sample_w = torch.where(y, 0.5 * n / pos, 0.5 * n / (n - pos))
    w = torch.zeros(d + 1, requires_grad=True)
    opt = torch.optim.LBFGS([w], max_iter=iterations, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        logit = x @ w[:-1] + w[-1]
        loss = (sample_w * nn.functional.binary_cross_entropy_with_logits(logit, yf, reduction="none")).mean()
        loss = loss + 0.5 * l2 * (w[:-1] ** 2).sum()
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    w = w.detach()
    return w[:-1], w[-1]


def ridge_regression(x: torch.Tensor, y: torch.Tensor, l2: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Ridge regression of ``y`` (N,) on ``x`` (N, D) (the bias not penalised): weights (D,), bias ()."""
    d = x.shape[1]
    if len(y) == 0:
        return torch.zeros(d), torch.tensor(0.0)
    xm, ym = x.mean(dim=0), y.mean()
    xc = (x - xm).double()
    w = torch.linalg.solve(xc.T @ xc + l2 * len(y) * torch.eye(d, dtype=xc.dtype), xc.T @ (y - ym).double())
    w = w.float()
    return w, ym - xm @ w


def fit_probe_on_episodes(ds, episodes: Sequence[int], stats: FeatureStats, frame_stride: int, seed: int,
                          **kw) -> LinearProbe:
    """A probe fitted on every ``frame_stride``-th frame of each of ``ds``'s ``episodes`` (a random offset per
    episode, drawn with ``seed``), labels as the training windows carry them."""
    windows = AudioWindowDataset(ds, list(episodes), keys=schema.ESTIMATOR_LABEL_KEYS)
    rng = np.random.default_rng(seed)
    picks = np.concatenate([np.arange(a, b)[int(rng.integers(frame_stride))::frame_stride]
                            for a, b in zip(windows.episode_from, windows.episode_to, strict=True)])
    return fit_probe(windows, stats, picks, **kw)


def fit_probe(windows, stats: FeatureStats, indices: Sequence[int], *, features: FeatureConfig | None = None,
              batch_size: int = 256, l2: float = 1e-2) -> LinearProbe:
    """A probe fitted on the windows ``indices`` of an :class:`~vibeact.data.training.AudioWindowDataset`
    (whose keys hold the labels) with the feature statistics ``stats`` (the network's, for a like-for-like
    row)."""
    probe = LinearProbe(features, stats)
    xs, ys = [], {k: [] for k in schema.ESTIMATOR_LABEL_KEYS}
    idx = np.asarray(indices, dtype=np.int64)
    with torch.no_grad():
        for start in range(0, len(idx), batch_size):
            batch = torch.utils.data.default_collate(windows.__getitems__(idx[start:start + batch_size]))
            xs.append(band_statistics(*probe.features(batch[schema.AUDIO_KEY], batch[schema.AUDIO_PAD_KEY])))
            for k in ys:
                ys[k].append(batch[k])
    y = {k: torch.cat(v) for k, v in ys.items()}
    return probe.fit(torch.cat(xs), y[schema.LABEL_ONSET_KEY], y[schema.LABEL_SLIP_KEY],
                     y[schema.LABEL_SLIP_SPEED_KEY], l2=l2)
