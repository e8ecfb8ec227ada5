"""Lossless fingertip audio beside a LeRobot dataset: storing recordings and reading windows.

Layout (named after the upstream LeRobot audio work so a native audio feature can take it over)::

    audio/observation.audio.fingertips/chunk-000/file-000.flac   one file per recording session
    meta/vibeact.json                                             sample rate, channels, codec, bit depth,
                                                                  and per episode: file, from/to_timestamp

An episode is the span ``[from_timestamp, to_timestamp]`` (seconds on the audio file's clock) of a file.
Frame ``t`` (LeRobot ``timestamp``, robot clock) of the episode sits at audio time
``from_timestamp + t * clock_scale``; ``clock_scale`` (1 + drift) is 1 unless the session declared a drift.
The window of a frame is the ``duration`` seconds that end there. Samples before the episode's start are
never taken from the file (they may belong to another episode): they are zeros, flagged in the pad mask.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import struct
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from vibeact import schema
from vibeact.errors import VibeactDataError

_CACHE_LAYOUT = "channel-major-v1"  # part of the cache key: a layout change never reads an old cache
_BLOCK_FRAMES = 480_000  # 10 s at 48 kHz: bounds memory while scanning a long session


@dataclass(frozen=True)
class AudioEpisode:
    """Where one episode's audio lives."""

    episode_index: int
    file: str  # path relative to the dataset root
    from_timestamp: float
    to_timestamp: float
    clock_scale: float = 1.0

    def to_json(self) -> dict:
        k = schema.AUDIO_KEY
        return {
            "episode_index": self.episode_index,
            f"audio/{k}/path": self.file,
            f"audio/{k}/from_timestamp": self.from_timestamp,
            f"audio/{k}/to_timestamp": self.to_timestamp,
            f"audio/{k}/clock_scale": self.clock_scale,
        }

    @classmethod
    def from_json(cls, row: dict) -> AudioEpisode:
        k = schema.AUDIO_KEY
        return cls(
            episode_index=int(row["episode_index"]),
            file=str(row[f"audio/{k}/path"]),
            from_timestamp=float(row[f"audio/{k}/from_timestamp"]),
            to_timestamp=float(row[f"audio/{k}/to_timestamp"]),
            clock_scale=float(row.get(f"audio/{k}/clock_scale", 1.0)),
        )


def audio_file_path(file_index: int) -> str:
    """Relative path of the ``file_index``-th audio file of a dataset."""
    return schema.AUDIO_PATH_TEMPLATE.format(
        audio_key=schema.AUDIO_KEY,
        chunk_index=file_index // schema.AUDIO_FILES_PER_CHUNK,
        file_index=file_index % schema.AUDIO_FILES_PER_CHUNK,
    )


# ── storing ────────────────────────────────────────────────────────────────────────────────────────


@dataclass(frozen=True)
class StoredAudio:
    """What storing a recording found."""

    frames: int
    sample_rate: int
    channels: int
    subtype: str
    bit_depth: int
    clipped_fraction: float
    transcoded: bool

    def to_json(self) -> dict:
        return asdict(self)


def _wav_declared_frames(path: Path, info: sf._SoundFileInfo) -> int | None:
    """Frames the WAV header declares (libsndfile silently shortens a truncated file to what is there)."""
    with open(path, "rb") as fh:
        head = fh.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return None
        block_align = None
        while True:
            chunk = fh.read(8)
            if len(chunk) < 8:
                return None
            cid, size = chunk[:4], struct.unpack("<I", chunk[4:])[0]
            if cid == b"fmt ":
                fmt = fh.read(size + (size & 1))
                block_align = struct.unpack("<H", fmt[12:14])[0]
                continue
            if cid == b"data":
                return size // block_align if block_align else None
            fh.seek(size + (size & 1), os.SEEK_CUR)


def _clip_limits(subtype: str) -> tuple[float, float]:
    """Full-scale limits of blocks as read: left-aligned int32 for PCM, [-1, 1] for float files."""
    bits = schema.AUDIO_SUBTYPES.get(subtype)
    if bits is None:
        return -1.0, 1.0
    return -(2**31), (2 ** (bits - 1) - 1) << (32 - bits)


def store_audio(src: str | Path, dst: str | Path, *, channels: int, sample_rate: int) -> StoredAudio:
    """Check a recorded audio file and store it losslessly as FLAC at ``dst``.

    A FLAC recording of 16 or 24 bits is copied byte for byte after it has been decoded once (that
    finds truncation and clipping); a WAV of 16 or 24 bits is transcoded keeping its bit depth. Float
    WAVs are checked for NaN and inf and stored as 24-bit (FLAC holds no floats). The file is written to
    a temporary name and moved into place, so ``dst`` is either whole or absent.
    """
    src, dst = Path(src), Path(dst)
    try:
        info = sf.info(str(src))
    except (sf.LibsndfileError, RuntimeError) as exc:
        raise VibeactDataError(f"cannot open audio: {exc}", file=src, field="audio") from exc
    if info.channels != channels:
        raise VibeactDataError(
            "wrong channel count", file=src, field="audio.channels",
            expected=f"{channels} ({', '.join(schema.MICROPHONES)})", found=str(info.channels),
        )
    if info.samplerate != sample_rate:
        raise VibeactDataError(
            "sample rate other than declared", file=src, field="audio.sample_rate",
            expected=f"{sample_rate} Hz", found=f"{info.samplerate} Hz",
        )
    is_float = info.subtype in ("FLOAT", "DOUBLE")
    if not is_float and info.subtype not in schema.AUDIO_SUBTYPES:
        raise VibeactDataError(
            "unsupported sample format", file=src, field="audio.subtype",
            expected=f"one of {sorted(schema.AUDIO_SUBTYPES)} or FLOAT", found=info.subtype,
        )
    declared = info.frames
    if info.format == "WAV":
        declared = _wav_declared_frames(src, info) or declared
    out_subtype = "PCM_24" if is_float else info.subtype
    copy_bytes = info.format == "FLAC" and not is_float
    lo, hi = _clip_limits(info.subtype)

    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    n_read = n_clipped = 0
    try:
        writer = None if copy_bytes else sf.SoundFile(
            str(tmp), "w", samplerate=sample_rate, channels=channels, format="FLAC", subtype=out_subtype
        )
        try:
            with sf.SoundFile(str(src)) as f:
                # integer PCM is read as left-aligned int32: exact, and cheaper to check and re-encode
                for block in f.blocks(_BLOCK_FRAMES, dtype="float64" if is_float else "int32"):
                    if is_float and not np.isfinite(block).all():
                        bad = int(np.flatnonzero(~np.isfinite(block).all(axis=1))[0]) + n_read
                        raise VibeactDataError(
                            "NaN or inf in audio", file=src, field=f"audio sample {bad}",
                            expected="finite samples",
                        )
                    n_clipped += int(np.count_nonzero((block <= lo) | (block >= hi)))
                    if writer is not None:
                        writer.write(np.clip(block, -1.0, 1.0) if is_float else block)
                    n_read += len(block)
        finally:
            if writer is not None:
                writer.close()
        if n_read < declared:
            raise VibeactDataError(
                "truncated audio file", file=src, field="audio.frames",
                expected=f"{declared} frames (header)", found=f"{n_read} frames",
            )
        if copy_bytes:
            shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except (sf.LibsndfileError, RuntimeError) as exc:
        raise VibeactDataError(
            f"truncated or corrupt audio file ({exc})", file=src, field="audio",
            expected=f"{declared} decodable frames", found=f"decoding failed after {n_read}",
        ) from exc
    finally:
        tmp.unlink(missing_ok=True)
    return StoredAudio(
        frames=n_read,
        sample_rate=sample_rate,
        channels=channels,
        subtype=out_subtype,
        bit_depth=schema.AUDIO_SUBTYPES[out_subtype],
        clipped_fraction=n_clipped / max(1, n_read * channels),
        transcoded=not copy_bytes,
    )


# ── reading ────────────────────────────────────────────────────────────────────────────────────────


class AudioReader:
    """Reads audio windows of a dataset's episodes.

    Parameters
    ----------
    root
        Dataset root.
    episodes
        Audio location of every episode (from ``meta/vibeact.json``).
    sample_rate, channels
        Stream layout.
    cache_dir
        When given, each file is decoded once into a float32 ``.npy`` there and read through a memory
        map afterwards (for training: many random windows per second). Without it every read seeks in
        the FLAC file and decodes only the frames it needs.
    span_tolerance
        Samples a read may reach past the end of a file, read as zeros: ingest accepts audio that ends up
        to one dataset frame before the robot log does. Further out is an error (a span outside the file).

    A file that is missing, unreadable, truncated or corrupt, or a span outside its file, raises
    :class:`~vibeact.errors.VibeactDataError` naming the file, the episode and the field, never a
    libsndfile error; :meth:`check` finds all but mid-file corruption up front, at one seek per file.

    Safe to pass to DataLoader workers: open files are per process and reopened after a fork.
    """

    def __init__(
        self,
        root: str | Path,
        episodes: Sequence[AudioEpisode],
        *,
        sample_rate: int = schema.AUDIO_SAMPLE_RATE,
        channels: int = schema.NUM_MICROPHONES,
        cache_dir: str | Path | None = None,
        span_tolerance: int | None = None,
    ) -> None:
        self.root = Path(root)
        self.episodes = {ep.episode_index: ep for ep in episodes}
        self.sample_rate = sample_rate
        self.channels = channels
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.span_tolerance = (round(sample_rate / schema.DATASET_FPS) + 1 if span_tolerance is None
                               else int(span_tolerance))
        self._handles: dict[str, object] = {}
        self._pid = os.getpid()
        self._lock = threading.Lock()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_handles"] = {}
        state["_lock"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    # -- geometry --

    def window_bounds(self, episode_index: int, timestamp: float, duration: float) -> tuple[int, int, int]:
        """``(start, end, first_valid)`` sample indices in the episode's file for a window."""
        ep = self._episode(episode_index)
        n = round(duration * self.sample_rate)
        end = round((ep.from_timestamp + timestamp * ep.clock_scale) * self.sample_rate)
        first_valid = round(ep.from_timestamp * self.sample_rate)
        return end - n, end, first_valid

    def _episode(self, episode_index: int) -> AudioEpisode:
        try:
            return self.episodes[int(episode_index)]
        except KeyError:
            raise VibeactDataError(
                "no audio for this episode", file=self.root / schema.VIBEACT_META_PATH,
                episode=int(episode_index), field=schema.AUDIO_KEY,
            ) from None

    # -- checks --

    def _bad_file(self, path: Path, episode: int, exc: BaseException, at: int) -> VibeactDataError:
        return VibeactDataError(
            f"truncated or corrupt audio file: cannot decode sample {at} ({at / self.sample_rate:.3f} s): "
            f"{' '.join(str(exc).split())}", file=path, episode=episode, field=schema.AUDIO_KEY,
        )

    def _outside(self, path: Path, episode: int, frames: int, what: str, found: float) -> VibeactDataError:
        return VibeactDataError(
            "audio span outside the file", file=path, episode=episode,
            field=f"audio/{schema.AUDIO_KEY}/{what}",
            expected=f"within 0..{frames / self.sample_rate:.3f} s (the file's length)", found=f"{found:.3f} s",
        )

    def _probe(self, path: Path, sample: int) -> BaseException | None:
        """Decode one sample at ``sample`` (a truncated file fails here); the error, or None."""
        try:
            with sf.SoundFile(str(path)) as f:
                f.seek(sample)
                got = len(f.read(1, dtype="float32", always_2d=True))
        except (sf.LibsndfileError, RuntimeError) as exc:
            return exc
        return None if got == 1 else EOFError(f"no sample {sample}: the file ends earlier")

    def check(self) -> None:
        """Open every file once and check every episode's span against it (see the class docstring)."""
        by_file: dict[str, list[AudioEpisode]] = {}
        for ep in sorted(self.episodes.values(), key=lambda e: e.episode_index):
            by_file.setdefault(ep.file, []).append(ep)
        for rel, eps in by_file.items():
            path = self.root / rel
            first = eps[0].episode_index
            if not path.exists():
                raise VibeactDataError("audio file missing", file=path, episode=first, field=schema.AUDIO_KEY)
            try:
                info = sf.info(str(path))
            except (sf.LibsndfileError, RuntimeError) as exc:
                raise self._bad_file(path, first, exc, 0) from exc
            if (info.channels, info.samplerate) != (self.channels, self.sample_rate):
                raise VibeactDataError(
                    "audio layout differs from the dataset's", file=path, episode=first, field=schema.AUDIO_KEY,
                    expected=f"{self.channels} ch × {self.sample_rate} Hz",
                    found=f"{info.channels} ch × {info.samplerate} Hz",
                )
            ends = {}
            for ep in eps:
                if ep.from_timestamp < 0:
                    raise self._outside(path, ep.episode_index, info.frames, "from_timestamp", ep.from_timestamp)
                end = round(ep.to_timestamp * self.sample_rate)
                if end > info.frames + self.span_tolerance:
                    raise self._outside(path, ep.episode_index, info.frames, "to_timestamp", ep.to_timestamp)
                ends[ep.episode_index] = max(0, min(end, info.frames) - 1)
            if self._probe(path, max(ends.values())) is None:
                continue
            for e, end in ends.items():  # name the first episode that reaches into the damage
                exc = self._probe(path, end)
                if exc is not None:
                    raise self._bad_file(path, e, exc, end) from exc

    # -- sources --

    def _source(self, rel: str):
        """An open SoundFile, or a memory-mapped channel-major (channels, frames) array when caching."""
        if os.getpid() != self._pid:  # forked worker: never share libsndfile handles across processes
            self._handles, self._pid = {}, os.getpid()
        src = self._handles.get(rel)
        if src is None:
            path = self.root / rel
            if not path.exists():
                raise VibeactDataError("audio file missing", file=path, field=schema.AUDIO_KEY)
            src = self._decoded(path) if self.cache_dir is not None else sf.SoundFile(str(path))
            self._handles[rel] = src
        return src

    def _decoded(self, path: Path) -> np.ndarray:
        """Decode a file once into the cache, channel-major so a window is one contiguous run per channel."""
        st = path.stat()
        key = f"{_CACHE_LAYOUT}|{path.resolve()}|{st.st_size}|{st.st_mtime_ns}"
        cached = self.cache_dir / f"{hashlib.sha1(key.encode()).hexdigest()[:20]}.npy"
        if not cached.exists():
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            data = sf.read(str(path), dtype="float32", always_2d=True)[0]
            if len(data) < sf.info(str(path)).frames:
                raise EOFError(f"decoded {len(data)} of {sf.info(str(path)).frames} samples")
            tmp = cached.with_name(f".{cached.name}.{os.getpid()}.tmp")
            with open(tmp, "wb") as fh:
                np.save(fh, np.ascontiguousarray(data.T))
            os.replace(tmp, cached)
        return np.load(cached, mmap_mode="r")

    def _read_into(self, rel: str, start: int, out: np.ndarray, episode: int) -> None:
        """Fill ``out`` (channels, n) with samples ``[start, start + n)`` of a file (for ``episode``, named in
        errors); up to ``span_tolerance`` samples past its end are zeros."""
        try:
            self._read_span(rel, start, out, episode)
        except (sf.LibsndfileError, RuntimeError, EOFError) as exc:
            raise self._bad_file(self.root / rel, episode, exc, max(start, 0)) from exc

    def _read_span(self, rel: str, start: int, out: np.ndarray, episode: int) -> None:
        n = out.shape[1]
        src = self._source(rel)
        total = src.shape[1] if isinstance(src, np.ndarray) else src.frames
        if start < 0 or start + n > total + self.span_tolerance:
            what, at = ("from_timestamp", start) if start < 0 else ("to_timestamp", start + n)
            raise self._outside(self.root / rel, episode, total, what, at / self.sample_rate)
        a, b = max(start, 0), min(start + n, total)
        if a > start:
            out[:, : min(a - start, n)] = 0.0
        if b < start + n:
            out[:, max(b - start, 0):] = 0.0
        if b <= a:
            return
        if isinstance(src, np.ndarray):
            out[:, a - start : b - start] = src[:, a:b]
        else:
            with self._lock:
                src.seek(a)
                got = src.read(b - a, dtype="float32", always_2d=True)
            if len(got) < b - a:
                raise EOFError(f"samples {a}..{b} requested, the file ends at {a + len(got)}")
            out[:, a - start : b - start] = got.T

    # -- public reads --

    def window(
        self, episode_index: int, timestamp: float, duration: float = schema.AUDIO_WINDOW_S
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ``duration`` seconds of audio ending at ``timestamp``: float32 ``(channels, n)`` and a bool
        pad mask ``(n,)`` that is True where the window reaches before the episode's start."""
        audio, pad = self.windows([episode_index], [timestamp], duration)
        return audio[0], pad[0]

    def windows(
        self,
        episode_indices: Sequence[int] | np.ndarray,
        timestamps: Sequence[float] | np.ndarray,
        duration: float = schema.AUDIO_WINDOW_S,
        *,
        out: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Many windows at once: ``(B, channels, n)`` float32 and ``(B, n)`` pad masks.

        ``out`` may be a reused ``(B, channels, n)`` float32 buffer. Reading by seeking, windows of the same
        file whose spans touch or overlap are served by one read, so all the frames of an episode cost one
        decode of that episode; from the decoded cache every window is copied straight from the map.
        """
        episode_indices = np.asarray(episode_indices, dtype=np.int64).reshape(-1)
        timestamps = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        if episode_indices.shape != timestamps.shape:
            raise ValueError("episode_indices and timestamps must have the same length")
        n = round(duration * self.sample_rate)
        batch = len(timestamps)
        shape = (batch, self.channels, n)
        if out is None:
            audio = np.empty(shape, dtype=np.float32)
        elif out.shape != shape or out.dtype != np.float32:
            raise ValueError(f"out: expected a float32 array of shape {shape}, got {out.dtype} {out.shape}")
        else:
            audio = out
        pad = np.zeros((batch, n), dtype=bool)
        requests = []
        for i, (ep_idx, ts) in enumerate(zip(episode_indices, timestamps, strict=True)):
            start, end, first_valid = self.window_bounds(int(ep_idx), float(ts), duration)
            lead = min(max(first_valid - start, 0), n)
            pad[i, :lead] = True
            audio[i, :, :lead] = 0.0
            requests.append((self._episode(int(ep_idx)).file, start + lead, end, i, lead))
        if self.cache_dir is not None:
            for rel, s, _, i, lead in requests:
                self._read_into(rel, s, audio[i, :, lead:], int(episode_indices[i]))
            return audio, pad
        requests.sort()
        j = 0
        while j < len(requests):
            rel, span_start, span_end = requests[j][0], requests[j][1], requests[j][2]
            k = j + 1
            while k < len(requests) and requests[k][0] == rel and requests[k][1] <= span_end:
                span_end = max(span_end, requests[k][2])
                k += 1
            span = np.empty((self.channels, max(span_end - span_start, 0)), dtype=np.float32)
            self._read_into(rel, span_start, span, int(episode_indices[requests[j][3]]))
            for _, s, e, i, lead in requests[j:k]:
                audio[i, :, lead:] = span[:, s - span_start : e - span_start]
            j = k
        return audio, pad

    def episode_audio(self, episode_index: int) -> np.ndarray:
        """All audio of one episode, ``(channels, frames)`` float32 (for viewing and export)."""
        ep = self._episode(episode_index)
        a = round(ep.from_timestamp * self.sample_rate)
        b = round(ep.to_timestamp * self.sample_rate)
        out = np.empty((self.channels, max(b - a, 0)), dtype=np.float32)
        self._read_into(ep.file, a, out, ep.episode_index)
        return out

    def close(self) -> None:
        for src in self._handles.values():
            if isinstance(src, sf.SoundFile):
                src.close()
        self._handles = {}
