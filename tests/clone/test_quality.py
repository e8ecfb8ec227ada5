import numpy as np
import pytest

from vibeact import schema, tactile
from vibeact.clone.quality import label_quality
from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.meta import VibeactMeta
from vibeact.data.writer import EpisodeData, write_dataset
from vibeact.errors import VibeactDataError


def _dataset(tmp_path, shift_onset: int):
    audio = write_example_session(tmp_path / "raw", seconds=2.0) / "audio.flac"
    n = 120
    rng = np.random.default_rng(0)
    contact = np.zeros((n, 4), dtype=bool)
    contact[10:60, 0] = contact[80:110, 0] = True
    contact[20:90, 2] = True
    speed = np.where(contact, rng.uniform(0.0, 0.02, (n, 4)), 0.0)
    z = tactile.legacy_vector(contact, speed, 100.0)
    onset = np.roll(z[:, 2::3], shift_onset, axis=0)
    cols = {
        **{k: np.zeros((n, 23)) for k in (schema.STATE_KEY, schema.VELOCITY_KEY, schema.ACTION_KEY)},
        schema.TRUTH_CONTACT_KEY: contact, schema.TRUTH_NORMAL_FORCE_KEY: contact * 1.0,
        schema.TRUTH_SLIP_SPEED_KEY: speed,
        schema.LABEL_CONTACT_KEY: contact, schema.LABEL_NORMAL_FORCE_KEY: contact * 1.0,
        schema.LABEL_SLIP_SPEED_KEY: speed + 0.001, schema.LABEL_ONSET_KEY: onset,
        schema.LABEL_SLIP_KEY: z[:, 0::3], schema.LABEL_TACTILE_KEY: z,
    }
    meta = VibeactMeta()
    meta.audio = schema.audio_info()
    meta.record("ingest", {}, bump=False)
    root = tmp_path / f"ds{shift_onset}"
    features = schema.dataset_features(labels=True, truth=True)
    write_dataset(root, "t/q", features, [EpisodeData("t", cols, audio, 0.0, 1.2)], meta, progress=False)
    return open_dataset("t/q", root)


@pytest.mark.parametrize("shift, expected", [(0, 1.0), (1, 1.0), (2, 0.0)])
def test_label_quality_scores_known_cases(tmp_path, shift, expected):
    q = label_quality(_dataset(tmp_path, shift))
    assert q.fingers[0].onset_f1 == pytest.approx(expected)  # ±1 frame tolerance
    assert q.fingers[0].slip_f1 == 1.0
    assert q.fingers[0].slip_mae_mm_s == pytest.approx(1.0, abs=1e-3)
    # nothing to find, nothing found: undefined (NaN, printed '–'), never a perfect 1.0
    assert np.isnan(q.fingers[1].onset_f1) and q.fingers[1].slipping_frames == 0
    assert q.contact_f1[0] == 1.0
    assert "onset F1" in q.table()


def test_label_quality_needs_truth(two_session_root_unlabelled):
    with pytest.raises(VibeactDataError, match="label.onset"):
        label_quality(two_session_root_unlabelled)


@pytest.fixture
def two_session_root_unlabelled(tmp_path):
    from vibeact.data.ingest import ingest

    write_example_session(tmp_path / "raw" / "s", seconds=2.0, truth=True)
    ingest([tmp_path / "raw"], "t/u", tmp_path / "ds", progress=False)
    return open_dataset("t/u", tmp_path / "ds")


def test_means_leave_out_a_finger_with_nothing_to_find():
    """A finger with no onset and no slip in truth or labels is undefined: the means are over the other
    three (worked by hand), not NaN, and the pooled scores sum the counts."""
    from vibeact.clone.quality import LabelQuality
    from vibeact.metrics import FingerScores

    # (tp, fp, fn): onset F1 = 2tp / (2tp + fp + fn); slip the same; MAE = abs_err_sum / slipping frames
    fingers = [FingerScores((2, 0, 0), (3, 1, 0), 6.0, 3, 100),   # onset 1.0, slip 6/7, MAE 2.0
               FingerScores((1, 1, 0), (1, 0, 1), 12.0, 2, 100),  # onset 2/3, slip 2/3, MAE 6.0
               FingerScores((0, 0, 0), (0, 0, 0), 0.0, 0, 100),   # nothing to find, nothing found
               FingerScores((1, 0, 1), (4, 0, 0), 4.0, 4, 100)]   # onset 2/3, slip 1.0, MAE 1.0
    m = LabelQuality(fingers, [1.0] * 4, 1, 400).means()
    assert m["onset_f1"] == pytest.approx((1 + 2 / 3 + 2 / 3) / 3)
    assert m["slip_f1"] == pytest.approx((6 / 7 + 2 / 3 + 1) / 3)
    assert m["slip_mae_mm_s"] == pytest.approx((2 + 6 + 1) / 3)
    # pooled: onset tp 4 fp 1 fn 1 -> 8/10; slip tp 8 fp 1 fn 1 -> 16/18; MAE 22 / 9
    assert m["onset_f1_pooled"] == pytest.approx(0.8)
    assert m["slip_f1_pooled"] == pytest.approx(16 / 18)
    assert m["slip_mae_pooled_mm_s"] == pytest.approx(22 / 9)
    assert (m["onsets_ref"], m["onsets_pred"]) == (5, 5)  # tp + fn, tp + fp
