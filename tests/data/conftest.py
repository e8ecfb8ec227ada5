"""A small ingested dataset shared by the dataset-tool, training and hub tests."""

from __future__ import annotations

import pytest

from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.ingest import ingest

REPO_ID = "test/two_sessions"


@pytest.fixture(scope="session")
def two_session_root(tmp_path_factory):
    """2 sessions (24-bit FLAC, 16-bit WAV) × 2 episodes, with truth columns; returns the dataset root."""
    base = tmp_path_factory.mktemp("two_sessions")
    write_example_session(base / "raw" / "s0", seconds=3.0, episodes=2, seed=10, truth=True)
    write_example_session(base / "raw" / "s1", seconds=3.0, episodes=2, seed=11, truth=True,
                          audio_format="wav", bits=16)
    ingest([base / "raw"], REPO_ID, base / "dataset", progress=False)
    return base / "dataset"


@pytest.fixture
def two_sessions(two_session_root):
    return open_dataset(REPO_ID, two_session_root)
