"""Tactile metrics shared by label quality (clone vs world truth) and the estimator (prediction vs label).

Pure numpy, imports nothing of vibeact's but the schema. Arrays are (frames, 4) in finger order.

* **Onset F1** is event-based: an onset event is the first frame of a pulse (a rising edge of ``e``). A
  predicted event matches a true one at most ``tolerance`` frames away (±1 by default); each true event
  matches at most one prediction (greedy, in time order).
* **Slip-presence F1** is frame-based over ``b``.
* **Slip-speed MAE** is in mm/s over the frames that slip in the reference (``b_ref = 1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibeact import schema


def rising_edges(x: np.ndarray) -> np.ndarray:
    """Frame indices where a boolean series turns on."""
    x = np.asarray(x, dtype=bool).reshape(-1)
    return np.flatnonzero(x & ~np.r_[False, x[:-1]])


def f1(tp: int, fp: int, fn: int) -> float:
    """F1 of counts; 1.0 when there is nothing to find and nothing was found."""
    if tp + fp + fn == 0:
        return 1.0
    return 2 * tp / (2 * tp + fp + fn)


def event_counts(true_events: np.ndarray, pred_events: np.ndarray, tolerance: int = 1) -> tuple[int, int, int]:
    """(tp, fp, fn) of two sorted event-index lists matched one-to-one within ``tolerance`` frames."""
    used = np.zeros(len(pred_events), dtype=bool)
    tp = 0
    j0 = 0
    for t in true_events:
        while j0 < len(pred_events) and pred_events[j0] < t - tolerance:
            j0 += 1
        j = j0
        while j < len(pred_events) and pred_events[j] <= t + tolerance:
            if not used[j]:
                used[j] = True
                tp += 1
                break
            j += 1
    return tp, len(pred_events) - tp, len(true_events) - tp


def frame_counts(true: np.ndarray, pred: np.ndarray) -> tuple[int, int, int]:
    """(tp, fp, fn) of two boolean frame series."""
    true, pred = np.asarray(true, dtype=bool), np.asarray(pred, dtype=bool)
    return int((true & pred).sum()), int((~true & pred).sum()), int((true & ~pred).sum())


@dataclass
class FingerScores:
    """Accumulated counts for one finger (sum over episodes, then read the scores)."""

    onset: tuple[int, int, int] = (0, 0, 0)
    slip: tuple[int, int, int] = (0, 0, 0)
    abs_err_sum: float = 0.0  # mm/s over reference-slipping frames
    slipping_frames: int = 0

    def add(self, onset_ref, onset_pred, slip_ref, slip_pred, speed_ref, speed_pred, tolerance: int = 1) -> None:
        """One episode of one finger: onset pulses e, slip presence b, slip speed [m/s]."""
        o = event_counts(rising_edges(np.asarray(onset_ref) > 0.5), rising_edges(np.asarray(onset_pred) > 0.5),
                         tolerance)
        s = frame_counts(np.asarray(slip_ref) > 0.5, np.asarray(slip_pred) > 0.5)
        self.onset = tuple(a + b for a, b in zip(self.onset, o, strict=True))
        self.slip = tuple(a + b for a, b in zip(self.slip, s, strict=True))
        mask = np.asarray(slip_ref) > 0.5
        self.abs_err_sum += float(np.abs(np.asarray(speed_ref)[mask] - np.asarray(speed_pred)[mask]).sum()) * 1000
        self.slipping_frames += int(mask.sum())

    @property
    def onset_f1(self) -> float:
        return f1(*self.onset)

    @property
    def slip_f1(self) -> float:
        return f1(*self.slip)

    @property
    def slip_mae_mm_s(self) -> float:
        return self.abs_err_sum / self.slipping_frames if self.slipping_frames else float("nan")


def score_table(scores: list[FingerScores], title: str = "") -> str:
    """Per-finger and mean onset F1, slip F1 and slip-speed MAE as a text table."""
    head = f"{'finger':<8} {'onset F1':>9} {'slip F1':>8} {'slip MAE mm/s':>14} {'onsets ref/pred':>16}"
    rows = ([title] if title else []) + [head, "-" * len(head)]
    for finger, s in zip(schema.FINGERS, scores, strict=True):
        tp, fp, fn = s.onset
        rows.append(f"{finger:<8} {s.onset_f1:9.3f} {s.slip_f1:8.3f} {s.slip_mae_mm_s:14.2f} {tp + fn:>8}/{tp + fp:<7}")
    mae = [s.slip_mae_mm_s for s in scores if s.slipping_frames]
    rows.append(f"{'mean':<8} {np.mean([s.onset_f1 for s in scores]):9.3f} {np.mean([s.slip_f1 for s in scores]):8.3f} "
                f"{(np.mean(mae) if mae else float('nan')):14.2f}")
    return "\n".join(rows)
