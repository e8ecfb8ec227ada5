"""Storing recordings losslessly and reading frame-aligned windows (vibeact.audio.storage)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from vibeact import schema
from vibeact.audio.storage import AudioEpisode, AudioReader, audio_file_path, store_audio
from vibeact.errors import VibeactDataError

SR = 48_000
N = 9_600


def _int_audio(frames: int, bits: int, seed: int = 0, channels: int = 8) -> np.ndarray:
    """Integer samples at full scale of ``bits``, shifted into int32 as soundfile expects."""
    rng = np.random.default_rng(seed)
    full = 2 ** (bits - 1)
    x = np.clip(np.round(rng.normal(0, 0.05, (frames, channels)) * full), -full + 1, full - 2).astype(np.int32)
    return x << (32 - bits)


def _leftovers(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


# ── storing ──────────────────────────────────────────────────────────────────────────────────────────


def test_schema_window_is_200_ms_at_48_khz():
    assert (schema.AUDIO_SAMPLE_RATE, schema.AUDIO_WINDOW_SAMPLES, schema.NUM_MICROPHONES) == (SR, N, 8)


def test_flac_24_is_copied_byte_for_byte(tmp_path):
    src = tmp_path / "rec.flac"
    sf.write(src, _int_audio(30_000, 24), SR, subtype="PCM_24")
    stored = store_audio(src, tmp_path / "out" / "a.flac", channels=8, sample_rate=SR)
    assert (tmp_path / "out" / "a.flac").read_bytes() == src.read_bytes()
    assert (stored.frames, stored.subtype, stored.bit_depth, stored.transcoded) == (30_000, "PCM_24", 24, False)
    assert stored.clipped_fraction == 0.0
    assert _leftovers(tmp_path / "out", {"a.flac"}) == []


@pytest.mark.parametrize("bits", [16, 24])
def test_wav_is_transcoded_losslessly_keeping_its_bit_depth(tmp_path, bits):
    src = tmp_path / "rec.wav"
    sf.write(src, _int_audio(25_001, bits, seed=bits), SR, subtype=f"PCM_{bits}")
    dst = tmp_path / "a.flac"
    stored = store_audio(src, dst, channels=8, sample_rate=SR)
    info = sf.info(str(dst))
    assert (info.format, info.subtype, info.frames) == ("FLAC", f"PCM_{bits}", 25_001)
    assert (stored.bit_depth, stored.transcoded) == (bits, True)
    np.testing.assert_array_equal(sf.read(dst, dtype="int32")[0], sf.read(src, dtype="int32")[0])
    np.testing.assert_array_equal(sf.read(dst, dtype="float32")[0], sf.read(src, dtype="float32")[0])


def test_float_wav_is_stored_as_24_bit_and_clipping_is_counted(tmp_path):
    rng = np.random.default_rng(3)
    x = rng.normal(0, 0.05, (4_800, 8))
    x[10, 0], x[11, 1], x[12, 2], x[13, 3] = 1.0, 1.5, -1.0, -2.0  # four samples at or beyond full scale
    src = tmp_path / "rec.wav"
    sf.write(src, x, SR, subtype="FLOAT")
    stored = store_audio(src, tmp_path / "a.flac", channels=8, sample_rate=SR)
    assert (stored.subtype, stored.bit_depth) == ("PCM_24", 24)
    assert stored.clipped_fraction == pytest.approx(4 / x.size)
    y = sf.read(tmp_path / "a.flac", dtype="float64")[0]
    inside = np.abs(x) < 1.0
    np.testing.assert_allclose(y[inside], x[inside], atol=1.0 / 2**23)
    # clipped to full scale, not wrapped around
    assert y[10, 0] > 0.999 and y[11, 1] > 0.999 and y[12, 2] == -1.0 and y[13, 3] == -1.0


def test_clipped_fraction_of_integer_audio(tmp_path):
    x = _int_audio(10_000, 16, seed=5)
    x[:37, 2] = 32767 << 16  # positive full scale
    x[100:103, 5] = -32768 << 16  # negative full scale
    src = tmp_path / "rec.flac"
    sf.write(src, x, SR, subtype="PCM_16")
    stored = store_audio(src, tmp_path / "a.flac", channels=8, sample_rate=SR)
    assert stored.clipped_fraction == pytest.approx(40 / x.size)


def _check_store_fails(src: Path, tmp_path: Path, field: str, **kw) -> VibeactDataError:
    out = tmp_path / "out"
    with pytest.raises(VibeactDataError) as err:
        store_audio(src, out / "a.flac", channels=kw.get("channels", 8), sample_rate=kw.get("sample_rate", SR))
    assert str(src) in str(err.value) and err.value.file == str(src)
    assert err.value.field is not None and err.value.field.startswith(field)
    assert f"'{err.value.field}'" in str(err.value)
    assert not (out / "a.flac").exists()
    assert not out.exists() or _leftovers(out, set()) == []  # no temporary file left behind
    return err.value


def test_store_refuses_wrong_channel_count(tmp_path):
    src = tmp_path / "rec.flac"
    sf.write(src, _int_audio(4_800, 24, channels=6), SR, subtype="PCM_24")
    err = _check_store_fails(src, tmp_path, "audio.channels")
    assert "8" in err.expected and err.found == "6"


def test_store_refuses_other_sample_rate(tmp_path):
    src = tmp_path / "rec.flac"
    sf.write(src, _int_audio(4_410, 24), 44_100, subtype="PCM_24")
    err = _check_store_fails(src, tmp_path, "audio.sample_rate")
    assert "44100" in str(err) and "48000" in str(err)


def test_store_refuses_unsupported_sample_format(tmp_path):
    src = tmp_path / "rec.wav"
    sf.write(src, _int_audio(4_800, 24), SR, subtype="PCM_32")
    err = _check_store_fails(src, tmp_path, "audio.subtype")
    assert "PCM_32" in str(err)


def test_store_refuses_nan_in_float_wav(tmp_path):
    x = np.random.default_rng(0).normal(0, 0.05, (20_000, 8))
    x[12_345, 4] = np.nan
    src = tmp_path / "rec.wav"
    sf.write(src, x, SR, subtype="FLOAT")
    err = _check_store_fails(src, tmp_path, "audio")
    assert "NaN" in str(err) and "12345" in str(err)


def test_store_refuses_inf_in_float_wav(tmp_path):
    x = np.random.default_rng(0).normal(0, 0.05, (20_000, 8))
    x[777, 0] = np.inf
    src = tmp_path / "rec.wav"
    sf.write(src, x, SR, subtype="FLOAT")
    assert "777" in str(_check_store_fails(src, tmp_path, "audio"))


@pytest.mark.parametrize("fmt", ["flac", "wav"])
def test_store_refuses_truncated_file(tmp_path, fmt):
    src = tmp_path / f"rec.{fmt}"
    sf.write(src, _int_audio(48_000, 24), SR, subtype="PCM_24")
    data = src.read_bytes()
    src.write_bytes(data[: len(data) // 2])  # a WAV header still declares the full length
    err = _check_store_fails(src, tmp_path, "audio")
    assert "truncated" in str(err)


def test_store_refuses_unreadable_file(tmp_path):
    src = tmp_path / "rec.flac"
    src.write_bytes(b"not audio at all" * 100)
    _check_store_fails(src, tmp_path, "audio")


# ── reading: windows against numpy on a file we wrote ───────────────────────────────────────────────


@pytest.fixture
def two_episode_file(tmp_path):
    """One 24-bit file with two episodes back to back; episode 1 starts 0.5 s after episode 0."""
    x = _int_audio(72_000, 24, seed=9)
    rel = audio_file_path(0)
    (tmp_path / rel).parent.mkdir(parents=True)
    sf.write(tmp_path / rel, x, SR, subtype="PCM_24")
    samples = sf.read(tmp_path / rel, dtype="float32")[0]
    eps = [AudioEpisode(0, rel, 0.1, 0.6), AudioEpisode(1, rel, 0.61234, 1.4)]
    return tmp_path, eps, samples


def _numpy_window(samples: np.ndarray, ep: AudioEpisode, t: float) -> tuple[np.ndarray, np.ndarray]:
    end = round((ep.from_timestamp + t * ep.clock_scale) * SR)
    first = round(ep.from_timestamp * SR)
    idx = np.arange(end - N, end)
    pad = idx < first
    out = np.zeros((N, samples.shape[1]), np.float32)
    out[~pad] = samples[idx[~pad]]
    return out.T, pad


def test_window_matches_numpy_and_never_reads_before_the_episode(two_episode_file):
    root, eps, samples = two_episode_file
    reader = AudioReader(root, eps)
    for ep in eps:
        for t in [0.0, 0.0001, 0.05, 0.1999, 0.2, 0.2001, 0.37, 0.5]:
            audio, pad = reader.window(ep.episode_index, t)
            want, want_pad = _numpy_window(samples, ep, t)
            assert audio.dtype == np.float32 and audio.shape == (8, N) and pad.shape == (N,)
            np.testing.assert_array_equal(audio, want)
            np.testing.assert_array_equal(pad, want_pad)
            assert not audio[:, pad].any()  # episode 0's samples never leak into episode 1's window
    _, pad0 = reader.window(1, 0.0)
    assert pad0.all()
    _, pad_half = reader.window(1, 0.1)
    assert pad_half.sum() == N // 2


def test_window_other_duration_and_clock_scale(two_episode_file):
    root, eps, samples = two_episode_file
    ep = AudioEpisode(0, eps[0].file, 0.1, 0.6, clock_scale=1.0 + 500e-6)
    reader = AudioReader(root, [ep])
    audio, pad = reader.window(0, 0.4, duration=0.05)
    end = round((0.1 + 0.4 * (1 + 500e-6)) * SR)
    assert audio.shape == (8, 2_400) and not pad.any()
    np.testing.assert_array_equal(audio, samples[end - 2_400 : end].T)


def test_windows_batch_equals_single_windows(two_episode_file):
    root, eps, _ = two_episode_file
    reader = AudioReader(root, eps)
    rng = np.random.default_rng(1)
    ep_idx = np.array([0, 0, 0, 1, 1, 0, 1, 0, 1, 1])
    # overlapping (10 ms apart), touching, duplicated and far apart windows, in no particular order
    ts = np.array([0.30, 0.31, 0.32, 0.0, 0.05, 0.5, 0.05, 0.30, 0.7, 0.52])
    order = rng.permutation(len(ts))
    audio, pad = reader.windows(ep_idx[order], ts[order])
    assert audio.shape == (10, 8, N) and pad.shape == (10, N)
    for b, i in enumerate(order):
        a1, p1 = reader.window(int(ep_idx[i]), float(ts[i]))
        np.testing.assert_array_equal(audio[b], a1)
        np.testing.assert_array_equal(pad[b], p1)


def test_windows_shape_mismatch_and_unknown_episode(two_episode_file):
    root, eps, _ = two_episode_file
    reader = AudioReader(root, eps)
    with pytest.raises(ValueError):
        reader.windows([0, 1], [0.1])
    with pytest.raises(VibeactDataError, match="episode 7") as err:
        reader.window(7, 0.1)
    assert err.value.field == schema.AUDIO_KEY


def test_missing_audio_file_is_named(two_episode_file):
    root, eps, _ = two_episode_file
    reader = AudioReader(root, [AudioEpisode(0, audio_file_path(3), 0.1, 0.6)])
    with pytest.raises(VibeactDataError, match="audio file missing") as err:
        reader.window(0, 0.2)
    assert audio_file_path(3) in str(err.value)


def test_episode_audio_is_the_span(two_episode_file):
    root, eps, samples = two_episode_file
    reader = AudioReader(root, eps)
    got = reader.episode_audio(1)
    np.testing.assert_array_equal(got, samples[round(0.61234 * SR) : round(1.4 * SR)].T)


def test_cache_path_equals_seek_path(two_episode_file, tmp_path_factory):
    root, eps, _ = two_episode_file
    cache = tmp_path_factory.mktemp("decoded")
    seek = AudioReader(root, eps)
    cached = AudioReader(root, eps, cache_dir=cache)
    ep_idx = np.repeat([0, 1], 12)
    ts = np.tile(np.linspace(0.0, 0.5, 12), 2)
    a_seek, p_seek = seek.windows(ep_idx, ts)
    a_cache, p_cache = cached.windows(ep_idx, ts)
    np.testing.assert_array_equal(a_cache, a_seek)
    np.testing.assert_array_equal(p_cache, p_seek)
    assert len(list(cache.glob("*.npy"))) == 1  # one decode of the one file
    again = AudioReader(root, eps, cache_dir=cache)
    np.testing.assert_array_equal(again.windows(ep_idx, ts)[0], a_seek)
    assert len(list(cache.glob("*.npy"))) == 1 and not list(cache.glob(".*.tmp"))


def test_reader_survives_pickling_after_use(two_episode_file):
    root, eps, _ = two_episode_file
    reader = AudioReader(root, eps)
    first = reader.window(1, 0.3)[0]
    clone = pickle.loads(pickle.dumps(reader))  # as a DataLoader worker gets it
    np.testing.assert_array_equal(clone.window(1, 0.3)[0], first)
    reader.close()
    np.testing.assert_array_equal(reader.window(1, 0.3)[0], first)  # reopens after close


# ── reading: the ingested dataset ──────────────────────────────────────────────────────────────────


def _dataset_requests(ds) -> tuple[np.ndarray, np.ndarray]:
    """Every 5th frame of every episode plus each episode's last frame, as (episode, timestamp)."""
    eps, ts = [], []
    for e in range(ds.num_episodes):
        t = ds.columns([schema.TIMESTAMP_KEY], [e])[schema.TIMESTAMP_KEY]
        pick = sorted({*range(0, len(t), 5), len(t) - 1})
        eps.extend([e] * len(pick))
        ts.extend(float(t[k]) for k in pick)
    return np.asarray(eps), np.asarray(ts)


def test_dataset_cache_and_seek_agree(ingested, tmp_path):
    from vibeact.data.dataset import open_dataset

    seek = open_dataset(ingested.repo_id, ingested.root)
    cached = open_dataset(ingested.repo_id, ingested.root, audio_cache_dir=tmp_path / "cache")
    eps, ts = _dataset_requests(seek)
    assert len({ep.file for ep in seek.meta.audio_episodes}) == 2  # windows from two files in one batch
    a_seek, p_seek = seek.audio.windows(eps, ts)
    a_cache, p_cache = cached.audio.windows(eps, ts)
    np.testing.assert_array_equal(a_cache, a_seek)
    np.testing.assert_array_equal(p_cache, p_seek)
    assert len(list((tmp_path / "cache").glob("*.npy"))) == 2
    assert a_seek.any()  # not trivially equal


def test_dataset_windows_batch_equals_single_windows_across_files(ingested):
    from vibeact.data.dataset import open_dataset

    ds = open_dataset(ingested.repo_id, ingested.root)
    eps, ts = _dataset_requests(ds)
    order = np.random.default_rng(0).permutation(len(ts))
    audio, pad = ds.audio.windows(eps[order], ts[order])
    for b, i in enumerate(order):
        a1, p1 = ds.audio_window(int(eps[i]), float(ts[i]))
        np.testing.assert_array_equal(audio[b], a1)
        np.testing.assert_array_equal(pad[b], p1)
