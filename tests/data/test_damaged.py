"""Damaged datasets: a cut parquet file, a cut FLAC file, audio spans outside their file.

Every reader (``vibeact info``, ``viz``, ``label``, a training sample read) ends in one line naming the
file, the episode(s) and the field, exit status 2 on the command line; never a library traceback. The
expected file and episodes are worked out here from the dataset's own metadata and a plain sequential
decode of the damaged file, not taken from the code under test.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import soundfile as sf

from vibeact.audio.storage import AudioEpisode, AudioReader
from vibeact.cli import main
from vibeact.data.dataset import open_dataset
from vibeact.data.training import AudioWindowDataset
from vibeact.errors import VibeactDataError

REPO_ID = "test/two_sessions"  # the two_session_root fixture's
SAMPLE_RATE, FPS = 48_000, 100
AUDIO_KEY = "observation.audio.fingertips"
DATA_FILE = "data/chunk-000/file-000.parquet"
FLAC_FILE = f"audio/{AUDIO_KEY}/chunk-000/file-000.flac"


@pytest.fixture
def copy(two_session_root, tmp_path) -> Path:
    root = tmp_path / "ds"
    shutil.copytree(two_session_root, root)  # real copies: cutting one never touches the shared dataset
    return root


def _cut(path: Path, keep: float) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _decodable_samples(path: Path) -> int:
    """Samples a plain front-to-back decode gets out of a (damaged) file."""
    n = 0
    try:
        with sf.SoundFile(str(path)) as f:
            for block in f.blocks(4096, dtype="float32"):
                n += len(block)
    except (sf.LibsndfileError, RuntimeError):
        pass
    return n


def _audio_episodes(root: Path) -> list[dict]:
    return json.loads((root / "meta" / "vibeact.json").read_text())["audio_episodes"]


def _damage_parquet(root: Path) -> str:
    eps = pd.read_parquet(root / "meta" / "episodes")
    held = sorted(eps.loc[(eps["data/chunk_index"] == 0) & (eps["data/file_index"] == 0), "episode_index"])
    assert held == [0, 1, 2, 3]  # the small dataset keeps all its frames in one file
    _cut(root / DATA_FILE, 1 / 2)
    return f"{root / DATA_FILE}: episodes 0-3: field 'parquet footer': damaged parquet file ("


def _damage_flac(root: Path) -> str:
    _cut(root / FLAC_FILE, 1 / 3)
    ok = _decodable_samples(root / FLAC_FILE)
    mine = [e for e in _audio_episodes(root) if e[f"audio/{AUDIO_KEY}/path"] == FLAC_FILE]
    reaching = [e["episode_index"] for e in mine if round(e[f"audio/{AUDIO_KEY}/to_timestamp"] * SAMPLE_RATE) > ok]
    assert reaching, "the cut must reach into an episode"
    return f"{root / FLAC_FILE}: episode {min(reaching)}: field '{AUDIO_KEY}': truncated or corrupt audio file"


DAMAGE = {"parquet_cut_in_half": _damage_parquet, "flac_cut_to_a_third": _damage_flac}


def _command(name: str, root: Path, tmp_path: Path) -> list[str]:
    args = ["--repo-id", REPO_ID, "--root", str(root)]
    return {
        "info": ["info", *args],
        "viz": ["viz", *args, "--episode", "1", "--save", str(tmp_path / "episode.rrd")],
        "label": ["label", *args, "--out", str(tmp_path / "labelled")],
    }[name]


@pytest.mark.parametrize("damage", sorted(DAMAGE))
@pytest.mark.parametrize("command", ["info", "viz", "label"])
def test_commands_name_the_damaged_file_in_one_line(copy, tmp_path, capsys, damage, command):
    expected = DAMAGE[damage](copy)
    capsys.readouterr()
    assert main(_command(command, copy, tmp_path)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"error: {expected}"), err[0]
    assert not (tmp_path / "labelled").exists() and not (tmp_path / "episode.rrd").exists()


@pytest.mark.parametrize("cache", [False, True], ids=["seek", "decoded_cache"])
@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_training_sample_read_names_the_damaged_file(copy, tmp_path, damage, cache):
    expected = DAMAGE[damage](copy)
    with pytest.raises(VibeactDataError) as err:
        ds = open_dataset(REPO_ID, copy, audio_cache_dir=tmp_path / "cache" if cache else None)
        AudioWindowDataset(ds)[-1]
    assert f"{err.value}".startswith(expected)
    assert "\n" not in str(err.value)


def _reader(copy: Path, cache: Path | None, **kw) -> AudioReader:
    eps = [AudioEpisode.from_json(r) for r in _audio_episodes(copy)]
    return AudioReader(copy, eps, cache_dir=cache, **kw)


@pytest.mark.parametrize("cache", [False, True], ids=["seek", "decoded_cache"])
def test_reads_past_the_damage_are_named_even_without_the_upfront_check(copy, tmp_path, cache):
    expected = _damage_flac(copy)
    reader = _reader(copy, tmp_path / "cache" if cache else None)  # constructed directly: no check() ran
    episode = int(expected.split(": episode ")[1].split(":")[0])
    end = reader.episodes[episode].to_timestamp - reader.episodes[episode].from_timestamp
    with pytest.raises(VibeactDataError) as err:
        reader.window(episode, end)
    assert str(err.value).startswith(expected)


def _shift_span(root: Path, episode: int, key: str, by: float) -> float:
    meta = json.loads((root / "meta" / "vibeact.json").read_text())
    row = meta["audio_episodes"][episode]
    row[f"audio/{AUDIO_KEY}/{key}"] += by
    (root / "meta" / "vibeact.json").write_text(json.dumps(meta))
    return row[f"audio/{AUDIO_KEY}/{key}"]


@pytest.mark.parametrize(("key", "by"), [("to_timestamp", 1.0), ("from_timestamp", -5.0)])
def test_a_span_outside_its_file_is_named_at_open(copy, key, by):
    last = max(e["episode_index"] for e in _audio_episodes(copy))
    value = _shift_span(copy, last, key, by)
    path = copy / _audio_episodes(copy)[last][f"audio/{AUDIO_KEY}/path"]
    with pytest.raises(VibeactDataError) as err:
        open_dataset(REPO_ID, copy)
    assert (err.value.file, err.value.episode, err.value.field) == (str(path), last, f"audio/{AUDIO_KEY}/{key}")
    assert f"found {value:.3f} s" in str(err.value)


def test_reads_just_past_the_end_are_zeros_further_is_an_error(copy):
    """Ingest accepts audio that ends up to one dataset frame (10 ms) before the robot log does."""
    rel = _audio_episodes(copy)[0][f"audio/{AUDIO_KEY}/path"]
    frames = sf.info(str(copy / rel)).frames
    end_s = frames / SAMPLE_RATE
    reader = AudioReader(copy, [AudioEpisode(0, rel, end_s - 0.5, end_s + 0.2)])
    window = 0.2
    audio, _ = reader.window(0, 0.5 + (SAMPLE_RATE // FPS) / SAMPLE_RATE, window)  # one frame past the end
    tail = SAMPLE_RATE // FPS
    assert np.all(audio[:, -tail:] == 0.0) and np.any(audio[:, :-tail] != 0.0)
    with pytest.raises(VibeactDataError, match="audio span outside the file"):
        reader.window(0, 0.5 + 0.1, window)
