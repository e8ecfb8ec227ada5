"""The estimator loss: class-weighted BCE, Huber on slipping frames only, λ weighting (the paper's formula)."""

from __future__ import annotations

import pytest
import torch

from vibeact import schema
from vibeact.estimator.losses import LossWeights, TactileLoss, slipping_huber, weighted_bce

DELTA = 0.005  # 5 mm/s in m/s


def _batch(b: int = 6, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    onset = (torch.rand(b, 4, generator=g) < 0.3).float()
    slip = (torch.rand(b, 4, generator=g) < 0.5).float()
    slip[0] = 1.0
    speed = torch.where(slip > 0, 0.006 + 0.03 * torch.rand(b, 4, generator=g), 0.003 * torch.rand(b, 4, generator=g))
    labels = {schema.LABEL_ONSET_KEY: onset, schema.LABEL_SLIP_KEY: slip, schema.LABEL_SLIP_SPEED_KEY: speed}
    outputs = {"onset_logit": torch.randn(b, 4, generator=g), "slip_logit": torch.randn(b, 4, generator=g),
               "magnitude": 0.02 * torch.rand(b, 4, generator=g)}
    return outputs, labels


def test_defaults_are_the_papers():
    w = LossWeights()
    assert (w.onset_pos_weight, w.slip_pos_weight, w.huber_delta) == (30.0, 0.5, DELTA)
    assert (w.lambda_onset, w.lambda_slip, w.lambda_magnitude) == (1.0, 1.0, 0.1)


def test_magnitude_loss_ignores_non_slipping_frames():
    outputs, labels = _batch()
    loss = TactileLoss()
    base = loss(outputs, labels)
    changed = dict(outputs)
    not_slipping = labels[schema.LABEL_SLIP_KEY] < 0.5
    assert not_slipping.any()
    changed["magnitude"] = torch.where(not_slipping, outputs["magnitude"] + 0.04, outputs["magnitude"])
    assert loss(changed, labels)["magnitude"] == base["magnitude"]
    # ... and gives them no gradient
    mag = outputs["magnitude"].clone().requires_grad_(True)
    TactileLoss()({**outputs, "magnitude": mag}, labels)["loss"].backward()
    assert torch.all(mag.grad[not_slipping] == 0) and torch.any(mag.grad[~not_slipping] != 0)
    # changing a slipping frame does change it
    changed["magnitude"] = outputs["magnitude"] + 0.01 * (~not_slipping)
    assert loss(changed, labels)["magnitude"] != base["magnitude"]


@pytest.mark.parametrize("unit,normalized", [(1.0, False), (0.001, False), (0.001, True)])
def test_huber_is_quadratic_below_5_mm_s_and_linear_above(unit, normalized):
    target = torch.zeros(1, 4)
    slipping = torch.ones(1, 4)

    def h(err_m_s: float) -> float:
        loss, _ = slipping_huber(torch.full((1, 4), err_m_s), target, slipping, DELTA, unit, normalized)
        return float(loss[0])

    # quadratic: doubling a small error quadruples the loss
    for e in (0.0005, 0.001, 0.002):
        assert h(2 * e) == pytest.approx(4 * h(e), rel=1e-4)
    # linear: equal steps above δ add equal amounts, with slope δ (in the loss's unit, ÷δ when normalized)
    steps = [h(e) for e in (0.006, 0.010, 0.014, 0.030)]
    assert steps[1] - steps[0] == pytest.approx(steps[2] - steps[1], rel=1e-4)
    slope = (steps[3] - steps[0]) / ((0.030 - 0.006) / unit)
    assert slope == pytest.approx(1.0 if normalized else DELTA / unit, rel=1e-4)
    # continuous at δ
    assert h(DELTA * 0.9999) == pytest.approx(h(DELTA * 1.0001), rel=1e-3)


def test_magnitude_target_is_clipped_to_m_max():
    outputs, labels = _batch()
    labels[schema.LABEL_SLIP_SPEED_KEY] = torch.where(labels[schema.LABEL_SLIP_KEY] > 0, 0.05, 0.0)
    faster = dict(labels)
    faster[schema.LABEL_SLIP_SPEED_KEY] = labels[schema.LABEL_SLIP_SPEED_KEY] * 3
    assert TactileLoss()(outputs, labels)["magnitude"] == TactileLoss()(outputs, faster)["magnitude"]


def test_positive_weight_changes_the_loss_of_positives_only():
    logits = torch.randn(8, 4)
    negatives, positives = torch.zeros(8, 4), torch.ones(8, 4)
    assert torch.equal(weighted_bce(logits, negatives, 30.0), weighted_bce(logits, negatives, 1.0))
    torch.testing.assert_close(weighted_bce(logits, positives, 30.0), 30 * weighted_bce(logits, positives, 1.0))
    torch.testing.assert_close(weighted_bce(logits, positives, 0.5), 0.5 * weighted_bce(logits, positives, 1.0))
    # the estimator loss uses 30 for onset and 0.5 for slip
    outputs, labels = _batch()
    terms = TactileLoss().terms(outputs, labels)
    torch.testing.assert_close(terms["onset"], weighted_bce(outputs["onset_logit"], labels[schema.LABEL_ONSET_KEY],
                                                            30.0))
    torch.testing.assert_close(terms["slip"], weighted_bce(outputs["slip_logit"], labels[schema.LABEL_SLIP_KEY], 0.5))


def test_lambda_weighting_and_mean_over_fingers():
    outputs, labels = _batch()
    labels[schema.LABEL_SLIP_KEY][:, 3] = 0.0  # the thumb never slips in this batch
    loss = TactileLoss()
    out = loss(outputs, labels)
    terms = loss.terms(outputs, labels)
    assert terms["slipping_frames"][3] == 0
    torch.testing.assert_close(out["onset"], terms["onset"].mean())
    torch.testing.assert_close(out["slip"], terms["slip"].mean())
    torch.testing.assert_close(out["magnitude"], terms["magnitude"].mean())  # 1/4 Σ over fingers, thumb's 0
    torch.testing.assert_close(out["loss"], out["onset"] + out["slip"] + 0.1 * out["magnitude"])
    # no slipping frame at all: the magnitude term is zero and still differentiable
    labels[schema.LABEL_SLIP_KEY].zero_()
    mag = outputs["magnitude"].clone().requires_grad_(True)
    out = loss({**outputs, "magnitude": mag}, labels)
    assert out["magnitude"] == 0
    out["loss"].backward()
    assert torch.all(mag.grad == 0)


def test_magnitude_term_as_the_paper_writes_it():
    """Worked by hand: the masked Huber (δ = 5 mm/s, on mm/s) averaged over all frames, then over fingers."""
    n = 4
    slip = torch.zeros(n, 4)
    slip[[0, 1], 2] = 1.0  # the ring finger slips on two of the four frames
    speed = torch.zeros(n, 4)
    speed[[0, 1], 2] = torch.tensor([0.010, 0.030])
    pred = torch.zeros(n, 4)
    pred[[0, 1], 2] = torch.tensor([0.012, 0.020])  # errors 2 mm/s (quadratic part) and 10 mm/s (linear part)
    pred[2:, :] = 0.5  # huge errors on frames that do not slip: masked out
    labels = {schema.LABEL_ONSET_KEY: torch.zeros(n, 4), schema.LABEL_SLIP_KEY: slip,
              schema.LABEL_SLIP_SPEED_KEY: speed}
    outputs = {"onset_logit": torch.zeros(n, 4), "slip_logit": torch.zeros(n, 4), "magnitude": pred}
    huber = [0.5 * 2.0 ** 2, 5.0 * (10.0 - 5.0 / 2)]  # Huber_5 of 2 and 10 mm/s: 2 and 37.5
    ring = sum(huber) / n  # the two masked frames count with 0 in the batch mean
    out = TactileLoss()(outputs, labels)
    assert float(out["magnitude"]) == pytest.approx(ring / 4, rel=1e-5)
    bce0 = float(torch.log(torch.tensor(2.0)))  # BCE of logit 0 on a negative label
    onset_slip = bce0 + (2 * 0.5 * bce0 + 14 * bce0) / 16  # slip: two positives at weight 0.5, 14 negatives
    assert float(out["loss"]) == pytest.approx(onset_slip + 0.1 * ring / 4, rel=1e-5)
