"""``attach_audio`` on datasets that LeRobot's own ``lerobot-edit-dataset`` made from a vibeact one.

The edits are made by LeRobot's tool itself (its ``edit_dataset`` entry point, in process); the re-attached audio
is compared with windows read straight from the raw session files (conftest), not through vibeact.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vibeact.data import attach as attach_module
from vibeact.data.attach import attach_audio
from vibeact.data.dataset import open_dataset
from vibeact.data.validate import validate_dataset
from vibeact.errors import VibeactDataError

lerobot_edit = pytest.importorskip("lerobot.scripts.lerobot_edit_dataset")
REPO = "vibeact-tests/ingested"


def edit(operation, **kw) -> None:
    lerobot_edit.edit_dataset(lerobot_edit.EditDatasetConfig(operation=operation, **kw))


@pytest.fixture
def original(ingested, tmp_path):
    root = tmp_path / "orig"
    shutil.copytree(ingested.root, root)
    return root


def assert_audio_of(root, originals, sources, expected_window) -> None:
    """Edited episode i carries the raw audio of original episode ``originals[i]``."""
    ds = open_dataset("t/edited", root)
    assert ds.num_episodes == len(originals)
    for i, o in enumerate(originals):
        n = int(ds.episode_bounds[i, 1] - ds.episode_bounds[i, 0])
        for k in (0, n // 2, n - 1):
            audio, pad = ds.audio_window(i, k / 100)
            want, want_pad = expected_window(*sources[o], k)
            np.testing.assert_array_equal(pad, want_pad)
            np.testing.assert_allclose(audio, want, atol=1e-6)


def test_in_place_delete_is_refused_with_the_way_out_then_reattached(ingested, original, expected_window):
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[1]), repo_id=REPO, root=str(original),
         new_root=str(original))
    backup = original.with_name("orig_old")
    assert not (original / "audio").exists() and (backup / "meta" / "vibeact.json").is_file()
    with pytest.raises(VibeactDataError, match=rf"vibeact attach-audio .*--root {original} --from {backup}"):
        open_dataset(REPO, original)

    report = attach_audio(original, [backup], repo_id=REPO)
    assert report.mapping == [(0, 0), (0, 2)]
    assert_audio_of(original, [0, 2], ingested.episode_sources(), expected_window)
    assert validate_dataset(original).ok
    meta = json.loads((original / "meta" / "vibeact.json").read_text())
    assert meta["history"][-1]["op"] == "attach-audio" and meta["content_version"] == "1.1"
    # the sessions follow their episodes: original 0 (flac24) and 2 (wav16) are now 0 and 1
    assert [(s["session_id"], s["episodes"]) for s in meta["sessions"]] == [("flac24", [0]), ("wav16", [1])]
    assert not original.with_name(".orig.attach-audio").exists()


def test_merge_of_edited_copies_reattaches_every_episode(ingested, original, tmp_path, expected_window):
    part = tmp_path / "part"
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[0]), repo_id=REPO, root=str(original),
         new_root=str(part), new_repo_id="t/part")
    merged = tmp_path / "merged"
    edit(lerobot_edit.MergeConfig(repo_ids=["t/part", REPO], roots=[str(part), str(original)]),
         new_repo_id="t/merged", new_root=str(merged))
    report = attach_audio(merged, [original])
    assert report.mapping == [(0, 1), (0, 2), (0, 0), (0, 1), (0, 2)]
    assert_audio_of(merged, [1, 2, 0, 1, 2], ingested.episode_sources(), expected_window)
    meta = json.loads((merged / "meta" / "vibeact.json").read_text())
    assert [(s["session_id"], s["episodes"]) for s in meta["sessions"]] == [("flac24", [0, 2, 3]), ("wav16", [1, 4])]
    assert validate_dataset(merged).ok


def test_split_reattaches_from_the_original(ingested, original, tmp_path, expected_window):
    edit(lerobot_edit.SplitConfig(splits={"a": [0, 2], "b": [1]}), repo_id=REPO, root=str(original),
         new_root=str(tmp_path / "splits"))
    for name, originals in (("a", [0, 2]), ("b", [1])):
        attach_audio(tmp_path / "splits" / name, [original])
        assert_audio_of(tmp_path / "splits" / name, originals, ingested.episode_sources(), expected_window)


def test_another_datasets_edit_is_refused_and_nothing_is_written(original, two_session_root, tmp_path):
    edited = tmp_path / "edited"
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[0]), repo_id="t/two", root=str(two_session_root),
         new_root=str(edited), new_repo_id="t/edited")
    # that dataset has world-truth columns the original lacks: it cannot have been made from it
    with pytest.raises(VibeactDataError, match=r"truth\.contact.*columns this source lacks"):
        attach_audio(edited, [original])
    assert not (edited / "audio").exists() and not (edited / "meta" / "vibeact.json").exists()
    # the other way round the columns exist, but no episode's frames are the same
    ours = tmp_path / "ours"
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[0]), repo_id=REPO, root=str(original),
         new_root=str(ours), new_repo_id="t/ours")
    with pytest.raises(VibeactDataError, match=r"episodes \[0, 1\] match no episode of"):
        attach_audio(ours, [two_session_root])


def test_one_changed_frame_is_enough_to_refuse(original, tmp_path):
    edited = tmp_path / "edited"
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[0]), repo_id=REPO, root=str(original),
         new_root=str(edited), new_repo_id="t/edited")
    path = next((edited / "data").glob("*/*.parquet"))
    df = pd.read_parquet(path)
    row = int(np.flatnonzero(df["episode_index"].to_numpy() == 1)[5])
    action = df.at[row, "action"].copy()
    action[0] += 1e-3
    df.at[row, "action"] = action
    df.to_parquet(path)
    with pytest.raises(VibeactDataError, match=r"episodes \[1\] match no episode"):
        attach_audio(edited, [original])


def test_an_interrupted_attach_is_still_refused_and_a_rerun_finishes(original, tmp_path, monkeypatch):
    edited = tmp_path / "edited"
    edit(lerobot_edit.DeleteEpisodesConfig(episode_indices=[2]), repo_id=REPO, root=str(original),
         new_root=str(edited), new_repo_id="t/edited")

    real_replace = os.replace

    def crash(src, dst):
        if Path(dst) == edited / "meta" / "vibeact.json":  # dies after moving audio/ in, before the metadata
            raise OSError("disk full")
        real_replace(src, dst)

    monkeypatch.setattr(attach_module.os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        attach_audio(edited, [original])
    monkeypatch.undo()
    assert (edited / "audio").exists() and not (edited / "meta" / "vibeact.json").exists()
    with pytest.raises(VibeactDataError, match="attach-audio"):
        open_dataset("t/edited", edited)
    attach_audio(edited, [original])
    assert open_dataset("t/edited", edited).num_episodes == 2
    assert not edited.with_name(".edited.attach-audio").exists()
    with pytest.raises(VibeactDataError, match="already a vibeact dataset"):
        attach_audio(edited, [original])
