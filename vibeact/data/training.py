"""Training samples over a vibeact dataset: the audio window ending at frame t with the frame's columns.

The frame columns of the chosen episodes are loaded once into numpy arrays, and the audio comes from an
:class:`~vibeact.audio.storage.AudioReader`, so the dataset is cheap to send to DataLoader workers and a
sample costs one window read. Batches read their windows together (``__getitems__``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from vibeact import schema
from vibeact.data.dataset import VibeactDataset
from vibeact.errors import VibeactDataError


def split_episodes(
    episodes: int | Sequence[int], val_fraction: float = 0.1, seed: int = 0
) -> tuple[list[int], list[int]]:
    """Episode-level train / validation split (no episode is in both; at least one in each when possible)."""
    eps = list(range(episodes)) if isinstance(episodes, int) else list(episodes)
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction {val_fraction}: expected 0 <= val_fraction < 1")
    order = np.random.default_rng(seed).permutation(len(eps))
    n_val = int(round(len(eps) * val_fraction))
    if val_fraction > 0 and len(eps) >= 2:
        n_val = min(max(n_val, 1), len(eps) - 1)
    val = sorted(eps[i] for i in order[:n_val])
    train = sorted(eps[i] for i in order[n_val:])
    return train, val


def default_sample_keys(dataset: VibeactDataset) -> tuple[str, ...]:
    """State, velocity and every label / truth column the dataset has."""
    keys = [schema.STATE_KEY, schema.VELOCITY_KEY]
    keys += [k for k in (*schema.LABEL_KEYS, *schema.TRUTH_KEYS) if k in dataset.features]
    return tuple(keys)


class AudioWindowDataset(torch.utils.data.Dataset):
    """One sample per frame of the chosen episodes.

    A sample holds ``schema.AUDIO_KEY`` (float32 ``(8, 9600)``: the last ``duration`` seconds ending at the
    frame), ``schema.AUDIO_PAD_KEY`` (bool, True before the episode start), the requested frame columns
    (labels at t, state at t), ``episode_index``, ``frame_index`` and ``timestamp``.
    """

    def __init__(
        self,
        dataset: VibeactDataset,
        episodes: Sequence[int] | None = None,
        *,
        keys: Sequence[str] | None = None,
        duration: float = schema.AUDIO_WINDOW_S,
    ) -> None:
        self.episodes = list(range(dataset.num_episodes)) if episodes is None else [int(e) for e in episodes]
        bad = [e for e in self.episodes if not 0 <= e < dataset.num_episodes]
        if bad:
            raise VibeactDataError("no such episode", file=dataset.root, episode=bad[0], field="episodes",
                                   expected=f"0..{dataset.num_episodes - 1}")
        self.keys = tuple(default_sample_keys(dataset) if keys is None else keys)
        self.duration = duration
        self.audio = dataset.audio
        base = (schema.EPISODE_INDEX_KEY, schema.FRAME_INDEX_KEY, schema.TIMESTAMP_KEY)
        cols = dataset.columns([*base, *self.keys], self.episodes)
        self._episode = cols.pop(schema.EPISODE_INDEX_KEY).astype(np.int64).reshape(-1)
        self._frame = cols.pop(schema.FRAME_INDEX_KEY).astype(np.int64).reshape(-1)
        self._timestamp = cols.pop(schema.TIMESTAMP_KEY).astype(np.float64).reshape(-1)
        self._columns = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in cols.items()}
        lengths = np.diff(dataset.episode_bounds[self.episodes], axis=1).reshape(-1) if self.episodes else []
        self.episode_from = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self.episode_to = np.cumsum(lengths).astype(np.int64)

    def __len__(self) -> int:
        return len(self._episode)

    def _samples(self, idx: np.ndarray) -> list[dict]:
        audio, pad = self.audio.windows(self._episode[idx], self._timestamp[idx], self.duration)
        out = []
        for j, i in enumerate(idx):
            sample = {
                schema.AUDIO_KEY: torch.from_numpy(audio[j]),
                schema.AUDIO_PAD_KEY: torch.from_numpy(pad[j]),
                schema.EPISODE_INDEX_KEY: int(self._episode[i]),
                schema.FRAME_INDEX_KEY: int(self._frame[i]),
                schema.TIMESTAMP_KEY: float(self._timestamp[i]),
            }
            for k, col in self._columns.items():
                sample[k] = torch.from_numpy(col[i].copy())
            out.append(sample)
        return out

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        return self._samples(np.asarray([i % len(self)]))[0]

    def __getitems__(self, indices: Sequence[int]) -> list[dict]:
        """A whole batch at once: its audio windows are read together."""
        return self._samples(np.asarray(indices, dtype=np.int64) % max(1, len(self)))

    def sampler(self, *, shuffle: bool = True, seed: int = 0, drop_n_first_frames: int = 0,
                drop_n_last_frames: int = 0):
        """LeRobot's episode-aware sampler over this dataset's frames (reproducible per seed and epoch)."""
        from lerobot.datasets.sampler import EpisodeAwareSampler

        return EpisodeAwareSampler(
            self.episode_from.tolist(), self.episode_to.tolist(), shuffle=shuffle, seed=seed,
            drop_n_first_frames=drop_n_first_frames, drop_n_last_frames=drop_n_last_frames,
        )
