"""A readable summary of a dataset (``vibeact info``)."""

from __future__ import annotations

from vibeact import schema
from vibeact.data.dataset import VibeactDataset


def _table(rows: list[tuple], header: tuple) -> list[str]:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [fmt.format(*header), fmt.format(*("-" * w for w in widths)), *(fmt.format(*map(str, r)) for r in rows)]


def describe(ds: VibeactDataset, *, max_episodes: int = 20) -> str:
    """Episodes, duration, features, audio, versions and history of a dataset."""
    from vibeact.data._lerobot import CODEBASE_VERSION

    meta, fps = ds.meta, ds.fps
    bounds = ds.episode_bounds
    lengths = bounds[:, 1] - bounds[:, 0]
    lines = [
        f"dataset    {ds.repo_id}  ({ds.root})",
        f"versions   content {meta.content_version} · schema {meta.schema_version} · LeRobot {CODEBASE_VERSION}",
        f"episodes   {ds.num_episodes}, {ds.num_frames} frames at {fps} fps, "
        f"{lengths.sum() / fps:.1f} s (episodes {lengths.min() / fps:.1f}–{lengths.max() / fps:.1f} s)",
        "",
    ]
    tasks = ds.episode_tasks()
    rows = []
    for e in range(min(ds.num_episodes, max_episodes)):
        a = ds.audio.episodes[e]
        rows.append((e, lengths[e], f"{lengths[e] / fps:.2f}", a.file.rsplit("/", 1)[-1],
                     f"{a.from_timestamp:.3f}", tasks[e][:50]))
    lines += _table(rows, ("episode", "frames", "seconds", "audio file", "audio from [s]", "task"))
    if ds.num_episodes > max_episodes:
        lines.append(f"... {ds.num_episodes - max_episodes} more episodes")
    lines.append("")
    feats = [(k, v["dtype"], tuple(v["shape"])) for k, v in ds.features.items()]
    lines += _table(feats, ("feature", "dtype", "shape"))
    audio = meta.audio
    files = sorted({a.file for a in meta.audio_episodes})
    depth = audio.get("bit_depth")
    depth = "/".join(map(str, depth)) if isinstance(depth, list) else depth
    lines += [
        "",
        f"audio      {schema.AUDIO_KEY}: {audio.get('channels')} ch × {audio.get('sample_rate')} Hz, "
        f"{audio.get('codec')} {depth} bit, {len(files)} file(s) under audio/",
        f"           microphones {', '.join(audio.get('channel_names', []))}",
        "",
    ]
    hist = [(h["content_version"], h["op"], h["time"], h["code_version"]) for h in meta.history]
    lines += _table(hist, ("version", "operation", "time (UTC)", "vibeact"))
    return "\n".join(lines)
