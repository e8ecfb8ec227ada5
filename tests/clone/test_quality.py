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
