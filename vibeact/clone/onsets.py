"""Audio-aligned contact onsets: each clone onset moved to the impact its finger's microphones heard.

The clone finds a contact where the recorded fingertip geometrically meets the recorded (or calibrated)
object, so a calibration offset of a millimetre, at a few cm/s of approach, moves the onset by frames. The
impact that starts a contact is a sharp transient on the two microphones inside that fingertip: its time
is known to about a millisecond. For every clone onset of a finger :func:`refine_onsets` looks for the
strongest energy jump of that finger's microphones within ``OnsetParams.window_s`` of it and, if the jump is
clear and unique, moves the onset there (the contact flags start at the first frame at or after the
impact). It refuses, and keeps the clone's onset, when:

* no jump reaches ``min_jump_db`` over the level just before it (a soft touch, or masked by sliding noise);
* a second, separate jump within the window comes within ``ambiguity_db`` of the strongest (two events);
* another finger's microphones jump more at that moment (the sound is cross-talk of that finger's impact).

Detection function, per finger: the two channels high-passed (``highpass_hz``), energy in hops of
``hop_s``, then ``10 log10(E[h] / mean(E over the preceding baseline_s))``. Everything here is numpy /
scipy on one episode's audio; parameters and counts go into the label provenance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vibeact import schema
from vibeact.metrics import rising_edges


@dataclass(frozen=True)
class OnsetParams:
    """How clone onsets are refined with the fingertip audio (``vibeact label --onsets audio``)."""

    #: search window around each clone onset [s], both sides
    window_s: float = 0.1
    #: high-pass corner of the detection function [Hz] (removes servo hum and gear tones)
    highpass_hz: float = 1000.0
    #: energy hop [s] and the baseline the jump is measured against [s]
    hop_s: float = 0.001
    baseline_s: float = 0.01
    #: the smallest energy jump accepted as an impact [dB]
    min_jump_db: float = 10.0
    #: a second jump this close to the strongest [dB] (and more than ``separation_s`` away) is ambiguous
    ambiguity_db: float = 3.0
    separation_s: float = 0.005
    #: microphones per finger, in schema.MICROPHONES order (finger f owns channels f*k ... f*k+k-1)
    mics_per_finger: int = schema.MICS_PER_FINGER

    def __post_init__(self) -> None:
        for name in ("window_s", "highpass_hz", "hop_s", "baseline_s", "separation_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"onset {name} {getattr(self, name)}: expected > 0")


#: Why an onset was left where the clone put it.
REFUSALS = ("no_transient", "ambiguous", "crosstalk")


@dataclass
class OnsetRefinement:
    """What refinement did to one episode (or a sum over episodes): counts per finger and the shifts."""

    moved: list[int] = field(default_factory=lambda: [0] * schema.NUM_FINGERS)
    kept: list[int] = field(default_factory=lambda: [0] * schema.NUM_FINGERS)  # audio agrees (same frame)
    refused: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REFUSALS, 0))
    shift_sum_frames: int = 0  # sum of the moved onsets' shifts (negative: earlier than the clone's)

    def merge(self, other: OnsetRefinement) -> None:
        self.moved = [a + b for a, b in zip(self.moved, other.moved, strict=True)]
        self.kept = [a + b for a, b in zip(self.kept, other.kept, strict=True)]
        for k, v in other.refused.items():
            self.refused[k] = self.refused.get(k, 0) + v
        self.shift_sum_frames += other.shift_sum_frames

    def as_array(self) -> np.ndarray:
        """The counts as one int array (staged beside an episode's labels)."""
        return np.array([*self.moved, *self.kept, *(self.refused[k] for k in REFUSALS), self.shift_sum_frames])

    @classmethod
    def from_array(cls, a: np.ndarray) -> OnsetRefinement:
        a = [int(x) for x in np.asarray(a).tolist()]
        n = schema.NUM_FINGERS
        return cls(a[:n], a[n:2 * n], dict(zip(REFUSALS, a[2 * n:2 * n + len(REFUSALS)], strict=True)), a[-1])

    def to_json(self) -> dict:
        moved = sum(self.moved)
        return {"moved": dict(zip(schema.FINGERS, self.moved, strict=True)),
                "kept": dict(zip(schema.FINGERS, self.kept, strict=True)),
                "refused": dict(self.refused),
                "mean_shift_frames": round(self.shift_sum_frames / moved, 3) if moved else 0.0}


def detection_function(audio: np.ndarray, sample_rate: float, params: OnsetParams) -> tuple[np.ndarray, float]:
    """Per-finger energy jump [dB] (hops, 4) of episode audio (channels, samples), and the hop [s]."""
    from scipy.signal import butter, sosfilt

    audio = np.asarray(audio, dtype=np.float64)
    k = params.mics_per_finger
    if audio.ndim != 2 or audio.shape[0] != k * schema.NUM_FINGERS:
        raise ValueError(f"onset audio: expected ({k * schema.NUM_FINGERS}, samples), got {audio.shape}")
    sos = butter(2, params.highpass_hz, "highpass", fs=sample_rate, output="sos")
    x = sosfilt(sos, audio, axis=1) ** 2
    hop = max(1, int(round(params.hop_s * sample_rate)))
    n = x.shape[1] // hop
    e = x[:, : n * hop].reshape(x.shape[0], n, hop).sum(axis=2)
    e = e.reshape(schema.NUM_FINGERS, k, n).sum(axis=1).T + 1e-20  # (hops, 4)
    b = max(1, int(round(params.baseline_s / params.hop_s)))
    cs = np.concatenate([np.zeros((1, 4)), np.cumsum(e, axis=0)])
    idx = np.arange(n)
    lo = np.maximum(idx - b, 0)
    base = (cs[idx] - cs[lo]) / np.maximum(idx - lo, 1)[:, None]
    base[0] = e[0]
    return 10.0 * np.log10(e / np.maximum(base, 1e-20)), hop / sample_rate


def refine_onsets(contact: np.ndarray, audio: np.ndarray, fps: float, sample_rate: float,
                  params: OnsetParams = OnsetParams(),  # noqa: B008 - frozen dataclass
                  clock_scale: float = 1.0) -> tuple[np.ndarray, OnsetRefinement]:
    """Contact flags (frames, 4) with each onset moved to its audio transient, and what was done.

    ``audio`` (channels, samples) is the episode's audio; its sample ``j`` is at frame time
    ``j / (sample_rate * clock_scale)`` (frame 0 at time 0). An onset moved earlier turns the frames between
    on; moved later, turns them off (never past the end of that contact).
    """
    contact = np.asarray(contact, dtype=bool).copy()
    jump, hop_s = detection_function(audio, sample_rate * clock_scale, params)
    n_hops = len(jump)
    w = int(round(params.window_s / hop_s))
    sep = int(round(params.separation_s / hop_s))
    report = OnsetRefinement()
    frames = len(contact)
    for f in range(schema.NUM_FINGERS):
        col = contact[:, f].copy()
        ends = np.flatnonzero(col & ~np.r_[col[1:], False])  # last frame of each contact run
        for k in rising_edges(col):
            centre = int(round(k / fps / hop_s))
            a, b = max(centre - w, 0), min(centre + w + 1, n_hops)
            if b - a < 1:
                report.refused["no_transient"] += 1
                continue
            seg = jump[a:b, f]
            h = int(np.argmax(seg))
            best = seg[h]
            if best < params.min_jump_db:
                report.refused["no_transient"] += 1
                continue
            far = np.abs(np.arange(b - a) - h) > sep
            if far.any() and seg[far].max() >= best - params.ambiguity_db:
                report.refused["ambiguous"] += 1
                continue
            if jump[a + h].argmax() != f:
                report.refused["crosstalk"] += 1
                continue
            t = (a + h) * hop_s  # start of the hop where the energy jumped
            new = min(int(np.ceil(t * fps - 1e-9)), frames - 1)
            prev_end = ends[ends < k].max() if (ends < k).any() else -1
            end = ends[ends >= k].min()
            new = max(new, prev_end + 2)  # never merge into the previous contact
            new = min(new, end)  # never past the end of this one
            if new < k:
                contact[new:k, f] = True
            elif new > k:
                contact[k:new, f] = False
            if new == k:
                report.kept[f] += 1
            else:
                report.moved[f] += 1
                report.shift_sum_frames += int(new - k)
    return contact, report
