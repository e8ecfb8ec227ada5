"""Dataset tools that keep the audio consistent with the frames: select / split, delete, merge.

LeRobot's own dataset tools rewrite parquet and videos but know nothing of ``audio/`` and
``meta/vibeact.json``. These write a new dataset (atomically, through :func:`write_dataset`), carry every
episode's audio span with it (files are linked, never re-encoded), record the operation in the history
and give the result a new content version. Sources are never modified.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from pathlib import Path

from vibeact import schema
from vibeact.data.dataset import VibeactDataset
from vibeact.data.lock import dataset_locks
from vibeact.data.meta import VibeactMeta, bump_minor
from vibeact.data.writer import EpisodeData, write_dataset
from vibeact.errors import VibeactDataError


def _episodes_of(ds: VibeactDataset, episodes: Sequence[int]) -> Iterator[EpisodeData]:
    tasks = ds.episode_tasks()
    for e in episodes:
        audio = ds.audio.episodes[e]
        yield EpisodeData(
            task=tasks[e],
            columns=ds.episode_columns(e),
            audio_file=ds.root / audio.file,
            from_timestamp=audio.from_timestamp,
            to_timestamp=audio.to_timestamp,
            clock_scale=audio.clock_scale,
            source=f"{ds.root} episode {e}",
        )


def _check_episodes(ds: VibeactDataset, episodes: Sequence[int]) -> list[int]:
    out = [int(e) for e in episodes]
    for e in out:
        if not 0 <= e < ds.num_episodes:
            raise VibeactDataError("no such episode", file=ds.root, episode=e, field="episodes",
                                   expected=f"0..{ds.num_episodes - 1}")
    if len(set(out)) != len(out):
        raise VibeactDataError("episode listed twice", file=ds.root, field="episodes")
    return out


def _remap_sessions(sessions: list[dict], mapping: dict[int, int]) -> list[dict]:
    out = []
    for s in sessions:
        kept = [mapping[e] for e in s.get("episodes", []) if e in mapping]
        if kept:
            out.append({**s, "episodes": kept})
    return out


def _derived_meta(ds: VibeactDataset, op: str, params: dict, mapping: dict[int, int]) -> VibeactMeta:
    meta = copy.deepcopy(ds.meta)
    meta.sessions = _remap_sessions(meta.sessions, mapping)
    meta.record(op, {"source": {"repo_id": ds.repo_id, "root": str(ds.root),
                                "content_version": ds.meta.content_version}, **params})
    return meta


def select_episodes(
    ds: VibeactDataset, episodes: Sequence[int], root: str | Path, repo_id: str | None = None,
    *, op: str = "select", params: dict | None = None,
) -> Path:
    """Write the given episodes of ``ds`` (in that order) as a new dataset at ``root``."""
    episodes = _check_episodes(ds, episodes)
    if not episodes:
        raise VibeactDataError("no episodes selected", file=ds.root, field="episodes", expected=">= 1")
    mapping = {old: new for new, old in enumerate(episodes)}
    meta = _derived_meta(ds, op, {"episodes": episodes, **(params or {})}, mapping)
    return write_dataset(root, repo_id or ds.repo_id, ds.features, _episodes_of(ds, episodes), meta,
                         fps=ds.fps, total=len(episodes), desc=op, job=op)


def split_dataset(ds: VibeactDataset, splits: dict[str, Sequence[int]], out_dir: str | Path) -> dict[str, Path]:
    """Write one dataset per named split under ``out_dir/<name>`` (repo id ``<repo_id>_<name>``)."""
    seen: set[int] = set()
    for name, eps in splits.items():
        overlap = seen & set(eps)
        if overlap:
            raise VibeactDataError("episode in two splits", file=ds.root, episode=min(overlap),
                                   field=f"splits.{name}")
        seen |= set(eps)
    with dataset_locks([Path(out_dir) / name for name in splits], job="split"):
        return {
            name: select_episodes(ds, eps, Path(out_dir) / name, f"{ds.repo_id}_{name}", op="split",
                                  params={"split": name})
            for name, eps in splits.items()
        }


def delete_episodes(ds: VibeactDataset, episodes: Sequence[int], root: str | Path,
                    repo_id: str | None = None) -> Path:
    """Write ``ds`` without the given episodes as a new dataset at ``root``."""
    drop = set(_check_episodes(ds, episodes))
    keep = [e for e in range(ds.num_episodes) if e not in drop]
    return select_episodes(ds, keep, root, repo_id, op="delete", params={"deleted": sorted(drop)})


def merge_datasets(sources: Sequence[VibeactDataset], root: str | Path, repo_id: str) -> Path:
    """Concatenate datasets of the same features and fps into a new dataset at ``root``."""
    if len(sources) < 2:
        raise ValueError("merge needs at least two datasets")
    first = sources[0]
    for ds in sources[1:]:
        if ds.fps != first.fps:
            raise VibeactDataError("fps differs", file=ds.root, field="fps", expected=str(first.fps),
                                   found=str(ds.fps))
        strip = {schema.INDEX_KEY, "task_index", schema.EPISODE_INDEX_KEY, schema.FRAME_INDEX_KEY,
                 schema.TIMESTAMP_KEY}
        a = {k: (v["dtype"], tuple(v["shape"])) for k, v in first.features.items() if k not in strip}
        b = {k: (v["dtype"], tuple(v["shape"])) for k, v in ds.features.items() if k not in strip}
        if a != b:
            diff = sorted(set(a) ^ set(b)) or sorted(k for k in a if a[k] != b[k])
            raise VibeactDataError("features differ", file=ds.root, field=", ".join(diff),
                                   expected=f"the features of {first.root}")
    meta = copy.deepcopy(first.meta)
    meta.sessions = []
    offset = 0
    for ds in sources:
        for s in ds.meta.sessions:
            meta.sessions.append({**s, "episodes": [e + offset for e in s.get("episodes", [])]})
        offset += ds.num_episodes
    newest = max((ds.meta.content_version for ds in sources), key=lambda v: tuple(map(int, v.split("."))))
    meta.content_version = bump_minor(newest)
    meta.record("merge", {"sources": [
        {"repo_id": ds.repo_id, "root": str(ds.root), "content_version": ds.meta.content_version,
         "episodes": ds.num_episodes, "history": ds.meta.history} for ds in sources
    ]}, bump=False)

    def episodes() -> Iterator[EpisodeData]:
        for ds in sources:
            yield from _episodes_of(ds, range(ds.num_episodes))

    return write_dataset(root, repo_id, first.features, episodes(), meta, fps=first.fps, total=offset,
                         desc="merge", job="merge")
