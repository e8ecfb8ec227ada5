import numpy as np
import pytest

from vibeact import metrics


def test_event_matching_with_tolerance():
    true = np.array([10, 20, 30])
    assert metrics.event_counts(true, np.array([11, 19, 45])) == (2, 1, 1)
    assert metrics.event_counts(true, np.array([12, 20, 30]), tolerance=1) == (2, 1, 1)
    assert metrics.event_counts(true, np.array([12, 20, 30]), tolerance=2) == (3, 0, 0)
    # one prediction cannot match two true events
    assert metrics.event_counts(np.array([10, 11]), np.array([10])) == (1, 0, 1)
    assert metrics.f1(2, 1, 1) == pytest.approx(2 / 3)
    assert metrics.f1(0, 0, 0) == 1.0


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
