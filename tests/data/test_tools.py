import numpy as np
import pytest

from vibeact import schema
from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset
from vibeact.data.dataset import open_dataset
from vibeact.data.tools import delete_episodes, merge_datasets, split_dataset
from vibeact.errors import VibeactDataError


def _same_episode(a, ea, b, eb):
    ca, cb = a.episode_columns(ea), b.episode_columns(eb)
    assert ca.keys() == cb.keys()
    for k in ca:
        np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    n = len(ca[schema.STATE_KEY])
    for t in [0.0, 0.05, (n - 1) / a.fps]:
        wa, pa = a.audio_window(ea, t)
        wb, pb = b.audio_window(eb, t)
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(pa, pb)
    assert a.episode_tasks()[ea] == b.episode_tasks()[eb]


def test_split_keeps_audio_and_frames(two_sessions, tmp_path):
    src = two_sessions
    roots = split_dataset(src, {"train": [0, 3], "val": [1]}, tmp_path / "splits")
    train = open_dataset(f"{src.repo_id}_train", roots["train"])
    val = open_dataset(f"{src.repo_id}_val", roots["val"])
    assert (train.num_episodes, val.num_episodes) == (2, 1)
    _same_episode(src, 0, train, 0)
    _same_episode(src, 3, train, 1)
    _same_episode(src, 1, val, 0)
    stock = LeRobotDataset(f"{src.repo_id}_train", root=roots["train"], video_backend=VIDEO_BACKEND)
    assert len(stock) == train.num_frames == int(np.diff(src.episode_bounds[[0, 3]], axis=1).sum())
    # history and content version
    assert train.meta.history[-1]["op"] == "split"
    assert train.meta.content_version == "1.1" and src.meta.content_version == "1.0"
    assert [s["episodes"] for s in train.meta.sessions] == [[0], [1]]
    # only the audio files still referenced are carried
    assert len({e.file for e in val.meta.audio_episodes}) == 1
    assert len(list((roots["val"] / "audio").rglob("*.flac"))) == 1


def test_split_refuses_overlap(two_sessions, tmp_path):
    with pytest.raises(VibeactDataError, match="episode 1"):
        split_dataset(two_sessions, {"a": [0, 1], "b": [1, 2]}, tmp_path)


def test_delete_then_merge_restores(two_sessions, tmp_path):
    src = two_sessions
    kept = open_dataset(src.repo_id, delete_episodes(src, [2, 3], tmp_path / "kept"))
    assert kept.num_episodes == 2
    assert kept.meta.history[-1]["params"]["deleted"] == [2, 3]
    assert len(kept.meta.sessions) == 1  # the second session lost all its episodes
    rest = open_dataset(src.repo_id, delete_episodes(src, [0, 1], tmp_path / "rest"))
    merged = open_dataset("test/merged", merge_datasets([kept, rest], tmp_path / "merged", "test/merged"))
    assert merged.num_episodes == src.num_episodes
    for e in range(src.num_episodes):
        _same_episode(src, e, merged, e)
    assert merged.meta.history[-1]["op"] == "merge"
    assert merged.meta.content_version == "1.2"
    assert [s["episodes"] for s in merged.meta.sessions] == [[0, 1], [2, 3]]
    LeRobotDataset("test/merged", root=tmp_path / "merged", video_backend=VIDEO_BACKEND)


def test_merge_refuses_different_features(two_sessions, tmp_path):
    import json

    other = tmp_path / "other"
    delete_episodes(two_sessions, [0], other)
    info_path = other / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.extra"] = {"dtype": "float32", "shape": [1], "names": None}
    info_path.write_text(json.dumps(info))
    with pytest.raises(VibeactDataError, match="observation.extra"):
        merge_datasets([two_sessions, open_dataset("x/other", other)], tmp_path / "m", "x/m")
    assert not (tmp_path / "m").exists()


def test_tools_never_overwrite(two_sessions, tmp_path):
    existing = tmp_path / "exists"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        delete_episodes(two_sessions, [0], existing)
    assert (existing / "keep.txt").read_text() == "mine"
    with pytest.raises(VibeactDataError, match="episode 7"):
        delete_episodes(two_sessions, [7], tmp_path / "x")
