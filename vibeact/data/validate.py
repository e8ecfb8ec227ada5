"""``vibeact validate``: a dataset's integrity, checked file by file without trusting any of them.

The frames are read straight from the parquet files (not through ``LeRobotDataset``, which would stop at the
first inconsistency), then compared with LeRobot's episode table, ``meta/vibeact.json``, the audio files and
the history. Every finding names the file, the episode and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import soundfile as sf

from vibeact import schema
from vibeact.errors import VibeactDataError

#: LeRobot's bookkeeping columns (the rest is the episode's content).
LEROBOT_INDEX_COLUMNS = (schema.INDEX_KEY, schema.EPISODE_INDEX_KEY, "task_index")
_BLOCK_FRAMES = 480_000


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset."""

    file: str
    message: str
    episode: int | None = None
    field: str | None = None

    def __str__(self) -> str:
        where = [self.file] if self.file else []  # an error of another module names its file itself
        if self.episode is not None:
            where.append(f"episode {self.episode}")
        if self.field is not None:
            where.append(f"field '{self.field}'")
        return ": ".join([*where, self.message])


@dataclass
class ValidationReport:
    """What :func:`validate_dataset` checked and found."""

    root: Path
    episodes: int = 0
    frames: int = 0
    audio_files: int = 0
    audio_seconds: float = 0.0
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, file: str | Path, message: str, episode: int | None = None, field: str | None = None) -> None:
        self.problems.append(Problem(str(file), message, episode, field))

    def table(self) -> str:
        head = (f"{self.root}: {self.episodes} episodes, {self.frames} frames, {self.audio_files} audio files "
                f"({self.audio_seconds:.1f} s)")
        if self.ok:
            return head + ": ok"
        return "\n".join([f"{head}: {len(self.problems)} problem(s)", *(f"  {p}" for p in self.problems)])


def read_frames(root: str | Path):
    """Every data parquet file of a dataset as one pyarrow table, in file order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise VibeactDataError("no parquet files", file=Path(root) / "data", field="data",
                               expected="data/chunk-*/file-*.parquet")
    tables = []
    for f in files:
        try:
            tables.append(pq.read_table(f))
        except (OSError, pa.ArrowException) as exc:
            raise VibeactDataError(f"unreadable parquet ({exc})", file=f, field="data") from exc
    return pa.concat_tables(tables, promote_options="default")


def episode_rows(frames) -> dict[int, np.ndarray]:
    """Row indices of every episode in a frames table."""
    ep = frames.column(schema.EPISODE_INDEX_KEY).to_numpy()
    order = np.argsort(ep, kind="stable")
    values, starts = np.unique(ep[order], return_index=True)
    return {int(v): rows for v, rows in zip(values, np.split(order, starts[1:]), strict=True)}


def _episode_table(root: Path) -> list[dict]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    cols = ["episode_index", "length", "dataset_from_index", "dataset_to_index"]
    return pa.concat_tables([pq.read_table(f, columns=cols) for f in files]).to_pylist() if files else []


def _decode_frames(path: Path) -> int:
    """Decode a whole audio file; the number of frames read (raises on a corrupt file)."""
    n = 0
    with sf.SoundFile(str(path)) as f:
        for block in f.blocks(_BLOCK_FRAMES, dtype="int32"):
            n += len(block)
    return n


def validate_dataset(root: str | Path) -> ValidationReport:
    """Check a vibeact dataset at ``root`` and return every problem found (none: the dataset is whole).

    Checked: LeRobot's ``meta/info.json`` and episode table against the parquet frames (episode indices,
    lengths, global index ranges, timestamps at the dataset fps); ``meta/vibeact.json`` against them (one audio
    span per episode, sessions naming existing episodes); every audio file present, fully decodable, of the
    declared sample rate and channel count; every span inside its file and long enough for its episode's
    frames; the label provenance (label columns only with a ``label`` entry in the history and the other way
    round, content versions following the history).
    """
    import json

    from vibeact.data.meta import VibeactMeta

    root = Path(root)
    report = ValidationReport(root=root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        report.add(info_path, "missing: not a LeRobot dataset root", field="meta/info.json")
        return report
    info = json.loads(info_path.read_text())
    fps = int(info.get("fps", schema.DATASET_FPS))
    features = info.get("features", {})
    try:
        meta = VibeactMeta.load(root)
    except VibeactDataError as exc:
        report.problems.append(Problem("", str(exc)))
        meta = None
    try:
        frames = read_frames(root)
    except VibeactDataError as exc:
        report.problems.append(Problem("", str(exc)))
        return report
    rows = episode_rows(frames)
    report.episodes, report.frames = len(rows), frames.num_rows
    _check_frames(report, root, frames, rows, fps, info)
    if meta is not None:
        _check_audio(report, root, meta, frames, rows)
        _check_provenance(report, root, meta, features, rows)
    return report


def _check_frames(report: ValidationReport, root: Path, frames, rows: dict[int, np.ndarray], fps: int,
                  info: dict) -> None:
    data = root / "data"
    if sorted(rows) != list(range(len(rows))):
        report.add(data, f"episode indices are not 0..{len(rows) - 1}: {sorted(rows)[:10]}",
                   field=schema.EPISODE_INDEX_KEY)
    index = frames.column(schema.INDEX_KEY).to_numpy()
    ts = frames.column(schema.TIMESTAMP_KEY).to_numpy().astype(np.float64)
    fi = frames.column(schema.FRAME_INDEX_KEY).to_numpy()
    for e, r in rows.items():
        if not np.array_equal(fi[r], np.arange(len(r))):
            report.add(data, "frame indices are not 0..length-1 in order", e, schema.FRAME_INDEX_KEY)
        elif not np.allclose(ts[r], np.arange(len(r)) / fps, atol=0.5 / fps):
            report.add(data, f"timestamps are not frame_index / {fps} fps", e, schema.TIMESTAMP_KEY)
    if int(info.get("total_episodes", -1)) != len(rows):
        report.add(root / "meta" / "info.json", f"total_episodes {info.get('total_episodes')} but the parquet "
                   f"files hold {len(rows)} episodes", field="total_episodes")
    if int(info.get("total_frames", -1)) != frames.num_rows:
        report.add(root / "meta" / "info.json", f"total_frames {info.get('total_frames')} but the parquet files "
                   f"hold {frames.num_rows} frames", field="total_frames")
    table = root / "meta" / "episodes"
    listed = {int(r["episode_index"]): r for r in _episode_table(root)}
    for e in sorted(set(rows) - set(listed)):
        report.add(table, "in the parquet frames but not in the episode table", e, "episode_index")
    for e in sorted(set(listed) - set(rows)):
        report.add(table, "in the episode table but has no frames", e, "episode_index")
    for e in sorted(set(rows) & set(listed)):
        r, row = rows[e], listed[e]
        if int(row["length"]) != len(r):
            report.add(table, f"length {row['length']} but {len(r)} frames", e, "length")
        span = (int(row["dataset_from_index"]), int(row["dataset_to_index"]))
        if (int(index[r].min()), int(index[r].max()) + 1) != span:
            report.add(table, f"index range {span} but the frames have {index[r].min()}..{index[r].max()}", e,
                       "dataset_from_index")


def _check_audio(report: ValidationReport, root: Path, meta, frames, rows: dict[int, np.ndarray]) -> None:
    meta_file = root / schema.VIBEACT_META_PATH
    audio = meta.audio
    rate = int(audio.get("sample_rate", schema.AUDIO_SAMPLE_RATE))
    channels = int(audio.get("channels", schema.NUM_MICROPHONES))
    spans = {}
    for ep in meta.audio_episodes:
        if ep.episode_index in spans:
            report.add(meta_file, "two audio spans", ep.episode_index, "audio_episodes")
        spans[ep.episode_index] = ep
    for e in sorted(set(rows) - set(spans)):
        report.add(meta_file, "no audio span for this episode", e, "audio_episodes")
    for e in sorted(set(spans) - set(rows)):
        report.add(meta_file, "audio span of an episode the parquet files do not hold", e, "audio_episodes")
    durations: dict[str, float | None] = {}
    for rel in sorted({ep.file for ep in spans.values()}):
        path = root / rel
        durations[rel] = None
        if not path.is_file():
            report.add(path, "audio file missing", field=schema.AUDIO_KEY)
            continue
        try:
            head = sf.info(str(path))
            n = _decode_frames(path)
        except (sf.LibsndfileError, RuntimeError) as exc:
            report.add(path, f"audio file not decodable ({exc})", field=schema.AUDIO_KEY)
            continue
        if head.samplerate != rate or head.channels != channels:
            report.add(path, f"{head.samplerate} Hz x {head.channels} channels, meta/vibeact.json declares "
                       f"{rate} Hz x {channels}", field=schema.AUDIO_KEY)
        if n < head.frames:
            report.add(path, f"truncated: {n} of {head.frames} frames decode", field=schema.AUDIO_KEY)
        durations[rel] = n / head.samplerate
        report.audio_files += 1
        report.audio_seconds += n / head.samplerate
    ts = frames.column(schema.TIMESTAMP_KEY).to_numpy().astype(np.float64)
    tol = 1.0 / rate
    for e, ep in sorted(spans.items()):
        length = durations.get(ep.file)
        if not 0.0 <= ep.from_timestamp < ep.to_timestamp:
            report.add(meta_file, f"audio span [{ep.from_timestamp}, {ep.to_timestamp}] is empty or negative", e,
                       f"audio/{schema.AUDIO_KEY}/from_timestamp")
            continue
        if length is not None and ep.to_timestamp > length + tol:
            report.add(meta_file, f"audio span ends at {ep.to_timestamp:.4f} s, after the end of {ep.file} "
                       f"({length:.4f} s)", e, f"audio/{schema.AUDIO_KEY}/to_timestamp")
        if e in rows:
            last = ep.from_timestamp + float(ts[rows[e]].max()) * ep.clock_scale
            if last > ep.to_timestamp + tol:
                report.add(meta_file, f"the episode's last frame is at audio time {last:.4f} s, after its span's "
                           f"end {ep.to_timestamp:.4f} s", e, f"audio/{schema.AUDIO_KEY}/to_timestamp")
    for s in meta.sessions:
        for e in s.get("episodes", []):
            if e not in rows:
                report.add(meta_file, f"session {s.get('session_id')!r} lists an episode the dataset does not hold",
                           e, "sessions")


def _check_provenance(report: ValidationReport, root: Path, meta, features: dict,
                      rows: dict[int, np.ndarray]) -> None:
    meta_file = root / schema.VIBEACT_META_PATH
    history = meta.history
    if not history:
        report.add(meta_file, "empty history: no operation made this dataset", field="history")
        return
    versions = [tuple(int(x) for x in str(h.get("content_version", "0.0")).split(".")) for h in history]
    if any(b < a for a, b in zip(versions, versions[1:], strict=False)):
        report.add(meta_file, "content versions go backwards in the history", field="history")
    if str(history[-1].get("content_version")) != meta.content_version:
        report.add(meta_file, f"content version {meta.content_version} but the last history entry "
                   f"({history[-1].get('op')}) made {history[-1].get('content_version')}", field="content_version")
    labelled = [k for k in schema.LABEL_KEYS if k in features]
    label_ops = [h for h in history if h.get("op") == "label"]
    if labelled and not label_ops:
        report.add(meta_file, f"label columns {labelled} but no 'label' entry in the history (where do they come "
                   "from?)", field="history")
    if label_ops and len(labelled) != len(schema.LABEL_KEYS):
        missing = [k for k in schema.LABEL_KEYS if k not in features]
        report.add(root / "meta" / "info.json", f"the history has a 'label' entry but label columns {missing} are "
                   "missing (removed by another tool?)", field="features")
    for h in label_ops:
        params = h.get("params", {})
        for key in ("tactile", "replay", "clone_model_sha256"):
            if key not in params:
                report.add(meta_file, f"'label' entry of content version {h.get('content_version')} does not record "
                           f"its {key}", field=f"history.params.{key}")


__all__ = ["Problem", "ValidationReport", "episode_rows", "read_frames", "validate_dataset"]
