import math

import numpy as np
import pytest

from vibeact import metrics
from vibeact.estimator import train


def test_event_matching_with_tolerance():
    true = np.array([10, 20, 30])
    assert metrics.event_counts(true, np.array([11, 19, 45])) == (2, 1, 1)
    assert metrics.event_counts(true, np.array([12, 20, 30]), tolerance=1) == (2, 1, 1)
    assert metrics.event_counts(true, np.array([12, 20, 30]), tolerance=2) == (3, 0, 0)
    # one prediction cannot match two true events
    assert metrics.event_counts(np.array([10, 11]), np.array([10])) == (1, 0, 1)
    assert metrics.f1(2, 1, 1) == pytest.approx(2 / 3)
    assert np.isnan(metrics.f1(0, 0, 0))  # nothing to find, nothing found: undefined, not perfect


def test_finger_scores_hand_computed():
    e_ref = np.zeros(50)
    e_ref[[5, 6, 7, 30, 31, 32]] = 1  # two onsets
    e_pred = np.zeros(50)
    e_pred[[6, 7, 8, 40, 41, 42]] = 1  # one within 1 frame, one spurious
    b_ref = np.zeros(50)
    b_ref[10:20] = 1
    b_pred = np.zeros(50)
    b_pred[12:22] = 1  # 8 tp, 2 fp, 2 fn
    v_ref = np.where(b_ref > 0, 0.02, 0.0)
    v_pred = np.where(b_ref > 0, 0.017, 0.5)  # the 0.5 off the reference-slipping frames is ignored
    s = metrics.FingerScores()
    s.add(e_ref, e_pred, b_ref, b_pred, v_ref, v_pred)
    assert s.onset == (1, 1, 1) and s.onset_f1 == pytest.approx(0.5)
    assert s.slip == (8, 2, 2) and s.slip_f1 == pytest.approx(0.8)
    assert s.slip_mae_mm_s == pytest.approx(3.0)
    s.add(e_ref, e_ref, b_ref, b_ref, v_ref, v_ref)  # a perfect second episode accumulates
    assert s.onset == (3, 1, 1) and s.slip_mae_mm_s == pytest.approx(1.5)
    table = metrics.score_table([s] * 4)
    assert "mean" in table and "onset F1" in table


def _pulses(n: int, starts: list[int], width: int = 3) -> np.ndarray:
    x = np.zeros(n)
    for t in starts:
        x[t:t + width] = 1
    return x


def _split_with_events(n: int = 200) -> dict[str, np.ndarray]:
    """Reference series of one episode (fingers index, middle, ring, thumb): the index has 4 onsets and 40
    slipping frames, the middle 1 onset and no slip, ring and thumb nothing at all."""
    onset, slip = np.zeros((n, 4)), np.zeros((n, 4))
    onset[:, 0] = _pulses(n, [10, 50, 90, 130])
    onset[:, 1] = _pulses(n, [70])
    slip[20:60, 0] = 1
    return {"onset": onset, "slip": slip, "speed": slip * 0.01}


def _score(ref: dict[str, np.ndarray], onset_pred: np.ndarray, slip_pred: np.ndarray) -> list[metrics.FingerScores]:
    scores = [metrics.FingerScores() for _ in range(4)]
    for f, s in enumerate(scores):
        s.add(ref["onset"][:, f], onset_pred[:, f], ref["slip"][:, f], slip_pred[:, f], ref["speed"][:, f],
              np.zeros(len(slip_pred)))
    return scores


def _old_score(scores: list[metrics.FingerScores]) -> float:
    """The score checkpoints were chosen by before: per-finger means with F1 = 1 for an empty finger."""
    def old_f1(tp, fp, fn):
        return 1.0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn)
    return float(np.mean([old_f1(*s.onset) for s in scores]) + np.mean([old_f1(*s.slip) for s in scores]))


def test_all_zeros_predictor_scores_zero_or_undefined_never_one():
    ref = _split_with_events()
    zeros = np.zeros_like(ref["onset"])
    scores = _score(ref, zeros, zeros)
    assert [s.onset_f1 for s in scores[:2]] == [0.0, 0.0]  # fingers with onsets: every one missed
    assert scores[0].slip_f1 == 0.0
    assert all(math.isnan(s.onset_f1) for s in scores[2:]) and all(math.isnan(s.slip_f1) for s in scores[1:])
    m = metrics.summarize(scores)
    # means over the defined fingers only (2 for onset, 1 for slip), pooled over all counts: 0, never 1
    assert (m.onset_f1, m.onset_fingers, m.slip_f1, m.slip_fingers) == (0.0, 2, 0.0, 1)
    assert m.onset_f1_pooled == 0.0 and m.slip_f1_pooled == 0.0
    assert (m.onset_events, m.slipping_frames) == (5, 40)
    assert metrics.selection_score(scores) == 0.0
    assert _old_score(scores) == pytest.approx(0.5 + 0.75)  # what the old rule made of predicting nothing


def test_pooled_f1_sums_the_counts_of_all_fingers():
    a, b = metrics.FingerScores(onset=(2, 1, 1)), metrics.FingerScores(onset=(0, 0, 3))
    empty = metrics.FingerScores()
    m = metrics.summarize([a, b, empty, empty])
    assert m.onset_f1_pooled == pytest.approx(2 * 2 / (2 * 2 + 1 + 4))  # (tp, fp, fn) = (2, 1, 4)
    assert m.onset_f1 == pytest.approx((2 / 3 + 0.0) / 2) and m.onset_fingers == 2
    assert m.onset_events == 2 + 1 + 3


def test_a_constant_predictor_never_becomes_the_best_checkpoint():
    ref = _split_with_events()
    n = len(ref["onset"])
    zeros, ones = np.zeros((n, 4)), np.ones((n, 4))
    # a real, imperfect predictor: 3 of the index's 4 onsets one frame late, a spurious onset on the ring
    # and the thumb; slip on 30 of the index's 40 slipping frames and on 5 still ones, a few spurious
    # slipping frames on the middle and ring fingers
    onset = np.zeros((n, 4))
    onset[:, 0] = _pulses(n, [11, 51, 91])
    onset[:, 2] = _pulses(n, [150])
    onset[:, 3] = _pulses(n, [170])
    slip = np.zeros((n, 4))
    slip[30:65, 0] = 1
    slip[100:103, 1] = slip[120:122, 2] = 1
    epochs = [("all zeros", _score(ref, zeros, zeros)), ("all ones", _score(ref, ones, ones)),
              ("model", _score(ref, onset, slip)), ("all zeros again", _score(ref, zeros, zeros))]
    # hand counts of the model: onsets (tp, fp, fn) = (3, 2, 2) → 6/10, slip (30, 10, 10) → 60/80
    assert metrics.selection_score(epochs[2][1]) == pytest.approx(6 / 10 + 60 / 80)
    # always-on: one onset per finger at frame 0 (4 fp, 5 fn), slip everywhere: (40, 760, 0) → 80/840
    assert metrics.selection_score(epochs[1][1]) == pytest.approx(0 + 80 / 840)
    assert metrics.always_slipping_f1(epochs[2][1]) == pytest.approx(80 / 840)
    best, best_score, best_loss = None, -math.inf, math.inf
    for name, scores in epochs:
        if train.better(metrics.selection_score(scores), 1.0, best_score, best_loss) or best is None:
            best, best_score, best_loss = name, metrics.selection_score(scores), 1.0
    assert best == "model"
    # the old rule would have kept the model that predicts nothing
    assert max(epochs, key=lambda e: _old_score(e[1]))[0] == "all zeros"


def test_selection_ties_go_to_the_lower_validation_loss():
    assert train.better(1.0, 0.5, 1.0, 0.7) and not train.better(1.0, 0.7, 1.0, 0.7)
    assert not train.better(0.9, 0.1, 1.0, 0.7) and not train.better(float("nan"), 0.1, -math.inf, math.inf)


def test_undefined_scores_are_shown_as_undefined():
    ref = _split_with_events()
    zeros = np.zeros_like(ref["onset"])
    table = metrics.score_table(_score(ref, zeros, zeros))
    lines: dict[str, str] = {}
    for line in table.splitlines():
        if line.split():
            lines.setdefault(line.split()[0], line)  # the first row of each name (the footer starts "mean (n):")
    assert "nan" not in table and "1.000" not in table
    ring = lines["ring"].split()
    assert ring[:4] == ["ring", metrics.UNDEFINED, metrics.UNDEFINED, metrics.UNDEFINED]
    assert ring[4:] == ["0/0", "0/0"]  # support: no onset, no slipping frame, nothing predicted
    assert lines["index"].split()[1:3] == ["0.000", "0.000"] and lines["index"].split()[4:6] == ["4/0", "40/0"]
    assert lines["middle"].split()[1:3] == ["0.000", metrics.UNDEFINED]
    # the mean row says over how many fingers each mean is taken
    assert lines["mean"].split()[1:5] == ["0.000", "(2)", "0.000", "(1)"]
    assert lines["pooled"].split()[1:3] == ["0.000", "0.000"] and lines["pooled"].split()[4:6] == ["5/0", "40/0"]
    assert metrics.fmt(float("nan"), 5) == "    " + metrics.UNDEFINED
