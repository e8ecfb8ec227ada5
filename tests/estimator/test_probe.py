"""The linear-probe baseline: band statistics, and fits that beat a constant on a constructed separable set."""

from __future__ import annotations

import numpy as np
import torch

from vibeact import schema
from vibeact.estimator.model import MAGNITUDE_UNIT
from vibeact.estimator.probe import LinearProbe, band_statistics

T, F = 19, 64


def test_band_statistics_are_per_band_means_and_stds_of_each_fingers_microphones():
    g = torch.Generator().manual_seed(0)
    logmel, amp = torch.randn(3, 8, T, F, generator=g), torch.randn(3, 8, 4, generator=g)
    x = band_statistics(logmel, amp)
    assert x.shape == (3, schema.NUM_FINGERS, 2 * (2 * F + 4))
    # finger 1 = microphones 2 and 3; a naive numpy computation of the same numbers
    lm, a = logmel.numpy(), amp.numpy()
    want = np.concatenate([np.concatenate([lm[:, m].mean(axis=1), lm[:, m].std(axis=1), a[:, m]], axis=1)
                           for m in (2, 3)], axis=1)
    np.testing.assert_allclose(x[:, 1].numpy(), want, rtol=1e-5, atol=1e-5)


def f1(ref: np.ndarray, pred: np.ndarray) -> float:
    tp = float((ref & pred).sum())
    return 2 * tp / max(1.0, float(ref.sum() + pred.sum()))


def test_the_probe_beats_a_constant_on_a_separable_set():
    """Slip raises bands 10-19 of the finger's first microphone by 1.5 σ over the window, an onset raises
    bands 40-49 of its second microphone for three frames (a std change, not a mean one), the slip speed is
    linear in the first amplitude scalar; noise elsewhere. 2,400 windows: the speed's ridge regression has 264
    features per finger, so it needs more slipping training frames than that (~480 here) to be determined."""
    rng = np.random.default_rng(0)
    n = 2400
    slip = rng.random((n, 4)) < 0.3
    onset = rng.random((n, 4)) < 0.1
    speed = np.where(slip, 0.01 + 0.04 * rng.random((n, 4)), 0.0)  # m/s
    logmel = rng.standard_normal((n, 8, T, F)).astype(np.float32)
    amp = rng.standard_normal((n, 8, 4)).astype(np.float32)
    for f in range(4):
        logmel[slip[:, f], 2 * f, :, 10:20] += 1.5
        rows = np.flatnonzero(onset[:, f])
        logmel[rows[:, None], 2 * f + 1, 8:11, 40:50] += 4.0
        amp[:, 2 * f, 0] = np.where(slip[:, f], speed[:, f] / MAGNITUDE_UNIT / 10.0, amp[:, 2 * f, 0])
    lm, am = torch.from_numpy(logmel), torch.from_numpy(amp)
    train, test = slice(0, 1600), slice(1600, None)
    probe = LinearProbe().fit(band_statistics(lm[train], am[train]), torch.from_numpy(onset[train]).float(),
                              torch.from_numpy(slip[train]).float(), torch.from_numpy(speed[train]).float())
    out = probe.from_features(lm[test], am[test])
    for key, ref in (("slip_logit", slip[test]), ("onset_logit", onset[test])):
        pred = out[key].numpy() > 0
        always = f1(ref, np.ones_like(ref))  # the best constant for F1: 2P / (P + N)
        assert f1(ref, pred) > always + 0.3 and f1(ref, pred) > 0.8, key
    on = slip[test]
    mae = np.abs(out["magnitude"].numpy()[on] - speed[test][on]).mean() / MAGNITUDE_UNIT
    constant = np.abs(speed[train][slip[train]].mean() - speed[test][on]).mean() / MAGNITUDE_UNIT
    assert mae < 0.2 * constant  # mm/s, against predicting the mean slip speed


def test_a_one_class_label_fits_a_constant():
    x = torch.randn(50, 4, 2 * (2 * F + 4))
    zeros = torch.zeros(50, 4)
    probe = LinearProbe().fit(x, zeros, torch.ones(50, 4), zeros)
    out = probe.from_features(torch.randn(5, 8, T, F), torch.randn(5, 8, 4))
    assert (out["onset_logit"] < 0).all() and (out["slip_logit"] > 0).all()
