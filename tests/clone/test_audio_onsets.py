"""Audio-aligned onsets: clicks at known sample positions move (or do not move) the clone's onsets."""

from __future__ import annotations

import numpy as np
import pytest
from test_label import touch_dataset  # noqa: F401 - the fixture

from vibeact import schema
from vibeact.clone.onsets import OnsetParams, OnsetRefinement, refine_onsets

SR = 48_000
FPS = 100
SECONDS = 0.6


def quiet_audio(seed: int = 0) -> np.ndarray:
    """Eight channels of a -80 dBFS white noise floor."""
    return np.random.default_rng(seed).normal(0.0, 1e-4, (schema.NUM_MICROPHONES, int(SECONDS * SR)))


def add_click(audio: np.ndarray, finger: int, sample: int, amp: float = 0.1) -> None:
    """A decaying 5 kHz burst starting exactly at ``sample`` on both microphones of ``finger``."""
    n = np.arange(480)
    burst = amp * np.sin(2 * np.pi * 5000 * n / SR) * np.exp(-n / 96.0)
    for c in (2 * finger, 2 * finger + 1):
        audio[c, sample:sample + len(burst)] += burst


def contact_from(frame: int, until: int = 45) -> np.ndarray:
    c = np.zeros((int(SECONDS * FPS), schema.NUM_FINGERS), dtype=bool)
    c[frame:until, 1] = True  # the middle finger
    return c


def test_onset_moves_later_to_the_click():
    audio = quiet_audio()
    add_click(audio, 1, int(0.237 * SR))  # the impact at 0.237 s: the first frame at or after it is 24
    out, rep = refine_onsets(contact_from(20), audio, FPS, SR)
    assert np.flatnonzero(out[:, 1])[0] == 24
    assert out[24:45, 1].all() and not out[45:, 1].any()
    assert rep.moved == [0, 1, 0, 0] and rep.shift_sum_frames == 4


def test_onset_moves_earlier_to_the_click():
    audio = quiet_audio()
    add_click(audio, 1, int(0.163 * SR))  # ceil(16.3) = 17
    out, rep = refine_onsets(contact_from(20), audio, FPS, SR)
    assert np.flatnonzero(out[:, 1])[0] == 17
    assert rep.shift_sum_frames == -3


def test_click_on_the_frame_keeps_the_onset():
    audio = quiet_audio()
    add_click(audio, 1, int(0.195 * SR))  # ceil(19.5) = 20: the clone was right
    out, rep = refine_onsets(contact_from(20), audio, FPS, SR)
    assert (out == contact_from(20)).all()
    assert rep.kept == [0, 1, 0, 0] and rep.moved == [0, 0, 0, 0]


def test_two_equal_clicks_in_the_window_are_refused():
    audio = quiet_audio()
    add_click(audio, 1, int(0.18 * SR))
    add_click(audio, 1, int(0.22 * SR))
    out, rep = refine_onsets(contact_from(20), audio, FPS, SR)
    assert (out == contact_from(20)).all()
    assert rep.refused["ambiguous"] == 1


def test_silence_and_clicks_outside_the_window_are_refused():
    audio = quiet_audio()
    add_click(audio, 1, int(0.35 * SR))  # 150 ms after the clone onset: outside the default ±100 ms
    out, rep = refine_onsets(contact_from(20, until=30), audio, FPS, SR)
    assert (out == contact_from(20, until=30)).all()
    assert rep.refused["no_transient"] == 1
    # a wider window finds it, but the onset never moves past the end of its contact (frame 29)
    out, _ = refine_onsets(contact_from(20, until=30), audio, FPS, SR, OnsetParams(window_s=0.3))
    assert np.flatnonzero(out[:, 1]).tolist() == [29]


def test_crosstalk_of_another_fingers_impact_is_refused():
    audio = quiet_audio()
    add_click(audio, 0, int(0.237 * SR), amp=0.2)  # index impact ...
    add_click(audio, 1, int(0.237 * SR), amp=0.02)  # ... heard 20 dB down on the middle finger's mics
    out, rep = refine_onsets(contact_from(20), audio, FPS, SR)
    assert (out == contact_from(20)).all()
    assert rep.refused["crosstalk"] == 1


def test_clock_scale_maps_audio_samples_to_frame_time():
    audio = quiet_audio()
    scale = 1.02  # audio sample j is at frame time j / (SR * scale)
    add_click(audio, 1, int(0.237 * SR * scale))
    out, _ = refine_onsets(contact_from(20), audio, FPS, SR, clock_scale=scale)
    assert np.flatnonzero(out[:, 1])[0] == 24


def test_refinement_counts_round_trip_and_merge():
    a = OnsetRefinement([1, 0, 2, 0], [0, 3, 0, 0], {"no_transient": 1, "ambiguous": 0, "crosstalk": 2}, -4)
    b = OnsetRefinement.from_array(a.as_array())
    assert b == a
    b.merge(a)
    assert b.moved == [2, 0, 4, 0] and b.refused["crosstalk"] == 4
    assert b.to_json()["mean_shift_frames"] == pytest.approx(-8 / 6, abs=1e-3)


def test_bad_params_are_refused():
    with pytest.raises(ValueError, match="window_s"):
        OnsetParams(window_s=0)


def test_label_provenance_records_the_refinement(touch_dataset, tmp_path):  # noqa: F811
    from vibeact.clone.label import label_dataset
    from vibeact.data.dataset import open_dataset

    root, assets = touch_dataset
    ds = open_dataset("test/touch", root)
    clone = label_dataset(ds, tmp_path / "clone", object_assets=assets, progress=False)
    audio = label_dataset(ds, tmp_path / "audio", object_assets=assets, progress=False,
                          onsets=OnsetParams(window_s=0.03))
    assert open_dataset("test/touch", clone.root).meta.history[-1]["params"]["onsets"] == {"source": "clone"}
    entry = open_dataset("test/touch", audio.root).meta.history[-1]["params"]
    assert entry["onsets"]["source"] == "audio" and entry["onsets"]["window_s"] == 0.03
    done = entry["onset_refinement"]
    # every onset the clone found (two touches per episode, index finger) is moved, kept or refused once
    accounted = sum(done["moved"].values()) + sum(done["kept"].values()) + sum(done["refused"].values())
    assert accounted == sum(r["onsets"] for r in clone.per_finger) == 4
