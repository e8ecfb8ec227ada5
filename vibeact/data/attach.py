"""``vibeact attach-audio``: give a dataset that LeRobot's own tools rewrote its audio and metadata back.

``lerobot-edit-dataset`` (``delete_episodes``, ``split``, ``merge``) rewrites parquet and LeRobot's metadata and
drops ``audio/`` and ``meta/vibeact.json``, which it does not know. Every episode it writes keeps its frames
unchanged, so each edited episode is found again among the original datasets' episodes by a fingerprint of its
content (every column but LeRobot's index columns); its audio span, session and the originals' history come
with it. An edited episode that matches no original episode, or two with different audio, is refused.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vibeact import schema
from vibeact.audio.storage import AudioEpisode, audio_file_path
from vibeact.data.lock import locks_output
from vibeact.data.meta import VibeactMeta, atomic_write_json, bump_minor
from vibeact.data.validate import LEROBOT_INDEX_COLUMNS, episode_rows, read_frames
from vibeact.errors import VibeactDataError

_STAGING = "attach-audio"


def lerobot_edit_hint(root: str | Path) -> str | None:
    """How to recover ``root`` when it is a LeRobot dataset made from a vibeact one (else None): a stock dataset
    with vibeact's joint names, or one beside the ``<root>_old`` backup an in-place ``lerobot-edit-dataset``
    leaves."""
    root = Path(root)
    info = root / "meta" / "info.json"
    if not info.is_file() or (root / schema.VIBEACT_META_PATH).exists():
        return None
    try:
        features = json.loads(info.read_text()).get("features", {})
    except (OSError, json.JSONDecodeError):
        return None
    backup = root.with_name(f"{root.name}_old")
    has_backup = (backup / schema.VIBEACT_META_PATH).is_file()
    ours = list(features.get(schema.STATE_KEY, {}).get("names") or []) == list(schema.JOINTS)
    if not (ours or has_backup):
        return None
    source = backup if has_backup else "ORIGINAL_ROOT"
    return (f"it looks like a LeRobot tool (lerobot-edit-dataset) rewrote a vibeact dataset without its audio; "
            f"re-attach it with: vibeact attach-audio --repo-id REPO_ID --root {root} --from {source}")


def _column_array(frames, name: str) -> np.ndarray:
    col = frames.column(name).combine_chunks()
    if hasattr(col, "flatten") and hasattr(col.type, "value_type"):  # (fixed size) lists: one row per frame
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(len(col), -1)
    return np.asarray(col.to_numpy(zero_copy_only=False)).reshape(len(col), -1)


def episode_fingerprints(frames, columns: Sequence[str]) -> dict[int, str]:
    """A hash of every episode's content: the given columns' values, frame by frame, in order."""
    arrays = {c: _column_array(frames, c) for c in columns}
    out = {}
    for e, rows in episode_rows(frames).items():
        rows = np.sort(rows)  # file order is frame order
        h = hashlib.sha256(str(len(rows)).encode())
        for c in columns:
            h.update(c.encode())
            h.update(np.ascontiguousarray(arrays[c][rows]).tobytes())
        out[e] = h.hexdigest()
    return out


@dataclass
class AttachReport:
    """What :func:`attach_audio` did."""

    root: Path
    content_version: str
    episodes: int
    audio_files: int
    #: Per edited episode: (index of the source in ``sources``, episode in that source).
    mapping: list[tuple[int, int]]
    sources: list[Path]

    def table(self) -> str:
        per = {}
        for s, _ in self.mapping:
            per[s] = per.get(s, 0) + 1
        lines = [f"{self.root}: {self.episodes} episodes re-attached to {self.audio_files} audio files, content "
                 f"version {self.content_version}"]
        lines += [f"  {n} episodes from {self.sources[s]}" for s, n in sorted(per.items())]
        return "\n".join(lines)


def _audio_identity(root: Path, ep: AudioEpisode) -> tuple:
    st = (root / ep.file).stat() if (root / ep.file).exists() else None
    where = (st.st_dev, st.st_ino) if st is not None else str((root / ep.file).resolve())
    return where, ep.from_timestamp, ep.to_timestamp, ep.clock_scale


@locks_output("attach-audio", lambda root, *a, **k: root)
def attach_audio(root: str | Path, sources: Sequence[str | Path], *, repo_id: str | None = None) -> AttachReport:
    """Re-attach audio and vibeact metadata to ``root``, a dataset a LeRobot tool made from ``sources``.

    Refused: ``root`` already a vibeact dataset; an edited episode whose content is in none of the sources (the
    error names every such episode); columns the sources lack; sources of different audio layouts. The audio
    files used are linked (or copied) into ``root``; the new ``meta/vibeact.json`` records the operation (a new
    content version above the newest source's).
    """
    root = Path(root)
    sources = [Path(s) for s in sources]
    if not sources:
        raise ValueError("attach-audio needs at least one original dataset (--from)")
    meta_path = root / schema.VIBEACT_META_PATH
    if meta_path.exists():
        raise VibeactDataError("already a vibeact dataset (it has its metadata)", file=meta_path, field="meta",
                               expected="a LeRobot-edited copy without meta/vibeact.json")
    if not (root / "meta" / "info.json").is_file():
        raise VibeactDataError("no dataset here", file=root, field="meta/info.json", expected="a LeRobot dataset root")
    edited = read_frames(root)
    content = [c for c in edited.column_names if c not in LEROBOT_INDEX_COLUMNS]
    metas: list[VibeactMeta] = []
    spans_of: list[dict[int, AudioEpisode]] = []
    found: dict[str, tuple[int, int]] = {}
    ambiguous: set[str] = set()
    for i, src in enumerate(sources):
        meta = VibeactMeta.load(src)
        frames = read_frames(src)
        missing = [c for c in content if c not in frames.column_names]
        if missing:
            raise VibeactDataError("the edited dataset has columns this source lacks, so it was not made from it",
                                   file=src, field=", ".join(missing))
        if metas and (meta.audio.get("sample_rate"), meta.audio.get("channels")) != (
                metas[0].audio.get("sample_rate"), metas[0].audio.get("channels")):
            raise VibeactDataError("audio layout differs from the first source's", file=src / schema.VIBEACT_META_PATH,
                                   field="audio", expected=str(metas[0].audio), found=str(meta.audio))
        metas.append(meta)
        spans = {a.episode_index: a for a in meta.audio_episodes}
        spans_of.append(spans)
        for e, fp in episode_fingerprints(frames, content).items():
            if e not in spans:
                raise VibeactDataError("no audio span for this episode", file=src / schema.VIBEACT_META_PATH,
                                       episode=e, field="audio_episodes")
            if fp in found:
                j, f = found[fp]
                if _audio_identity(sources[j], spans_of[j][f]) != _audio_identity(src, spans[e]):
                    ambiguous.add(fp)
                continue
            found[fp] = (i, e)
    prints = episode_fingerprints(edited, content)
    unmatched = [e for e, fp in sorted(prints.items()) if fp not in found]
    named = ", ".join(str(s) for s in sources)
    if unmatched:
        raise VibeactDataError(f"episodes {unmatched} match no episode of {named} (compared: {', '.join(content)})",
                               file=root, field="data", expected="a dataset made from the sources by a LeRobot tool")
    twice = [e for e, fp in sorted(prints.items()) if fp in ambiguous]
    if twice:
        raise VibeactDataError(f"episodes {twice} match episodes of different audio in {named}", file=root,
                               field="data", expected="one original audio span per episode")
    mapping = [found[prints[e]] for e in sorted(prints)]
    meta, files = _attached_meta(metas, sources, mapping, repo_id)
    _commit(root, meta, files)
    return AttachReport(root=root, content_version=meta.content_version, episodes=len(mapping),
                        audio_files=len(files), mapping=mapping, sources=sources)


def _attached_meta(metas: list[VibeactMeta], sources: list[Path], mapping: list[tuple[int, int]],
                   repo_id: str | None) -> tuple[VibeactMeta, dict[str, Path]]:
    """The edited dataset's metadata, and the audio files it needs (new relative path → source file)."""
    placed: dict[tuple[int, str], str] = {}
    audio_episodes = []
    for new, (i, e) in enumerate(mapping):
        a = {x.episode_index: x for x in metas[i].audio_episodes}[e]
        rel = placed.setdefault((i, a.file), audio_file_path(len(placed)))
        audio_episodes.append(AudioEpisode(new, rel, a.from_timestamp, a.to_timestamp, a.clock_scale))
    sessions = []
    for i, m in enumerate(metas):
        for s in m.sessions:
            eps = [new for new, (j, e) in enumerate(mapping) if j == i and e in s.get("episodes", [])]
            if eps:
                sessions.append({**s, "episodes": eps})
    meta = copy.deepcopy(metas[0])
    meta.audio_episodes, meta.sessions = audio_episodes, sessions
    newest = max((m.content_version for m in metas), key=lambda v: tuple(map(int, v.split("."))))
    meta.content_version = bump_minor(newest)
    meta.record("attach-audio", {
        "repo_id": repo_id,
        "sources": [{"root": str(s.resolve()), "content_version": m.content_version,
                     **({"history": m.history} if i else {})} for i, (s, m) in enumerate(zip(sources, metas,
                                                                                             strict=True))],
        "matched_by": "frame content (every column but LeRobot's index columns)",
        "episodes": [list(x) for x in mapping],
    }, bump=False)
    return meta, {rel: sources[i] / f for (i, f), rel in placed.items()}


def _place(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)  # audio files are never modified in place
    except OSError:
        shutil.copyfile(src, dst)


def _commit(root: Path, meta: VibeactMeta, files: dict[str, Path]) -> None:
    """The one write of attach-audio: audio staged beside ``root``, moved in, then ``meta/vibeact.json`` last.

    ``meta/vibeact.json`` is what makes ``root`` a vibeact dataset, so an interrupted run leaves a dataset that
    is still refused, plus the staging folder; a rerun removes what that run moved in and starts over.
    """
    staging = root.with_name(f".{root.name}.{_STAGING}")
    audio_dir = root / "audio"
    if staging.exists():
        if (staging / "moved").exists():
            shutil.rmtree(audio_dir, ignore_errors=True)  # the interrupted run's own files
        shutil.rmtree(staging)
    if audio_dir.exists():
        raise VibeactDataError("an audio folder exists already (not written by attach-audio)", file=audio_dir,
                               field="audio", expected="no audio/ folder: move it away first")
    try:
        for rel, src in files.items():
            if not src.is_file():
                raise VibeactDataError("audio file of the source missing", file=src, field=schema.AUDIO_KEY)
            _place(src, staging / rel)
        atomic_write_json(staging / "vibeact.json", meta.to_json())
        (staging / "moved").touch()
        os.rename(staging / "audio", audio_dir)
        os.replace(staging / "vibeact.json", root / schema.VIBEACT_META_PATH)
    except VibeactDataError:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(staging)


__all__ = ["AttachReport", "attach_audio", "episode_fingerprints", "lerobot_edit_hint"]
