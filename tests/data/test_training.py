import numpy as np
import pytest
import torch

from vibeact import schema
from vibeact.data.training import AudioWindowDataset, split_episodes


def test_split_episodes_is_disjoint_complete_and_seeded():
    train, val = split_episodes(10, val_fraction=0.2, seed=3)
    assert sorted(train + val) == list(range(10))
    assert not set(train) & set(val)
    assert len(val) == 2
    assert split_episodes(10, 0.2, seed=3) == (train, val)
    assert any(split_episodes(10, 0.2, seed=s)[1] != val for s in range(4, 10))
    # tiny datasets still get one validation episode and keep one for training
    assert [len(x) for x in split_episodes([7, 9], 0.1)] == [1, 1]
    with pytest.raises(ValueError):
        split_episodes(4, 1.0)


def test_samples_match_dataset(two_sessions):
    ds = two_sessions
    eps = [1, 2]
    windows = AudioWindowDataset(ds, eps)
    lengths = np.diff(ds.episode_bounds[eps], axis=1).sum()
    assert len(windows) == lengths
    assert schema.TRUTH_CONTACT_KEY in windows.keys
    state = ds.columns([schema.STATE_KEY], eps)[schema.STATE_KEY]
    for i in [0, 5, len(windows) - 1]:
        s = windows[i]
        assert s[schema.EPISODE_INDEX_KEY] in eps
        audio, pad = ds.audio_window(s[schema.EPISODE_INDEX_KEY], s[schema.TIMESTAMP_KEY])
        assert torch.equal(s[schema.AUDIO_KEY], torch.from_numpy(audio))
        assert torch.equal(s[schema.AUDIO_PAD_KEY], torch.from_numpy(pad))
        assert torch.equal(s[schema.STATE_KEY], torch.from_numpy(state[i]))
    first = windows[0]
    assert first[schema.FRAME_INDEX_KEY] == 0 and first[schema.AUDIO_PAD_KEY].any()
    batch = windows.__getitems__([3, 0, 3, len(windows) - 1])
    for j, i in enumerate([3, 0, 3, len(windows) - 1]):
        single = windows[i]
        assert all(torch.equal(torch.as_tensor(batch[j][k]), torch.as_tensor(single[k])) for k in single)


def test_bad_episode_is_named(two_sessions):
    with pytest.raises(ValueError, match="episode 9"):
        AudioWindowDataset(two_sessions, [0, 9])


def test_sampler_covers_each_frame_once_and_loader_workers(two_sessions):
    train, _ = split_episodes(two_sessions.num_episodes, 0.25, seed=0)
    windows = AudioWindowDataset(two_sessions, train, keys=[schema.STATE_KEY, schema.TRUTH_SLIP_SPEED_KEY])
    order = list(windows.sampler(shuffle=True, seed=1))
    assert sorted(order) == list(range(len(windows)))
    assert order != sorted(order)
    assert order == list(windows.sampler(shuffle=True, seed=1))  # reproducible per seed (first epoch)
    loader = torch.utils.data.DataLoader(windows, batch_size=16, sampler=windows.sampler(seed=0), num_workers=2)
    seen = 0
    for batch in loader:
        assert batch[schema.AUDIO_KEY].shape[1:] == (8, 9600)
        assert batch[schema.AUDIO_KEY].dtype == torch.float32
        assert set(batch[schema.EPISODE_INDEX_KEY].tolist()) <= set(train)
        assert batch[schema.TRUTH_SLIP_SPEED_KEY].shape[1:] == (4,)
        seen += len(batch[schema.AUDIO_KEY])
    assert seen == len(windows)
