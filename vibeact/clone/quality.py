"""``vibeact label-quality``: the clone's labels against the world's truth (synthetic datasets).

A real rig has no truth; the synthetic rig records the world's per-finger contact, normal force and slip
speed beside the audio, so the labelling pipeline itself (replay of noisy, jittered recordings in an
unperturbed clone) can be measured. The truth goes through the same tactile rules, with the parameters of
the dataset's last labelling run, before it is compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibeact import schema, tactile
from vibeact.data.dataset import VibeactDataset
from vibeact.errors import VibeactDataError
from vibeact.metrics import FingerScores, f1, fmt, frame_counts, score_table


@dataclass
class LabelQuality:
    """Scores of one dataset's labels against its truth."""

    fingers: list[FingerScores]
    contact_f1: list[float]
    tolerance: int
    frames: int

    def table(self) -> str:
        text = score_table(self.fingers, f"labels vs world truth ({self.frames} frames; onset F1 with "
                                         f"±{self.tolerance}-frame tolerance; slip MAE over truly slipping frames)")
        contact = "  ".join(f"{f} {fmt(c)}" for f, c in zip(schema.FINGERS, self.contact_f1, strict=True))
        return f"{text}\ncontact F1: {contact}"


def _label_params(ds: VibeactDataset) -> tactile.TactileParams:
    for entry in reversed(ds.meta.history):
        if entry["op"] == "label":
            return tactile.TactileParams(**entry["params"]["tactile"])
    return tactile.TactileParams()


def label_quality(ds: VibeactDataset, *, tolerance: int = 1) -> LabelQuality:
    """Onset F1, slip-presence F1 and slip-speed MAE of the labels against the truth, per finger."""
    need = [*schema.TRUTH_KEYS, schema.LABEL_ONSET_KEY, schema.LABEL_SLIP_KEY, schema.LABEL_SLIP_SPEED_KEY,
            schema.LABEL_CONTACT_KEY]
    missing = [k for k in need if k not in ds.features]
    if missing:
        raise VibeactDataError(
            "dataset lacks labels or truth", file=ds.root, field=", ".join(missing),
            expected="a labelled dataset of the synthetic rig (vibeact synth → ingest → label)",
        )
    params = _label_params(ds)
    scores = [FingerScores() for _ in schema.FINGERS]
    contact_counts = np.zeros((schema.NUM_FINGERS, 3), dtype=np.int64)
    for e in range(ds.num_episodes):
        c = ds.columns(need, [e])
        truth_contact = c[schema.TRUTH_CONTACT_KEY] > 0.5
        truth_speed = c[schema.TRUTH_SLIP_SPEED_KEY]
        z = tactile.legacy_vector(truth_contact, truth_speed, ds.fps, params)
        for f in range(schema.NUM_FINGERS):
            scores[f].add(z[:, 3 * f + 2], c[schema.LABEL_ONSET_KEY][:, f], z[:, 3 * f],
                          c[schema.LABEL_SLIP_KEY][:, f], truth_speed[:, f], c[schema.LABEL_SLIP_SPEED_KEY][:, f],
                          tolerance)
            contact_counts[f] += frame_counts(truth_contact[:, f], c[schema.LABEL_CONTACT_KEY][:, f] > 0.5)
    return LabelQuality(scores, [f1(*row) for row in contact_counts.tolist()], tolerance, ds.num_frames)
