"""``vibeact label-quality``: the clone's labels against the world's truth (synthetic datasets).

A real rig has no truth; the synthetic rig records the world's per-finger contact, normal force and slip
speed beside the audio, so the labelling pipeline itself (replay of noisy, jittered recordings in an
unperturbed clone) can be measured. The truth goes through the same tactile rules, with the parameters of
the dataset's last labelling run, before it is compared.

:func:`label_quality` scores the labels a dataset carries; :func:`replay_quality` replays an unlabelled (or
labelled) synthetic dataset in memory with other replay / onset settings and scores those, without writing
a new version (error budgets and parameter studies).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibeact import schema, tactile
from vibeact.data.dataset import VibeactDataset
from vibeact.errors import VibeactDataError
from vibeact.metrics import FingerScores, f1, fmt, frame_counts, score_table, summarize


@dataclass
class LabelQuality:
    """Scores of one dataset's labels against its truth (per finger; the means are per-finger means)."""

    fingers: list[FingerScores]
    contact_f1: list[float]
    tolerance: int
    frames: int

    def table(self) -> str:
        text = score_table(self.fingers, f"labels vs world truth ({self.frames} frames; onset F1 with "
                                         f"±{self.tolerance}-frame tolerance; slip MAE over truly slipping frames)")
        contact = "  ".join(f"{f} {fmt(c)}" for f, c in zip(schema.FINGERS, self.contact_f1, strict=True))
        return f"{text}\ncontact F1: {contact}"

    def means(self) -> dict[str, float]:
        """Per-finger means of onset F1, slip F1 and slip MAE [mm/s] over the fingers where each is defined
        (a finger with nothing to find and nothing found is left out) and the pooled scores, as
        :func:`vibeact.metrics.score_table` prints them."""
        s = summarize(self.fingers)
        return {"onset_f1": s.onset_f1, "slip_f1": s.slip_f1, "slip_mae_mm_s": s.slip_mae_mm_s,
                "onset_f1_pooled": s.onset_f1_pooled, "slip_f1_pooled": s.slip_f1_pooled,
                "slip_mae_pooled_mm_s": s.slip_mae_pooled_mm_s,
                "onsets_ref": int(sum(f.onset[0] + f.onset[2] for f in self.fingers)),
                "onsets_pred": int(sum(f.onset[0] + f.onset[1] for f in self.fingers))}


class QualityAccumulator:
    """Per-finger counts of labels against truth, episode by episode."""

    def __init__(self, params: tactile.TactileParams, fps: float, tolerance: int = 1) -> None:
        self.params, self.fps, self.tolerance = params, fps, tolerance
        self.scores = [FingerScores() for _ in schema.FINGERS]
        self.contact_counts = np.zeros((schema.NUM_FINGERS, 3), dtype=np.int64)
        self.frames = 0

    def add(self, truth: dict[str, np.ndarray], labels: dict[str, np.ndarray]) -> None:
        """One episode: truth columns (contact, slip speed) and label columns (onset, slip, slip speed, contact)."""
        truth_contact = truth[schema.TRUTH_CONTACT_KEY] > 0.5
        truth_speed = truth[schema.TRUTH_SLIP_SPEED_KEY]
        z = tactile.legacy_vector(truth_contact, truth_speed, self.fps, self.params)
        for f in range(schema.NUM_FINGERS):
            self.scores[f].add(z[:, 3 * f + 2], labels[schema.LABEL_ONSET_KEY][:, f], z[:, 3 * f],
                               labels[schema.LABEL_SLIP_KEY][:, f], truth_speed[:, f],
                               labels[schema.LABEL_SLIP_SPEED_KEY][:, f], self.tolerance)
            self.contact_counts[f] += frame_counts(truth_contact[:, f], labels[schema.LABEL_CONTACT_KEY][:, f] > 0.5)
        self.frames += len(truth_contact)

    def result(self) -> LabelQuality:
        return LabelQuality(self.scores, [f1(*row) for row in self.contact_counts.tolist()], self.tolerance,
                            self.frames)


def _label_params(ds: VibeactDataset) -> tactile.TactileParams:
    for entry in reversed(ds.meta.history):
        if entry["op"] == "label":
            return tactile.TactileParams(**entry["params"]["tactile"])
    return tactile.TactileParams()


def _need_truth(ds: VibeactDataset, keys: list[str], what: str) -> None:
    missing = [k for k in keys if k not in ds.features]
    if missing:
        raise VibeactDataError(f"dataset lacks {what}", file=ds.root, field=", ".join(missing),
                               expected="a labelled dataset of the synthetic rig (vibeact synth → ingest → label)")


def label_quality(ds: VibeactDataset, *, tolerance: int = 1) -> LabelQuality:
    """Onset F1, slip-presence F1 and slip-speed MAE of the labels against the truth, per finger."""
    need = [*schema.TRUTH_KEYS, schema.LABEL_ONSET_KEY, schema.LABEL_SLIP_KEY, schema.LABEL_SLIP_SPEED_KEY,
            schema.LABEL_CONTACT_KEY]
    _need_truth(ds, need, "labels or truth")
    acc = QualityAccumulator(_label_params(ds), ds.fps, tolerance)
    for e in range(ds.num_episodes):
        c = ds.columns(need, [e])
        acc.add(c, c)
    return acc.result()


def replay_quality(ds: VibeactDataset, *, replay=None, params: tactile.TactileParams | None = None,
                   onsets=None, tolerance: int = 1, episodes: list[int] | None = None,
                   refinement=None) -> LabelQuality:
    """Label ``ds`` in memory (replay, tactile rules, onset refinement) and score it against its truth.

    ``replay`` is a :class:`vibeact.clone.replay.ReplayParams`, ``onsets`` an
    :class:`vibeact.clone.onsets.OnsetParams` (``None``: the clone's own onsets).
    """
    from vibeact.clone.label import label_episodes

    _need_truth(ds, list(schema.TRUTH_KEYS), "truth")
    params = params or tactile.TactileParams()
    acc = QualityAccumulator(params, ds.fps, tolerance)
    todo = list(range(ds.num_episodes)) if episodes is None else list(episodes)
    for e, cols in label_episodes(ds, todo, replay=replay, params=params, onsets=onsets, refinement=refinement):
        acc.add(ds.columns(list(schema.TRUTH_KEYS), [e]), cols)
    return acc.result()
