"""Opening vibeact datasets: a stock ``LeRobotDataset`` plus the fingertip audio and our metadata."""

from __future__ import annotations

import json
import re
from functools import cached_property
from pathlib import Path

import numpy as np

from vibeact import schema
from vibeact.audio.storage import AudioReader
from vibeact.data.meta import VibeactMeta, bump_minor
from vibeact.errors import VibeactDataError


class VibeactDataset:
    """A vibeact dataset: frames through LeRobot, audio windows through :class:`AudioReader`.

    Parameters
    ----------
    lerobot
        The opened ``LeRobotDataset``.
    audio_cache_dir
        Decoded-audio cache for training (see :class:`AudioReader`); ``None`` reads by seeking.
    """

    def __init__(self, lerobot, *, audio_cache_dir: str | Path | None = None) -> None:
        self.lerobot = lerobot
        self.root = Path(lerobot.root)
        self.meta = VibeactMeta.load(self.root)
        audio = self.meta.audio
        self.audio = AudioReader(
            self.root,
            self.meta.audio_episodes,
            sample_rate=int(audio.get("sample_rate", schema.AUDIO_SAMPLE_RATE)),
            channels=int(audio.get("channels", schema.NUM_MICROPHONES)),
            cache_dir=audio_cache_dir,
            span_tolerance=round(int(audio.get("sample_rate", schema.AUDIO_SAMPLE_RATE)) / lerobot.meta.fps) + 1,
        )
        if len(self.meta.audio_episodes) != lerobot.meta.total_episodes:
            raise VibeactDataError(
                "audio episodes do not match the dataset's", file=self.root / schema.VIBEACT_META_PATH,
                field="audio_episodes", expected=str(lerobot.meta.total_episodes),
                found=str(len(self.meta.audio_episodes)),
            )
        self.audio.check()  # a missing, truncated or too short audio file is named now, not mid-training

    # -- facts --

    @property
    def repo_id(self) -> str:
        return self.lerobot.repo_id

    @property
    def fps(self) -> int:
        return int(self.lerobot.meta.fps)

    @property
    def features(self) -> dict[str, dict]:
        return self.lerobot.meta.features

    @property
    def num_episodes(self) -> int:
        return int(self.lerobot.meta.total_episodes)

    @property
    def num_frames(self) -> int:
        return int(self.lerobot.meta.total_frames)

    @property
    def objects(self) -> tuple[str, ...]:
        return schema.objects_of(self.features)

    @property
    def has_labels(self) -> bool:
        return all(k in self.features for k in schema.LABEL_KEYS)

    @cached_property
    def episode_bounds(self) -> np.ndarray:
        """``(episodes, 2)`` global frame index range ``[from, to)`` of every episode."""
        eps = self.lerobot.meta.episodes
        return np.stack([np.asarray(eps["dataset_from_index"]), np.asarray(eps["dataset_to_index"])], axis=1)

    def episode_tasks(self) -> list[str]:
        """The task text of every episode."""
        eps = self.lerobot.meta.episodes
        return [list(t)[0] for t in eps["tasks"]]

    def columns(self, keys: list[str] | tuple[str, ...], episodes: list[int] | None = None) -> dict:
        """Frame columns as numpy arrays ``(frames, dim)`` (all episodes, or the given ones in order)."""
        hf = self.lerobot.hf_dataset
        for key in keys:
            if key not in hf.column_names:
                raise VibeactDataError("no such column", file=self.root, field=key,
                                       expected=f"one of {hf.column_names}")
        if episodes is None:
            ranges = [(0, len(hf))]
        else:
            ranges = [tuple(int(x) for x in self.episode_bounds[e]) for e in episodes]
        out = {k: _numeric_column(hf, k, ranges) for k in keys}
        slow = [k for k, v in out.items() if v is None]
        if slow:
            table = hf.with_format("numpy", columns=slow)
            parts = [table[a:b] for a, b in ranges]
            out.update({k: np.concatenate([p[k] for p in parts]) if parts else np.zeros((0,)) for k in slow})
        return out

    def episode_columns(self, episode: int) -> dict[str, np.ndarray]:
        """Every parquet feature of one episode (LeRobot's own index columns excluded)."""
        keys = [k for k in self.features if k not in (schema.TIMESTAMP_KEY, schema.FRAME_INDEX_KEY,
                                                      schema.EPISODE_INDEX_KEY, schema.INDEX_KEY,
                                                      "task_index")]
        cols = self.columns(keys, [episode])
        return {k: v.reshape(len(v), -1) for k, v in cols.items()}

    def next_version_root(self, out: str | Path | None = None) -> Path:
        """``out``, or by default ``<root>_v<next content version>`` beside this dataset (where a job that
        makes a new version of it, such as labelling, writes)."""
        if out is not None:
            return Path(out)
        return self.root.with_name(f"{self.root.name}_v{bump_minor(self.meta.content_version)}")

    def audio_window(self, episode: int, timestamp: float, duration: float = schema.AUDIO_WINDOW_S):
        """See :meth:`AudioReader.window`."""
        return self.audio.window(episode, timestamp, duration)

    def __repr__(self) -> str:
        return (f"VibeactDataset(repo_id={self.repo_id!r}, root='{self.root}', episodes={self.num_episodes}, "
                f"frames={self.num_frames}, content_version={self.meta.content_version})")


def _numeric_column(hf, key: str, ranges: list[tuple[int, int]]) -> np.ndarray | None:
    """A numeric scalar or fixed-length vector column's rows ``ranges`` straight from Arrow (what
    ``with_format("numpy")`` gives, without its per-row conversion); None for anything else."""
    import pyarrow as pa

    if getattr(hf, "_indices", None) is not None or not ranges:
        return None
    col = hf.data.table.column(key)
    t = col.type
    vector = pa.types.is_fixed_size_list(t)
    inner = t.value_type if vector else t
    if not (pa.types.is_integer(inner) or pa.types.is_floating(inner)) or col.null_count:
        return None
    parts = []
    for a, b in ranges:
        part = col.slice(a, b - a)
        if vector:
            flat = [c.flatten() for c in part.chunks]
            values = pa.chunked_array(flat, type=inner).to_numpy() if flat else np.zeros(0, inner.to_pandas_dtype())
            parts.append(values.reshape(-1, t.list_size))
        else:
            parts.append(part.to_numpy())
    return np.concatenate(parts)


def open_dataset(
    repo_id: str,
    root: str | Path | None = None,
    revision: str | None = None,
    *,
    audio_cache_dir: str | Path | None = None,
) -> VibeactDataset:
    """Open a vibeact dataset from ``root`` or the Hub.

    ``revision`` is handed to LeRobot: a content version is loaded by its tag, e.g.
    ``revision=content_tag("1.2")`` → ``"vibeact-1.2"`` (see :func:`vibeact.data.hub.content_tag`).
    """
    from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset

    if root is not None and not (Path(root) / "meta" / "info.json").exists() and revision is None:
        raise VibeactDataError("no dataset here", file=root, field="meta/info.json",
                               expected="a dataset root (give --root of an existing dataset)")
    try:
        lerobot = LeRobotDataset(repo_id, root=root, revision=revision, video_backend=VIDEO_BACKEND)
    except Exception as exc:  # LeRobot / datasets / pyarrow name no file: find the damaged one
        if root is None:
            from lerobot.utils.constants import HF_LEROBOT_HOME

            root = HF_LEROBOT_HOME / repo_id
        damaged = damaged_file(Path(root))
        if damaged is None:
            raise
        raise damaged from exc
    return VibeactDataset(lerobot, audio_cache_dir=audio_cache_dir)


def _episode_range(episodes: list[int]) -> str | int | None:
    """``[3]`` → 3, ``[0, 1, 2]`` → "0-2", ``[0, 2]`` → "0, 2" (how errors name the episodes of a file)."""
    if not episodes:
        return None
    if len(episodes) == 1:
        return episodes[0]
    if episodes == list(range(episodes[0], episodes[-1] + 1)):
        return f"{episodes[0]}-{episodes[-1]}"
    return ", ".join(map(str, episodes))


def _episodes_in(root: Path, rel: Path) -> list[int]:
    """Episodes whose rows a parquet file of the dataset holds, from ``meta/episodes`` (if it is readable)."""
    import pyarrow.parquet as pq

    m = re.search(r"chunk-(\d+)/file-(\d+)\.parquet$", rel.as_posix())
    if m is None:  # meta/tasks.parquet and the like hold every episode
        return []
    kind = "meta/episodes" if rel.as_posix().startswith("meta/episodes/") else "data"
    cols = ["episode_index", f"{kind}/chunk_index", f"{kind}/file_index"]
    try:
        table = pq.read_table(root / "meta" / "episodes", columns=cols).to_pydict()
    except Exception:  # the episode index is damaged too: the file alone is named
        return []
    want = (int(m.group(1)), int(m.group(2)))
    return sorted(e for e, c, f in zip(*(table[k] for k in cols), strict=True) if (c, f) == want)


def damaged_file(root: Path) -> VibeactDataError | None:
    """The first metadata or parquet file of the dataset at ``root`` that cannot be read whole, as an error
    naming the file, its episodes and the field (the column, or the part of the file) — or None."""
    import pyarrow.parquet as pq

    for path in sorted((root / "meta").glob("*.json")):
        try:
            json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            return VibeactDataError(f"damaged JSON file ({exc})", file=path, field="json")
    for path in sorted(root.glob("meta/**/*.parquet")) + sorted(root.glob("data/**/*.parquet")):
        field, exc = None, None
        try:
            pf = pq.ParquetFile(path)
        except Exception as e:  # pyarrow raises several types for one damaged file
            field, exc = "parquet footer", e
        else:
            for name in pf.schema_arrow.names:
                try:
                    pf.read(columns=[name])
                except Exception as e:
                    field, exc = name, e
                    break
        if exc is not None:
            episode = _episode_range(_episodes_in(root, path.relative_to(root)))
            return VibeactDataError(f"damaged parquet file ({' '.join(str(exc).split())})", file=path,
                                    episode=episode, field=field)
    return None
