"""``make demo``: generate small raw sessions, ingest them, label them in the clone, print ``vibeact info``."""

from __future__ import annotations

import shutil
from pathlib import Path

from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.info import describe
from vibeact.data.ingest import ingest

DEMO_REPO_ID = "local/vibeact_demo"


def run_demo(out: str | Path = "outputs/demo", *, sessions: int = 2, seconds: float = 8.0) -> Path:
    """Write ``sessions`` example recordings under ``out/raw``, ingest them to ``out/dataset``, label them
    to ``out/dataset_labelled`` and print both datasets' info; returns the labelled root."""
    from vibeact.clone.label import label_dataset

    out = Path(out)
    raw, root, labelled = out / "raw", out / "dataset", out / "dataset_labelled"
    for path in (raw, root, labelled):
        shutil.rmtree(path, ignore_errors=True)
    for i in range(sessions):
        write_example_session(raw / f"session-{i:03d}", seconds=seconds, episodes=2, seed=i,
                              audio_format="flac" if i % 2 == 0 else "wav")
    report = ingest([raw], DEMO_REPO_ID, root)
    print(f"ingested {report.sessions} sessions, {report.episodes} episodes, {report.audio_seconds:.1f} s of "
          f"audio at {report.realtime_factor:.0f}x real time\n")

    from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset

    stock = LeRobotDataset(DEMO_REPO_ID, root=root, video_backend=VIDEO_BACKEND)
    print(f"stock LeRobotDataset opens it: {stock.num_episodes} episodes, {len(stock)} frames\n")
    report = label_dataset(open_dataset(DEMO_REPO_ID, root), labelled)
    print(f"\nlabelled in the clone: content version {report.content_version}, {report.frames} frames "
          f"({report.realtime_factor:.0f}x real time)\n")
    print(report.table() + "\n")
    stock = LeRobotDataset(DEMO_REPO_ID, root=labelled, video_backend=VIDEO_BACKEND)
    print(f"stock LeRobotDataset opens the labelled version too: {len(stock)} frames, "
          f"{sum(k.startswith('label.') for k in stock.features)} label features\n")
    print(describe(open_dataset(DEMO_REPO_ID, labelled)))
    return labelled
