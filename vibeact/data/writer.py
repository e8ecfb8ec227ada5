"""Writing a whole vibeact dataset at once, atomically.

Every operation that makes a dataset (ingest, labelling, split, merge, delete) hands its episodes to
``write_dataset``: the dataset is built under a temporary sibling folder and renamed into place when it is
complete, so a failure never leaves a half-written root and never touches an existing one. It holds the
root's lock (:mod:`vibeact.data.lock`) while it writes; the temporary roots of killed runs are removed then.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vibeact import schema
from vibeact.audio.storage import AudioEpisode, audio_file_path
from vibeact.data.lock import WRITING, dataset_lock, sibling
from vibeact.data.meta import VibeactMeta
from vibeact.errors import VibeactDataError


@dataclass
class EpisodeData:
    """One episode to write: its frame columns and where its audio is."""

    task: str
    columns: dict[str, np.ndarray]  # every feature of the dataset but LeRobot's own, (frames, dim)
    audio_file: Path  # an existing FLAC file; it is linked or copied into the dataset
    from_timestamp: float
    to_timestamp: float
    clock_scale: float = 1.0
    source: str = ""  # names the episode's origin in error messages

    @property
    def length(self) -> int:
        return len(next(iter(self.columns.values())))


_LEROBOT_OWN = (schema.TIMESTAMP_KEY, schema.FRAME_INDEX_KEY, schema.EPISODE_INDEX_KEY, schema.INDEX_KEY,
                "task_index")


def _place_audio(src: Path, dst: Path) -> None:
    """Hard-link when possible: audio files are never modified in place, only replaced."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


@contextlib.contextmanager
def _no_image_embedding(features: dict[str, dict]):
    """Skip LeRobot's per-row image embedding while writing a dataset that has no image features.

    ``embed_images`` maps every row through ``embed_table_storage`` (about 5 s per 3,000 frames here), which
    only changes Image/Video columns; without them it returns the table unchanged.
    """
    from lerobot.datasets import dataset_writer

    if any(ft["dtype"] in ("image", "video") for ft in features.values()):
        yield
        return
    original = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def _arrow_dataset(mapping: dict, features, split=None):
    """A ``datasets.Dataset`` of numpy columns built straight in Arrow, or None when a column is not a plain
    numeric scalar or fixed-length vector (then ``datasets`` encodes it element by element as usual)."""
    import pyarrow as pa

    import datasets

    schema_ = features.arrow_schema
    arrays = []
    for f in schema_:
        col = mapping.get(f.name)
        if not isinstance(col, np.ndarray):
            return None
        t = f.type
        if pa.types.is_fixed_size_list(t) and col.ndim == 2 and col.shape[1] == t.list_size \
                and (pa.types.is_integer(t.value_type) or pa.types.is_floating(t.value_type)):
            values = pa.array(np.ascontiguousarray(col, dtype=t.value_type.to_pandas_dtype()).reshape(-1))
            arrays.append(pa.FixedSizeListArray.from_arrays(values, type=t))
        elif (pa.types.is_integer(t) or pa.types.is_floating(t)) and col.ndim == 1:
            arrays.append(pa.array(np.asarray(col, dtype=t.to_pandas_dtype())))
        else:
            return None
    table = datasets.table.InMemoryTable(pa.Table.from_arrays(arrays, schema=schema_))
    # a random fingerprint: the default one hashes the whole table (about 0.1 s per 1,000 frames), and it
    # only names cached transforms, which the writer never makes
    return datasets.Dataset(table, info=datasets.DatasetInfo(features=features), split=split,
                            fingerprint=datasets.fingerprint.generate_random_fingerprint())


@contextlib.contextmanager
def _numpy_columns_to_arrow():
    """Build LeRobot's per-episode ``datasets.Dataset`` straight from the numpy columns (and stack them cheaply).

    ``save_episode`` makes it with ``datasets.Dataset.from_dict``, which encodes every element of every row
    in Python (about 0.3 s per 1,000 frames here, the largest cost of writing a dataset); the Arrow arrays
    built from the columns directly are the same table (same schema and values, so the same parquet file).
    """
    from lerobot.datasets import dataset_writer

    import datasets

    class _Dataset:
        @staticmethod
        def from_dict(mapping, features=None, info=None, split=None):
            fast = _arrow_dataset(mapping, features, split) if features is not None and info is None else None
            return fast if fast is not None else datasets.Dataset.from_dict(mapping, features=features, info=info,
                                                                            split=split)

    class _Datasets:
        Dataset = _Dataset

    class _Numpy:
        """numpy, but ``stack`` of one array is its copy: ``save_episode`` stacks every column, and numpy
        stacks an array's rows one by one (about 0.1 s per 1,000 frames of a dataset's columns)."""

        def __getattr__(self, name: str):
            return getattr(np, name)

        @staticmethod
        def stack(arrays, *args, **kwargs):
            if isinstance(arrays, np.ndarray) and not args and not kwargs:
                return arrays.copy()
            return np.stack(arrays, *args, **kwargs)

    original = dataset_writer.datasets, dataset_writer.np
    dataset_writer.datasets, dataset_writer.np = _Datasets, _Numpy()
    try:
        yield
    finally:
        dataset_writer.datasets, dataset_writer.np = original


def temporary_sibling(root: Path, purpose: str) -> Path:
    return sibling(root, purpose)


def write_dataset(
    root: str | Path,
    repo_id: str,
    features: dict[str, dict],
    episodes: Iterable[EpisodeData],
    meta: VibeactMeta,
    *,
    fps: int = schema.DATASET_FPS,
    total: int | None = None,
    desc: str = "writing episodes",
    progress: bool = True,
    job: str = "write",
) -> Path:
    """Write ``episodes`` as a new dataset at ``root`` (which must not exist) and return ``root``.

    ``meta`` gives the history and sessions; its audio episode list is filled here. ``job`` names the
    operation in the lock (a caller that already holds the root's lock re-enters it).
    """
    root = Path(root)
    with dataset_lock(root, job=job):
        return _write_locked(root, repo_id, features, episodes, meta, fps, total, desc, progress)


def _write_locked(root: Path, repo_id: str, features: dict[str, dict], episodes: Iterable[EpisodeData],
                  meta: VibeactMeta, fps: int, total: int | None, desc: str, progress: bool) -> Path:
    if root.exists():
        raise FileExistsError(f"{root}: dataset root already exists; choose a new root or remove it")
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(root, WRITING)
    shutil.rmtree(tmp, ignore_errors=True)
    own = {k: v for k, v in features.items() if k not in _LEROBOT_OWN}
    try:
        with _no_image_embedding(own), _numpy_columns_to_arrow():
            meta.audio_episodes = _write_episodes(tmp, repo_id, own, episodes, fps, total, desc, progress)
        meta.save(tmp)
        os.rename(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root


def _episode_buffer(ep: EpisodeData, i: int, own: dict[str, dict], fps: int) -> dict:
    """LeRobot's episode buffer for ``save_episode(episode_data=...)``, checked against the features."""
    n = ep.length
    buf: dict = {"size": n, "task": [ep.task] * n, schema.EPISODE_INDEX_KEY: i}
    for key, ft in own.items():
        if key not in ep.columns:
            raise VibeactDataError("column missing", file=ep.source or None, episode=i, field=key)
        col = np.asarray(ep.columns[key], dtype=ft["dtype"])
        if col.shape != (n, *ft["shape"]):
            raise VibeactDataError("wrong shape", file=ep.source or None, episode=i, field=key,
                                   expected=str((n, *ft["shape"])), found=str(col.shape))
        buf[key] = col
    buf[schema.FRAME_INDEX_KEY] = np.arange(n, dtype=np.int64)
    buf[schema.TIMESTAMP_KEY] = (np.arange(n) / fps).astype(np.float32)
    buf[schema.INDEX_KEY] = np.zeros(n, dtype=np.int64)  # LeRobot assigns the global index
    buf["task_index"] = np.zeros(n, dtype=np.int64)
    return buf


def _write_episodes(
    tmp: Path, repo_id: str, own: dict[str, dict], episodes: Iterable[EpisodeData], fps: int,
    total: int | None, desc: str, progress: bool,
) -> list[AudioEpisode]:
    from vibeact.data._lerobot import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id=repo_id, fps=fps, features=own, root=tmp, robot_type=schema.ROBOT_TYPE, use_videos=False
    )
    # save_episode looks the task up once per frame (a pandas .loc each); a task's index never changes
    # once it is registered, which save_episode does before the lookups, so the answers can be cached.
    ds.meta.get_task_index = functools.lru_cache(maxsize=None)(ds.meta.get_task_index)
    try:
        placed: dict[Path, str] = {}
        audio_episodes = []
        bar = tqdm(episodes, total=total, desc=desc, unit="episode", leave=False, disable=not progress)
        for i, ep in enumerate(bar):
            ds.save_episode(episode_data=_episode_buffer(ep, i, own, fps))

            src = Path(ep.audio_file).resolve()
            if src not in placed:
                placed[src] = audio_file_path(len(placed))
                _place_audio(src, tmp / placed[src])
            audio_episodes.append(AudioEpisode(i, placed[src], float(ep.from_timestamp), float(ep.to_timestamp),
                                               float(ep.clock_scale)))
    except BaseException:
        # LeRobot flushes buffered metadata when the writer is collected; finalize now, before the caller
        # removes the temporary root, or it would be re-created by that late flush.
        with contextlib.suppress(Exception):
            ds.finalize()
        raise
    ds.finalize()
    if not audio_episodes:
        raise VibeactDataError("no episodes to write", file=tmp, field="episodes", expected=">= 1")
    return audio_episodes
