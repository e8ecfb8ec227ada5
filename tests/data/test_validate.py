"""``validate_dataset``: each kind of damage, made by hand on a copy of a good dataset, is found and located."""

from __future__ import annotations

import json
import shutil

import pytest
import soundfile as sf

from vibeact.data.validate import validate_dataset

META = "meta/vibeact.json"
SPAN_END = "audio/observation.audio.fingertips/to_timestamp"


@pytest.fixture
def copy(ingested, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(ingested.root, root)
    return root


def edit_meta(root, fn) -> None:
    path = root / META
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


def test_a_whole_dataset_has_no_problems(ingested):
    report = validate_dataset(ingested.root)
    assert report.ok, report.table()
    # 3 episodes in 2 sessions (conftest): one audio file per session
    assert (report.episodes, report.audio_files) == (3, 2)
    assert report.frames == ingested.report.frames


def test_a_missing_audio_file_is_named(copy):
    meta = json.loads((copy / META).read_text())
    rel = meta["audio_episodes"][2]["audio/observation.audio.fingertips/path"]
    (copy / rel).unlink()
    report = validate_dataset(copy)
    assert [(p.file, p.message) for p in report.problems] == [(str(copy / rel), "audio file missing")]


def test_a_corrupt_audio_file_is_found(copy):
    meta = json.loads((copy / META).read_text())
    path = copy / meta["audio_episodes"][0]["audio/observation.audio.fingertips/path"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2:] = b"\x00" * (len(data) - len(data) // 2)  # the second half of the frames is gone
    path.write_bytes(bytes(data))
    report = validate_dataset(copy)
    assert report.problems and all(p.file == str(path) for p in report.problems), report.table()
    assert any("not decodable" in p.message or "truncated" in p.message for p in report.problems)


def test_a_span_past_the_end_of_its_file(copy):
    meta = json.loads((copy / META).read_text())
    rel = meta["audio_episodes"][1]["audio/observation.audio.fingertips/path"]
    seconds = sf.info(str(copy / rel)).duration
    edit_meta(copy, lambda m: m["audio_episodes"][1].update({SPAN_END: seconds + 0.5}))
    report = validate_dataset(copy)
    assert [(p.episode, p.field) for p in report.problems] == [(1, SPAN_END)]
    assert "after the end of" in report.problems[0].message


def test_a_span_shorter_than_its_frames(copy):
    def shorten(m):
        ep = m["audio_episodes"][0]
        ep[SPAN_END] = ep["audio/observation.audio.fingertips/from_timestamp"] + 0.1  # the episode lasts > 1 s

    edit_meta(copy, shorten)
    report = validate_dataset(copy)
    assert [(p.episode, p.field) for p in report.problems] == [(0, SPAN_END)]
    assert "last frame" in report.problems[0].message


def test_an_episode_without_audio(copy):
    edit_meta(copy, lambda m: m["audio_episodes"].pop(2))
    report = validate_dataset(copy)
    assert [(p.episode, p.message) for p in report.problems] == [(2, "no audio span for this episode")]


def test_label_provenance_without_label_columns(copy):
    def claim_labels(m):
        m["history"].append({**m["history"][-1], "op": "label", "content_version": "1.1", "params": {}})
        m["content_version"] = "1.1"

    edit_meta(copy, claim_labels)
    report = validate_dataset(copy)
    fields = sorted(p.field for p in report.problems)
    # the label columns are missing, and the entry records none of its settings
    assert "features" in fields
    assert {"history.params.tactile", "history.params.replay", "history.params.clone_model_sha256"} <= set(fields)


def test_content_version_that_no_history_entry_made(copy):
    edit_meta(copy, lambda m: m.update(content_version="1.4"))
    report = validate_dataset(copy)
    assert [p.field for p in report.problems] == ["content_version"]


def test_episode_table_that_disagrees_with_the_frames(copy):
    info = json.loads((copy / "meta" / "info.json").read_text())
    info["total_frames"] += 1
    (copy / "meta" / "info.json").write_text(json.dumps(info))
    report = validate_dataset(copy)
    assert [p.field for p in report.problems] == ["total_frames"]


def test_not_a_dataset(tmp_path):
    report = validate_dataset(tmp_path)
    assert not report.ok and report.problems[0].field == "meta/info.json"
