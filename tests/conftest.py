"""Fixtures shared by the whole suite: no network, a private Hugging Face cache, a small ingested dataset.

Tests never reach the network (``HF_HUB_OFFLINE=1``) and never touch the user's cache (``HF_HOME`` in a
temporary folder). huggingface_hub and LeRobot read some of these variables when they are first imported,
which may happen while test modules are collected, so they are set in ``pytest_configure`` (before
collection) as well as per session and per test.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

_HF_VARS = ("HF_HOME", "HF_HUB_OFFLINE", "HF_LEROBOT_HOME")
_saved_env: dict[str, str | None] = {}
_configure_home: list[str] = []

# Independent of vibeact.schema on purpose: the tests state the rig's numbers themselves.
SAMPLE_RATE = 48_000
FPS = 100
WINDOW_SAMPLES = 9_600  # 200 ms at 48 kHz
CHANNELS = 8


def pytest_configure(config: pytest.Config) -> None:
    home = tempfile.mkdtemp(prefix="vibeact-tests-hf-")
    _configure_home.append(home)
    for var in _HF_VARS:
        _saved_env[var] = os.environ.get(var)
    os.environ["HF_HOME"] = home
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["HF_LEROBOT_HOME"] = str(Path(home) / "lerobot")


def pytest_unconfigure(config: pytest.Config) -> None:
    for var, value in _saved_env.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value
    for home in _configure_home:
        shutil.rmtree(home, ignore_errors=True)


def _set_offline(mp: pytest.MonkeyPatch, home: Path) -> None:
    mp.setenv("HF_HOME", str(home))
    mp.setenv("HF_HUB_OFFLINE", "1")
    mp.setenv("HF_LEROBOT_HOME", str(home / "lerobot"))


@pytest.fixture(scope="session", autouse=True)
def _offline_session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Session fixtures (built before any per-test fixture) run offline with a private cache too."""
    with pytest.MonkeyPatch.context() as mp:
        _set_offline(mp, tmp_path_factory.mktemp("hf_home"))
        yield


@pytest.fixture(autouse=True)
def _offline(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    _set_offline(monkeypatch, tmp_path / "hf_home")


# ── a small ingested dataset ─────────────────────────────────────────────────────────────────────────


@dataclass(frozen=True)
class Ingested:
    """A dataset ingested once per test session from two generated sessions."""

    repo_id: str
    root: Path
    sessions: tuple[Path, ...]  # in ingest order: a 24-bit FLAC (2 episodes), a 16-bit WAV (1 episode)
    report: object  # vibeact.data.ingest.IngestReport

    def episode_sources(self) -> list[tuple[Path, int]]:
        """``(session folder, episode number within the session)`` of every dataset episode, in order."""
        out = []
        for s in self.sessions:
            info = json.loads((s / "session.json").read_text())
            out.extend((s, j) for j in range(len(info["episodes"])))
        return out


@pytest.fixture(scope="session")
def ingested(tmp_path_factory: pytest.TempPathFactory, _offline_session: None) -> Ingested:
    """Read-only for tests: copy ``root`` before changing anything in it."""
    from vibeact.data.example import write_example_session
    from vibeact.data.ingest import ingest

    base = tmp_path_factory.mktemp("ingested")
    flac = write_example_session(base / "raw" / "a_flac24", seconds=3.0, episodes=2, seed=0,
                                 audio_offset_s=0.013, bits=24, audio_format="flac", session_id="flac24")
    # an offset that is not a whole number of samples (592.32): the window ends are rounded
    wav = write_example_session(base / "raw" / "b_wav16", seconds=2.0, episodes=1, seed=1,
                                audio_offset_s=0.01234, bits=16, audio_format="wav", session_id="wav16")
    report = ingest([base / "raw"], "vibeact-tests/ingested", base / "dataset", progress=False)
    return Ingested("vibeact-tests/ingested", base / "dataset", (flac, wav), report)


# ── expected values computed from the raw session, independently of vibeact ─────────────────────────


@lru_cache(maxsize=16)
def _source_samples(path: str, mtime_ns: int) -> np.ndarray:
    data, rate = sf.read(path, dtype="float32", always_2d=True)
    assert rate == SAMPLE_RATE
    return data


def session_info(session_dir: Path) -> dict:
    return json.loads((Path(session_dir) / "session.json").read_text())


def expected_frame_count(span: dict) -> int:
    """Frames of an episode: robot times ``start + k / 100`` that do not pass ``end``."""
    k = 0
    while span["start"] + (k + 1) / FPS <= span["end"] + 1e-9:
        k += 1
    return k + 1


def source_window(session_dir: Path, episode: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The window of frame ``k`` of a session's ``episode``, read straight from the raw audio file.

    Frame ``k`` is at robot time ``start + k / 100``; on the audio clock that is
    ``robot_time * (1 + drift) + offset``; the window is the 9600 samples ending (exclusive) at
    ``round(audio_time * 48000)``; samples before the episode's own start are zeros and flagged.
    """
    info = session_info(session_dir)
    path = Path(session_dir) / info["audio"]["file"]
    samples = _source_samples(str(path), path.stat().st_mtime_ns)
    span = info["episodes"][episode]
    scale = 1.0 + info["clock"].get("audio_drift_ppm", 0.0) * 1e-6
    offset = info["clock"]["audio_offset_s"]
    end = round(((span["start"] + k / FPS) * scale + offset) * SAMPLE_RATE)
    first_valid = round((span["start"] * scale + offset) * SAMPLE_RATE)
    idx = np.arange(end - WINDOW_SAMPLES, end)
    pad = idx < first_valid
    out = np.zeros((WINDOW_SAMPLES, samples.shape[1]), dtype=np.float32)
    out[~pad] = samples[idx[~pad]]
    return out.T, pad


@pytest.fixture
def expected_window() -> Callable[[Path, int, int], tuple[np.ndarray, np.ndarray]]:
    """``expected_window(session_dir, episode, k)`` → ``(audio (8, 9600), pad (9600,))`` from the raw file."""
    return source_window


@pytest.fixture
def frame_count() -> Callable[[dict], int]:
    """``frame_count(span)``: frames of an episode span of session.json at 100 fps."""
    return expected_frame_count


RECIPES_DIR = Path(__file__).resolve().parents[1] / "recipes"


@pytest.fixture(scope="session")
def load_recipe() -> Callable[[str], object]:
    """``load_recipe("train_policy")`` imports ``recipes/train_policy.py`` as a module (the recipes are scripts,
    not a package)."""
    import importlib.util
    import sys

    def load(name: str):
        spec = importlib.util.spec_from_file_location(f"recipe_{name}", RECIPES_DIR / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses resolve string annotations through sys.modules
        spec.loader.exec_module(module)
        return module

    return load


# ── a local Ray instance for the cluster paths (vibeact.parallel, recipes/sweep.py) ────────────────────


@pytest.fixture(scope="session")
def ray_local(_offline_session: None) -> Iterator[object]:
    """A Ray instance on 2 CPUs without a dashboard, started once and shut down after the last test."""
    import sys

    import ray

    with pytest.MonkeyPatch.context() as mp:
        # the workers import what this process imports: the worktree and the tests' helper modules
        mp.setenv("PYTHONPATH", os.pathsep.join(p for p in sys.path if p))
        for attempt in range(3):  # Ray waits 30 s (fixed) for its raylet: an overloaded machine can miss that
            try:
                ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
                break
            except Exception as exc:  # noqa: BLE001
                ray.shutdown()
                if attempt == 2 or "timed out during startup" not in str(exc):
                    raise
    yield ray
    ray.shutdown()
