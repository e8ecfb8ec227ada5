"""Training loss of the tactile estimator (the paper's weighting).

``L = λ_e · BCE_w(onset) + λ_b · BCE_w(slip) + λ_m · Huber_δ(magnitude | slipping)``, each term the mean over
the four fingers:

* class-weighted BCE on logits, positive-class weight ``w+`` 30 for onset (rare 3-step pulses) and 0.5 for
  slip; ``w+`` scales the loss of positive frames only;
* Huber with ``δ = 5 mm/s`` on the slip speed, over the frames that slip in the label (``label.slip = 1``)
  only; the target is the label speed clipped to ``[0, m_max]`` as in the tactile vector's ``m``. A finger
  with no slipping frame in the batch adds nothing (the term is averaged over the fingers that have some);
* ``λ`` = 1 / 1 / 0.1.

Scale of the magnitude term (an interpretation: the paper gives δ and λ, not the unit the loss is computed
in). Speeds are m/s everywhere in vibeact; the term is computed on speeds in mm/s (``magnitude_unit =
0.001``) and divided by δ (``huber_normalized``), i.e. PyTorch's ``SmoothL1Loss(beta=5)`` on mm/s:
``0.5 e²/δ`` for ``|e| < δ``, ``|e| − δ/2`` above. Huber is homogeneous of degree 2 (``H_{kδ}(k e) = k² H_δ(e)``),
so these choices only rescale the term against the two BCE terms (≈ 0.5 each). For a 10 mm/s error
(and, on the right, 100 steps of a quarter-width model at lr 3e-3, one seed):

==========================  =========  ====================================================================
reading                      term      slip F1 / speed MAE after the synthetic check (baseline MAE 10.7 mm/s)
==========================  =========  ====================================================================
Huber δ 0.005 on m/s         3.75e-5   F1 1.00, MAE 6.1 mm/s: λ 0.1 leaves the shared trunk to the BCE
                                       terms; only the magnitude MLP learns (Adam rescales its gradients)
Huber δ 5 on mm/s            37.5      F1 0.00, MAE 0.9 mm/s: the term swamps the trunk, slip never learns
SmoothL1 β 5 on mm/s         7.5       F1 0.92, MAE 0.9 mm/s: all heads learn (the default)
==========================  =========  ====================================================================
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
    magnitude_unit: float = 0.001  # m/s: the Huber term is computed on speeds in mm/s (see module docstring)
    huber_normalized: bool = True  # divide the Huber term by δ (SmoothL1Loss(beta=δ)); see module docstring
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
    """Huber of speeds [m/s] over slipping frames only, per finger: (B, 4) → (loss (4,), count (4,)).

    The Huber is computed on speeds in ``unit`` [m/s] (``delta`` is in m/s too) and, if ``normalized``, divided
    by ``delta / unit`` (PyTorch's ``SmoothL1Loss(beta=delta)``). Fingers with no slipping frame get 0 and
    count 0. Non-slipping frames contribute neither value nor gradient.
    """
    mask = slipping > 0.5
    d = delta / unit
    err = F.huber_loss(pred / unit, target.to(pred.dtype) / unit, delta=d, reduction="none")
    if normalized:
        err = err / d
    err = torch.where(mask, err, torch.zeros_like(err))
    count = mask.sum(0)
    return err.sum(0) / count.clamp(min=1), count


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
        """Per-finger terms (4,) and the per-finger slipping-frame counts."""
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
        onset, slip = t["onset"].mean(), t["slip"].mean()
        has = t["slipping_frames"] > 0
        mag = t["magnitude"][has].mean() if bool(has.any()) else t["magnitude"].sum() * 0.0
        loss = w.lambda_onset * onset + w.lambda_slip * slip + w.lambda_magnitude * mag
        return {"loss": loss, "onset": onset.detach(), "slip": slip.detach(), "magnitude": mag.detach()}
