"""Training loss of the tactile estimator, as the paper writes it ("Training objectives", "Training Parameters").

``L = 1/4 Σ_i (λ_on · BCE_w(onset_i) + λ_sl · BCE_w(slip_i) + λ_mag · 1[slipping_i] · Huber_δ(v̂_i, v*_i))``,
every per-frame term averaged over the frames of the batch:

* class-weighted BCE on logits, positive-class weight ``w+`` 30 for onset (rare 3-step pulses) and 0.5 for
  slip; ``w+`` scales the loss of positive frames only;
* Huber with ``δ = 5 mm/s`` on speeds in mm/s (the unit the magnitude head predicts in), masked by the label's
  slip presence (``label.slip = 1``: the label speed above the labelling run's slip threshold while in
  contact, the paper's ``1[‖v*‖ > ‖v_slip‖]``). Masked frames count in the batch mean with 0, as the formula
  reads, and get no gradient. The target is the label speed clipped to ``[0, m_max]`` as in the tactile
  vector's ``m``;
* ``λ`` = 1 / 1 / 0.1.

``LossWeights.huber_normalized=True`` divides the Huber term by δ (PyTorch's ``SmoothL1Loss(beta=δ)``), a
rescaling the paper does not have; it is off by default. ``docs/estimator.md`` keeps what earlier readings
measured.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from vibeact import schema, tactile


@dataclass(frozen=True)
class LossWeights:
    """Constants of the estimator loss (SI units)."""

    onset_pos_weight: float = 30.0
    slip_pos_weight: float = 0.5
    huber_delta: float = 0.005  # m/s (5 mm/s)
    lambda_onset: float = 1.0
    lambda_slip: float = 1.0
    lambda_magnitude: float = 0.1
    magnitude_unit: float = 0.001  # m/s: the Huber term is computed on speeds in mm/s, δ = 5 of them
    huber_normalized: bool = False  # True: divide the Huber term by δ (SmoothL1Loss(beta=δ)); not the paper's
    m_max: float = tactile.DEFAULT_PARAMS.m_max  # m/s: magnitude target clip

    def to_json(self) -> dict:
        return asdict(self)


def weighted_bce(logits: torch.Tensor, targets: torch.Tensor, pos_weight: float) -> torch.Tensor:
    """Class-weighted BCE on logits, mean over frames per finger: (B, 4) → (4,)."""
    w = torch.as_tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    return F.binary_cross_entropy_with_logits(logits, targets.to(logits.dtype), pos_weight=w,
                                              reduction="none").mean(0)


def slipping_huber(pred: torch.Tensor, target: torch.Tensor, slipping: torch.Tensor, delta: float,
                   unit: float = 1.0, normalized: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """``1[slipping] · Huber_δ`` of speeds [m/s], mean over all frames, per finger: (B, 4) → (loss (4,),
    slipping-frame count (4,)).

    The Huber is computed on speeds in ``unit`` [m/s] (``delta`` is in m/s too) and, if ``normalized``, divided
    by ``delta / unit``. Non-slipping frames add 0 to the mean and get no gradient.
    """
    mask = slipping > 0.5
    d = delta / unit
    err = F.huber_loss(pred / unit, target.to(pred.dtype) / unit, delta=d, reduction="none")
    if normalized:
        err = err / d
    err = torch.where(mask, err, torch.zeros_like(err))
    return err.mean(0), mask.sum(0)


class TactileLoss(nn.Module):
    """The estimator loss: ``loss(outputs, batch)`` → dict of ``loss`` and its terms (scalars, detached
    terms for logging under ``onset``, ``slip``, ``magnitude``).

    ``outputs``: the estimator's dict (``onset_logit``, ``slip_logit``, ``magnitude`` (B, 4)); ``batch``: a
    mapping with ``schema.LABEL_ONSET_KEY``, ``schema.LABEL_SLIP_KEY`` and ``schema.LABEL_SLIP_SPEED_KEY``
    (B, 4), as an :class:`~vibeact.data.training.AudioWindowDataset` DataLoader yields.
    """

    def __init__(self, weights: LossWeights | None = None) -> None:
        super().__init__()
        self.weights = weights or LossWeights()

    def terms(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> dict:
        """Per-finger terms (4,), each the mean over the batch's frames, and the per-finger slipping-frame
        counts."""
        w = self.weights
        onset = weighted_bce(outputs["onset_logit"], batch[schema.LABEL_ONSET_KEY], w.onset_pos_weight)
        slip = weighted_bce(outputs["slip_logit"], batch[schema.LABEL_SLIP_KEY], w.slip_pos_weight)
        target = batch[schema.LABEL_SLIP_SPEED_KEY].to(outputs["magnitude"].dtype).clamp(0.0, w.m_max)
        mag, count = slipping_huber(outputs["magnitude"], target, batch[schema.LABEL_SLIP_KEY], w.huber_delta,
                                    w.magnitude_unit, w.huber_normalized)
        return {"onset": onset, "slip": slip, "magnitude": mag, "slipping_frames": count}

    def forward(self, outputs: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor]) -> dict:
        w = self.weights
        t = self.terms(outputs, batch)
        onset, slip, mag = t["onset"].mean(), t["slip"].mean(), t["magnitude"].mean()  # 1/4 Σ over fingers
        loss = w.lambda_onset * onset + w.lambda_slip * slip + w.lambda_magnitude * mag
        return {"loss": loss, "onset": onset.detach(), "slip": slip.detach(), "magnitude": mag.detach()}
