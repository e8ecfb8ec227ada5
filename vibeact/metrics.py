"""Tactile metrics shared by label quality (clone vs world truth) and the estimator (prediction vs label).

Pure numpy, imports nothing of vibeact's but the schema. Arrays are (frames, 4) in finger order.

* **Onset F1** is event-based: an onset event is the first frame of a pulse (a rising edge of ``e``). A
  predicted event matches a true one at most ``tolerance`` frames away (±1 by default); each true event
  matches at most one prediction (greedy, in time order).
* **Slip-presence F1** is frame-based over ``b``.
* **Slip-speed MAE** is in mm/s over the frames that slip in the reference (``b_ref = 1``).

A score with nothing to find and nothing found is **undefined** (NaN, printed ``–``), never 1: it is left out
of the per-finger mean, whose row says how many fingers it averages. The **pooled** (micro) scores sum the
counts of all fingers first, so a finger with three events weighs three events, not a quarter of the table.
Checkpoints are chosen by :func:`selection_score` (pooled F1s), which a constant predictor cannot win
(``docs/metrics.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from vibeact import schema

#: How an undefined score is printed.
UNDEFINED = "–"


def rising_edges(x: np.ndarray) -> np.ndarray:
    """Frame indices where a boolean series turns on."""
    x = np.asarray(x, dtype=bool).reshape(-1)
    return np.flatnonzero(x & ~np.r_[False, x[:-1]])


def f1(tp: int, fp: int, fn: int) -> float:
    """F1 of counts; NaN (undefined) when there is nothing to find and nothing was found."""
    if tp + fp + fn == 0:
        return float("nan")
    return 2 * tp / (2 * tp + fp + fn)


def fmt(value: float, width: int = 0, digits: int = 3) -> str:
    """``value`` with ``digits`` decimals, right-aligned in ``width``; ``–`` when undefined (NaN)."""
    text = UNDEFINED if math.isnan(value) else f"{value:.{digits}f}"
    return f"{text:>{width}}"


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


def _plus(a: tuple[int, int, int], b: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(x + y) for x, y in zip(a, b, strict=True))


@dataclass
class FingerScores:
    """Accumulated counts for one finger (sum over episodes, then read the scores)."""

    onset: tuple[int, int, int] = (0, 0, 0)
    slip: tuple[int, int, int] = (0, 0, 0)
    abs_err_sum: float = 0.0  # mm/s over reference-slipping frames
    slipping_frames: int = 0
    frames: int = 0

    def add(self, onset_ref, onset_pred, slip_ref, slip_pred, speed_ref, speed_pred, tolerance: int = 1) -> None:
        """One episode of one finger: onset pulses e, slip presence b, slip speed [m/s]."""
        o = event_counts(rising_edges(np.asarray(onset_ref) > 0.5), rising_edges(np.asarray(onset_pred) > 0.5),
                         tolerance)
        s = frame_counts(np.asarray(slip_ref) > 0.5, np.asarray(slip_pred) > 0.5)
        self.onset, self.slip = _plus(self.onset, o), _plus(self.slip, s)
        mask = np.asarray(slip_ref) > 0.5
        self.abs_err_sum += float(np.abs(np.asarray(speed_ref)[mask] - np.asarray(speed_pred)[mask]).sum()) * 1000
        self.slipping_frames += int(mask.sum())
        self.frames += int(mask.size)

    def __iadd__(self, other: FingerScores) -> FingerScores:
        self.onset, self.slip = _plus(self.onset, other.onset), _plus(self.slip, other.slip)
        self.abs_err_sum += other.abs_err_sum
        self.slipping_frames += other.slipping_frames
        self.frames += other.frames
        return self

    @property
    def onset_events(self) -> int:
        """Reference onset events (the onset F1's support)."""
        return self.onset[0] + self.onset[2]

    @property
    def predicted_onsets(self) -> int:
        return self.onset[0] + self.onset[1]

    @property
    def predicted_slipping(self) -> int:
        return self.slip[0] + self.slip[1]

    @property
    def onset_f1(self) -> float:
        return f1(*self.onset)

    @property
    def slip_f1(self) -> float:
        return f1(*self.slip)

    @property
    def slip_mae_mm_s(self) -> float:
        return self.abs_err_sum / self.slipping_frames if self.slipping_frames else float("nan")


def pooled(scores: Sequence[FingerScores]) -> FingerScores:
    """All fingers' counts summed (the micro average's counts)."""
    total = FingerScores()
    for s in scores:
        total += s
    return total


def _mean(values: list[float]) -> tuple[float, int]:
    defined = [v for v in values if not math.isnan(v)]
    return (float(np.mean(defined)) if defined else float("nan")), len(defined)


@dataclass(frozen=True)
class Summary:
    """Per-finger means (over the fingers where the score is defined, and how many) and pooled scores."""

    onset_f1: float
    onset_fingers: int
    slip_f1: float
    slip_fingers: int
    slip_mae_mm_s: float
    mae_fingers: int
    onset_f1_pooled: float
    slip_f1_pooled: float
    slip_mae_pooled_mm_s: float
    onset_events: int
    slipping_frames: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def summarize(scores: Sequence[FingerScores]) -> Summary:
    """Means over fingers (undefined ones left out) and pooled scores of per-finger counts."""
    total = pooled(scores)
    onset, n_onset = _mean([s.onset_f1 for s in scores])
    slip, n_slip = _mean([s.slip_f1 for s in scores])
    mae, n_mae = _mean([s.slip_mae_mm_s for s in scores])
    return Summary(onset, n_onset, slip, n_slip, mae, n_mae, total.onset_f1, total.slip_f1, total.slip_mae_mm_s,
                   total.onset_events, total.slipping_frames)


def selection_score(scores: Sequence[FingerScores]) -> float:
    """The checkpoint-selection score: pooled onset F1 + pooled slip F1, each counted where the reference
    holds events of its kind (an undefined term adds 0).

    A constant predictor cannot win it: all-zeros scores exactly 0; always-on predicts one onset per episode
    and slip on every frame (pooled slip F1 ``2P / (P + N)`` for ``P`` slipping of ``N`` frames, printed
    under every table), so a model has to beat the base rate. NaN when the reference holds no event at all
    (see :func:`require_events`).
    """
    total = pooled(scores)
    # with support, a pooled F1 is defined (tp + fn > 0)
    terms = [f for f, support in ((total.onset_f1, total.onset_events), (total.slip_f1, total.slipping_frames))
             if support]
    return float(sum(terms)) if terms else float("nan")


def always_slipping_f1(scores: Sequence[FingerScores]) -> float:
    """Pooled slip F1 of the constant predictor "every frame slips" on the same frames (the base rate)."""
    total = pooled(scores)
    return f1(total.slipping_frames, total.frames - total.slipping_frames, 0) if total.frames else float("nan")


def score_table(scores: Sequence[FingerScores], title: str = "") -> str:
    """Per-finger scores with their support, the mean over defined fingers and the pooled row, as text."""
    head = (f"{'finger':<8} {'onset F1':>9} {'slip F1':>9} {'slip MAE mm/s':>14} {'onsets ref/pred':>16} "
            f"{'slip frames ref/pred':>21}")
    rows = ([title] if title else []) + [head, "-" * len(head)]

    def row(name: str, s: FingerScores) -> str:
        onsets = f"{s.onset_events:>8}/{s.predicted_onsets:<7}"
        slips = f"{s.slipping_frames:>11}/{s.predicted_slipping:<9}"
        return (f"{name:<8} {fmt(s.onset_f1, 9)} {fmt(s.slip_f1, 9)} {fmt(s.slip_mae_mm_s, 14, 2)} {onsets} "
                f"{slips}").rstrip()

    rows += [row(finger, s) for finger, s in zip(schema.FINGERS, scores, strict=True)]
    m = summarize(scores)
    n = len(scores)
    rows.append(f"{'mean':<8} {fmt(m.onset_f1, 5)} ({m.onset_fingers}) {fmt(m.slip_f1, 5)} ({m.slip_fingers}) "
                f"{fmt(m.slip_mae_mm_s, 10, 2)} ({m.mae_fingers})")
    rows.append(row("pooled", pooled(scores)))
    rows.append(f"mean (n): over the n of {n} fingers with a defined score; {UNDEFINED}: nothing to find, nothing "
                f"found. Constant predictors here: all zeros scores 0 or {UNDEFINED}, 'always slipping' pooled "
                f"slip F1 {fmt(always_slipping_f1(scores))}")
    return "\n".join(rows)
