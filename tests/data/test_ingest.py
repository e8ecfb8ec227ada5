"""Raw sessions → LeRobot v3.0 dataset with fingertip audio (vibeact.data.ingest)."""

from __future__ import annotations

import gc
import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import soundfile as sf

import vibeact.data.ingest as ingest_module
from vibeact import schema
from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.ingest import ingest
from vibeact.data.meta import VibeactMeta
from vibeact.data.writer import EpisodeData, write_dataset
from vibeact.errors import IngestError, VibeactDataError

REPO = "vibeact-tests/ingest"


def _info(session: Path) -> dict:
    return json.loads((session / "session.json").read_text())


def _edit_json(session: Path, edit) -> None:
    info = _info(session)
    edit(info)
    (session / "session.json").write_text(json.dumps(info))


def _assert_no_dataset(root: Path) -> None:
    """A failed ingest or write leaves neither the root nor a half-written temporary sibling.

    Garbage is collected first: objects of the failed write (LeRobot's writers flush buffered metadata when
    they are collected) must not bring a temporary folder back. Callers drop the ExceptionInfo first.
    """
    gc.collect()
    assert not root.exists()
    assert not list(root.parent.glob(f".{root.name}.writing-*"))


def _staging(root: Path) -> Path:
    return root.with_name(f".{root.name}.ingest")


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _timestamps(ds, episode: int) -> np.ndarray:
    return ds.columns([schema.TIMESTAMP_KEY], [episode])[schema.TIMESTAMP_KEY]


def _check_frames(n: int) -> list[int]:
    """Frame 0, the partly padded frames, the first frame with a full window, the middle and the last."""
    return sorted({k for k in (0, 1, 7, 19, 20, 21, n // 2, n - 1) if 0 <= k < n})


def _assert_same_dataset(a, b) -> None:
    assert (a.num_episodes, a.num_frames) == (b.num_episodes, b.num_frames)
    np.testing.assert_array_equal(a.episode_bounds, b.episode_bounds)
    assert a.episode_tasks() == b.episode_tasks()
    keys = [k for k in a.features if k not in ("index", "task_index")]
    assert keys == [k for k in b.features if k not in ("index", "task_index")]
    ca, cb = a.columns(keys), b.columns(keys)
    for k in keys:
        np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    ea, eb = a.meta.audio_episodes, b.meta.audio_episodes
    assert [(e.file, e.from_timestamp, e.to_timestamp, e.clock_scale) for e in ea] == [
        (e.file, e.from_timestamp, e.to_timestamp, e.clock_scale) for e in eb
    ]
    for e in range(a.num_episodes):
        np.testing.assert_array_equal(a.audio.episode_audio(e), b.audio.episode_audio(e))
        ts = _timestamps(a, e)
        for k in _check_frames(len(ts)):
            wa, pa = a.audio_window(e, float(ts[k]))
            wb, pb = b.audio_window(e, float(ts[k]))
            np.testing.assert_array_equal(wa, wb)
            np.testing.assert_array_equal(pa, pb)


# ── round trip ───────────────────────────────────────────────────────────────────────────────────────


def test_round_trip_counts_and_stock_lerobot(ingested, frame_count):
    from vibeact.data._lerobot import LeRobotDataset

    spans = [(_info(s), j) for s, j in ingested.episode_sources()]
    lengths = [frame_count(info["episodes"][j]) for info, j in spans]
    assert lengths == [121, 121, 151]  # the generated spans, so the checks below are not vacuous

    ds = open_dataset(ingested.repo_id, ingested.root)
    assert ds.num_episodes == len(spans) == ingested.report.episodes
    assert ds.num_frames == sum(lengths) == ingested.report.frames
    assert ds.fps == 100
    assert np.diff(ds.episode_bounds, axis=1).ravel().tolist() == lengths
    assert ds.episode_tasks() == [info["task"] for info, _ in spans]
    assert (ingested.report.sessions, ingested.report.resumed_sessions) == (2, 0)
    assert not _staging(ingested.root).exists()  # staging is removed once the dataset is in place
    for e, n in enumerate(lengths):
        np.testing.assert_allclose(_timestamps(ds, e), np.arange(n) / 100, rtol=0, atol=1e-6)
        fi = ds.columns([schema.FRAME_INDEX_KEY], [e])[schema.FRAME_INDEX_KEY]
        assert fi.tolist() == list(range(n))

    stock = LeRobotDataset(ingested.repo_id, root=ingested.root, video_backend="pyav")
    assert len(stock) == stock.num_frames == sum(lengths)
    assert stock.num_episodes == len(lengths) and stock.fps == 100
    state = ds.columns([schema.STATE_KEY])[schema.STATE_KEY]
    for i in [0, lengths[0] - 1, lengths[0], sum(lengths) - 1]:
        item = stock[i]
        np.testing.assert_array_equal(item[schema.STATE_KEY].numpy(), state[i])
        e = int(np.searchsorted(np.cumsum(lengths), i, side="right"))
        assert int(item[schema.EPISODE_INDEX_KEY]) == e
        assert int(item[schema.FRAME_INDEX_KEY]) == i - int(np.concatenate([[0], np.cumsum(lengths)])[e])
    assert set(stock[0]) >= set(schema.dataset_features(("surface_rig", "cube")))


@pytest.mark.parametrize("episode", [0, 1, 2], ids=["flac24-ep0", "flac24-ep1", "wav16-ep0"])
def test_round_trip_audio_windows_are_bit_exact(ingested, expected_window, episode):
    ds = open_dataset(ingested.repo_id, ingested.root)
    session, j = ingested.episode_sources()[episode]
    ts = _timestamps(ds, episode)
    for k in _check_frames(len(ts)):
        audio, pad = ds.audio_window(episode, float(ts[k]))
        want, want_pad = expected_window(session, j, k)
        assert audio.dtype == np.float32 and audio.shape == (8, 9_600)
        np.testing.assert_array_equal(pad, want_pad, err_msg=f"frame {k}")
        np.testing.assert_array_equal(audio, want, err_msg=f"frame {k}")
    # frame 0 has only padding; the window of frame 20 (200 ms in) is the first without any
    assert ds.audio_window(episode, float(ts[0]))[1].all()
    assert not ds.audio_window(episode, float(ts[20]))[1].any()
    assert ds.audio_window(episode, float(ts[19]))[1].sum() == 480  # one frame (10 ms) short of 200 ms
    assert np.abs(ds.audio_window(episode, float(ts[-1]))[0]).max() > 0


def test_round_trip_audio_files_keep_their_bit_depth(ingested):
    meta = VibeactMeta.load(ingested.root)
    assert meta.audio["bit_depth"] == [16, 24] and meta.audio["sample_rate"] == 48_000
    files = sorted({ep.file for ep in meta.audio_episodes})
    assert len(files) == 2
    flac_src, wav_src = (s / _info(s)["audio"]["file"] for s in ingested.sessions)
    # the FLAC recording is carried byte for byte, the WAV one is transcoded to FLAC at 16 bits
    assert (ingested.root / files[0]).read_bytes() == flac_src.read_bytes()
    info = sf.info(str(ingested.root / files[1]))
    assert (info.format, info.subtype, info.channels, info.samplerate) == ("FLAC", "PCM_16", 8, 48_000)
    np.testing.assert_array_equal(sf.read(ingested.root / files[1], dtype="int16")[0],
                                  sf.read(wav_src, dtype="int16")[0])
    assert [s["audio"]["transcoded"] for s in meta.sessions] == [False, True]
    assert [s["session_id"] for s in meta.sessions] == ["flac24", "wav16"]
    assert [s["episodes"] for s in meta.sessions] == [[0, 1], [2]]


def test_clock_drift_moves_the_windows(tmp_path, expected_window):
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=1, seed=3, audio_offset_s=0.02)
    _edit_json(s, lambda info: info["clock"].update(audio_drift_ppm=400.0))
    ingest([s], REPO, tmp_path / "ds", progress=False)
    ds = open_dataset(REPO, tmp_path / "ds")
    assert ds.meta.audio_episodes[0].clock_scale == pytest.approx(1.0004)
    span = _info(s)["episodes"][0]
    assert ds.meta.audio_episodes[0].from_timestamp == pytest.approx(span["start"] * 1.0004 + 0.02)
    ts = _timestamps(ds, 0)
    for k in _check_frames(len(ts)):
        audio, pad = ds.audio_window(0, float(ts[k]))
        want, want_pad = expected_window(s, 0, k)
        np.testing.assert_array_equal(pad, want_pad)
        np.testing.assert_array_equal(audio, want)


# ── robot states on the frame clock ────────────────────────────────────────────────────────────────


def _yaw(q: np.ndarray) -> np.ndarray:
    return 2 * np.arctan2(q[:, 3], q[:, 0])


def test_states_are_interpolated_onto_the_frame_clock(tmp_path):
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=2, seed=7)
    rng = np.random.default_rng(11)
    J = schema.NUM_JOINTS

    # robot log at an odd, jittered rate: positions and velocities linear in time, commands held at 20 Hz
    t = np.arange(475) / 237.0
    t[1:-1] += rng.uniform(-4e-4, 4e-4, len(t) - 2)
    a, b = rng.uniform(-1, 1, J), rng.uniform(-0.5, 0.5, J)
    c, d = rng.uniform(-1, 1, J), rng.uniform(-0.5, 0.5, J)
    steps = rng.uniform(-0.3, 0.3, (41, J))
    target = steps[np.floor(t * 20).astype(int)]
    log = {"timestamp": t}
    for q, arr in (("pos", a + b * t[:, None]), ("vel", c + d * t[:, None]), ("target", target)):
        log.update(dict(zip(schema.raw_joint_columns(q), arr.T, strict=True)))
    pd.DataFrame(log).to_parquet(s / "robot_states.parquet")

    # mocap: the cube moves linearly and turns about z at 20 rad/s, logged at 25 Hz, signs alternating
    omega = 20.0
    tm = np.arange(51) / 25.0
    yaw = omega * tm
    quat = np.stack([np.cos(yaw / 2), 0 * tm, 0 * tm, np.sin(yaw / 2)], axis=1)
    quat[1::2] *= -1
    pos = np.stack([0.5 + 0.1 * tm, -0.2 * tm, 0.05 + 0.3 * tm], axis=1)
    pd.DataFrame({"timestamp": tm, **dict(zip(schema.raw_pose_columns("cube"), np.concatenate(
        [pos, quat], axis=1).T, strict=True))}).to_parquet(s / "object_poses.parquet")

    # truth: contact flags held, forces linear
    tt = np.arange(0, 287) / 143.0
    contact = (np.floor(tt[:, None] * 7 + np.arange(4)) % 2).astype(float)
    force = 1.0 + 2.0 * tt[:, None] + np.arange(4)
    truth = {"timestamp": tt}
    for q, arr in (("contact", contact), ("normal_force", force), ("slip_speed", 0.01 * force)):
        truth.update(dict(zip(schema.raw_truth_columns(q), arr.T, strict=True)))
    pd.DataFrame(truth).to_parquet(s / "truth.parquet")

    fixed = [0.4, -0.1, 0.02, 0.9, 0.0, 0.0, 0.42]

    def edit(info):
        info["objects"][0]["pose"] = fixed
        info["truth"] = {"file": "truth.parquet"}

    _edit_json(s, edit)
    ingest([s], REPO, tmp_path / "ds", progress=False)
    ds = open_dataset(REPO, tmp_path / "ds")
    assert ds.objects == ("surface_rig", "cube")

    for e, span in enumerate(_info(s)["episodes"]):
        cols = ds.episode_columns(e)
        n = len(cols[schema.STATE_KEY])
        tau = np.array([span["start"] + k / 100 for k in range(n)])
        np.testing.assert_allclose(cols[schema.STATE_KEY], a + b * tau[:, None], rtol=0, atol=2e-6)
        np.testing.assert_allclose(cols[schema.VELOCITY_KEY], c + d * tau[:, None], rtol=0, atol=2e-6)
        last = np.array([np.flatnonzero(t <= x)[-1] for x in tau])  # last command sent at or before
        want_action = target[last].astype(np.float32)
        np.testing.assert_array_equal(cols[schema.ACTION_KEY], want_action)
        lin = np.stack([np.interp(tau, t, target[:, j]) for j in range(J)], axis=1)
        assert np.abs(lin - want_action).max() > 1e-2  # the log tells hold from linear interpolation

        cube = cols[schema.object_pose_key("cube")]
        np.testing.assert_allclose(cube[:, :3], np.stack([0.5 + 0.1 * tau, -0.2 * tau, 0.05 + 0.3 * tau], 1),
                                   rtol=0, atol=2e-6)
        np.testing.assert_allclose(np.linalg.norm(cube[:, 3:], axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(cube[:, 4:6], 0.0, atol=1e-6)
        err = (_yaw(cube[:, 3:].astype(np.float64)) - omega * tau + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(err, 0.0, atol=2e-5)  # slerp at 0, 1/4, 1/2, 3/4 of each log interval
        frac = np.round((tau * 25) % 1, 6)
        assert {0.25, 0.5, 0.75} <= set(frac.tolist())

        rig = cols[schema.object_pose_key("surface_rig")]
        want_rig = np.array(fixed)
        want_rig[3:] /= np.linalg.norm(want_rig[3:])
        np.testing.assert_allclose(rig, np.broadcast_to(want_rig, rig.shape), rtol=0, atol=1e-7)
        assert (rig == rig[0]).all()

        last_truth = np.array([np.flatnonzero(tt <= x)[-1] for x in tau])
        np.testing.assert_array_equal(cols[schema.TRUTH_CONTACT_KEY], contact[last_truth])
        np.testing.assert_allclose(cols[schema.TRUTH_NORMAL_FORCE_KEY],
                                   1.0 + 2.0 * tau[:, None] + np.arange(4), rtol=0, atol=4e-6)


# ── bad inputs ─────────────────────────────────────────────────────────────────────────────────────


def _rewrite_audio(path: Path, fn) -> None:
    info = sf.info(str(path))
    data = sf.read(path, dtype="int32", always_2d=True)[0]
    data, rate, subtype = fn(data, info.samplerate, info.subtype)
    sf.write(path, data, rate, subtype=subtype, format=info.format)


def _robot(edit):
    def mutate(s: Path) -> None:
        df = pd.read_parquet(s / "robot_states.parquet")
        edit(df)
        df.to_parquet(s / "robot_states.parquet")

    return mutate


def _swap_rows(df):
    t = df["timestamp"].to_numpy().copy()
    t[100], t[101] = t[101], t[100]
    df["timestamp"] = t


def _dup_row(df):
    t = df["timestamp"].to_numpy().copy()
    t[101] = t[100]
    df["timestamp"] = t


def _nan_in(col, row, value):
    def edit(df):
        df.loc[row, col] = value

    return edit


def _drop_column(df):
    df.drop(columns=["hand.mf_pip.vel"], inplace=True)


def _six_channels(s):
    _rewrite_audio(s / "audio.flac", lambda x, r, st: (x[:, :6], r, st))


def _rate_44100(s):
    _rewrite_audio(s / "audio.flac", lambda x, r, st: (x, 44_100, st))


def _short_audio(s):
    _rewrite_audio(s / "audio.flac", lambda x, r, st: (x[: len(x) // 2], r, st))


def _cut_in_half(name):
    def mutate(s):
        data = (s / name).read_bytes()
        (s / name).write_bytes(data[: len(data) // 2])

    return mutate


def _float_wav_with_nan(s):
    x = sf.read(s / "audio.wav", dtype="float64")[0]
    x[31_337, 6] = np.nan
    sf.write(s / "audio.wav", x, 48_000, subtype="FLOAT")


def _json(edit):
    return lambda s: _edit_json(s, edit)


BAD_INPUTS = {
    # name: (audio format, mutate, file, episode, field, words in the message)
    "wrong_channel_count": ("flac", _six_channels, "audio.flac", None, "audio.channels", "channel count"),
    "rate_other_than_declared": ("flac", _rate_44100, "audio.flac", None, "audio.sample_rate", "44100 Hz"),
    "declared_rate_not_48k": ("flac", _json(lambda i: i["audio"].update(sample_rate=44_100)), "session.json",
                              None, "audio.sample_rate", "44100 Hz"),
    "non_monotonic_timestamps": ("flac", _robot(_swap_rows), "robot_states.parquet", None, "timestamp",
                                 "non-monotonic timestamps at row 101"),
    "duplicate_timestamps": ("flac", _robot(_dup_row), "robot_states.parquet", None, "timestamp",
                             "duplicate timestamps at row 101"),
    "nan_in_robot_log": ("flac", _robot(_nan_in("arm.joint5.pos", 222, np.nan)), "robot_states.parquet", None,
                         "arm.joint5.pos", "row 222"),
    "inf_in_robot_log": ("flac", _robot(_nan_in("hand.th_cmc.target", 17, -np.inf)), "robot_states.parquet",
                         None, "hand.th_cmc.target", "row 17"),
    "nan_in_float_wav": ("wav", _float_wav_with_nan, "audio.wav", None, "audio sample 31337", "NaN"),
    "missing_columns": ("flac", _robot(_drop_column), "robot_states.parquet", None, "hand.mf_pip.vel",
                        "missing columns"),
    "audio_shorter_than_log": ("flac", _short_audio, "audio.flac", None, "audio.frames", "shorter"),
    "clock_offset_beyond_tolerance": ("flac", _json(lambda i: i["clock"].update(audio_offset_s=1.25)),
                                      "session.json", None, "clock.audio_offset_s", "tolerance"),
    "audio_starts_after_episode": ("flac", _json(lambda i: i["clock"].update(audio_offset_s=-0.3)),
                                   "audio.flac", 0, "clock.audio_offset_s", "after the episode begins"),
    "truncated_flac": ("flac", _cut_in_half("audio.flac"), "audio.flac", None, "audio", "truncated"),
    "truncated_wav": ("wav", _cut_in_half("audio.wav"), "audio.wav", None, "audio.frames", "truncated"),
    "empty_episode": ("flac", _json(lambda i: i["episodes"][1].update(end=i["episodes"][1]["start"])),
                      "session.json", 1, "episodes.end", "empty episode"),
    "episode_ends_before_start": ("flac", _json(lambda i: i["episodes"][0].update(end=0.1)), "session.json", 0,
                                  "episodes.end", "empty episode"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_refused_and_leaves_no_dataset(tmp_path, case):
    fmt, mutate, file, episode, field, words = BAD_INPUTS[case]
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=2, seed=5, audio_format=fmt)
    mutate(s)
    root = tmp_path / "out" / "ds"
    with pytest.raises(VibeactDataError) as err:
        ingest([s], REPO, root, progress=False)
    msg = str(err.value)
    assert str(s / file) in msg, msg
    assert err.value.field == field and f"field '{field}'" in msg, msg
    assert words in msg, msg
    if episode is None:
        assert err.value.episode is None and not re.search(r": episode \d+: ", msg), msg
    else:
        assert err.value.episode == episode and f"episode {episode}" in msg, msg
    _assert_no_dataset(root)
    staging = _staging(root)
    assert not list(staging.glob("session-*"))  # neither a staged session nor its temporary folder


def test_clipped_audio_warns_with_the_fraction_and_ingests(tmp_path):
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=1, seed=6, bits=16)
    clipped = [0.0]

    def clip(x, rate, subtype):
        x = x.copy()
        x[1_000:1_250, 3] = 32767 << 16
        x[5_000:5_050, 0] = -32768 << 16
        clipped[0] = np.count_nonzero((x == 32767 << 16) | (x == -32768 << 16)) / x.size
        return x, rate, subtype

    _rewrite_audio(s / "audio.flac", clip)
    root = tmp_path / "ds"
    with pytest.warns(UserWarning, match=re.escape(f"{clipped[0]:.4%}")) as rec:
        report = ingest([s], REPO, root, progress=False)
    assert any(str(s) in str(w.message) and "clipped" in str(w.message) for w in rec)
    assert root.exists() and report.frames > 0
    assert any(f"{clipped[0]:.4%}" in w for w in report.warnings)
    meta = VibeactMeta.load(root)
    assert meta.sessions[0]["audio"]["clipped_fraction"] == pytest.approx(clipped[0])


def test_clipped_warning_is_repeated_when_a_clipped_session_is_resumed(tmp_path):
    raw = tmp_path / "raw"
    a = write_example_session(raw / "a", seconds=2.0, episodes=1, seed=1, bits=16)
    b = write_example_session(raw / "b", seconds=2.0, episodes=1, seed=2)
    _rewrite_audio(a / "audio.flac", lambda x, r, st: (np.where(np.arange(len(x))[:, None] < 480, 32767 << 16, x),
                                                         r, st))
    x = sf.read(a / "audio.flac", dtype="int16")[0]
    frac = np.count_nonzero((x == 32767) | (x == -32768)) / x.size
    assert frac >= 480 * 8 / x.size
    _robot(_nan_in("arm.joint2.vel", 8, np.nan))(b)
    root = tmp_path / "ds"
    with pytest.warns(UserWarning, match=re.escape(f"{frac:.4%}")), pytest.raises(IngestError, match="NaN"):
        ingest([raw], REPO, root, progress=False)
    write_example_session(b, seconds=2.0, episodes=1, seed=2)
    with pytest.warns(UserWarning, match=re.escape(f"{frac:.4%}")):
        report = ingest([raw], REPO, root, progress=False)
    assert report.resumed_sessions == 1 and len(report.warnings) == 1


def test_clipped_fraction_is_reported_per_session(ingested):
    meta = VibeactMeta.load(ingested.root)
    for s, stored in zip(ingested.sessions, meta.sessions, strict=True):
        x = sf.read(s / _info(s)["audio"]["file"], dtype="int32")[0] >> 8
        full = 2 ** 23 if stored["audio"]["bit_depth"] == 24 else 2 ** 15
        x = x >> (8 if full == 2 ** 15 else 0)
        n = np.count_nonzero((x >= full - 1) | (x <= -full))
        assert stored["audio"]["clipped_fraction"] == pytest.approx(n / x.size)
    assert len(ingested.report.warnings) == sum(s["audio"]["clipped_fraction"] > 0 for s in meta.sessions)


def test_sessions_tracking_other_objects_are_refused(tmp_path):
    a = write_example_session(tmp_path / "raw" / "a", seconds=2.0, episodes=1, seed=1)
    b = write_example_session(tmp_path / "raw" / "b", seconds=2.0, episodes=1, seed=2)
    _edit_json(b, lambda i: i.update(objects=i["objects"][:1]))
    root = tmp_path / "ds"
    with pytest.raises(IngestError, match="same objects") as err:
        ingest([a, b], REPO, root, progress=False)
    assert str(b / "session.json") in str(err.value) and err.value.field == "objects"
    _assert_no_dataset(root)


def test_no_sessions(tmp_path):
    with pytest.raises(IngestError, match="no session"):
        ingest([], REPO, tmp_path / "ds", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(IngestError, match="no session.json") as err:
        ingest([tmp_path / "empty"], REPO, tmp_path / "ds", progress=False)
    assert str(tmp_path / "empty") in str(err.value)
    _assert_no_dataset(tmp_path / "ds")


def _fail_after_first_episode(monkeypatch):
    real = ingest_module._staged_episodes

    def failing(staging, staged):
        it = real(staging, staged)
        yield next(it)
        raise OSError("disk full")

    monkeypatch.setattr(ingest_module, "_staged_episodes", failing)
    return real


def test_failure_while_assembling_keeps_the_staged_sessions_and_resumes(tmp_path, monkeypatch):
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=2, seed=8)
    root = tmp_path / "ds"
    real = _fail_after_first_episode(monkeypatch)
    with pytest.raises(OSError, match="disk full"):
        ingest([s], REPO, root, progress=False)
    assert not root.exists()
    assert (_staging(root) / "session-0000" / "staged.json").exists()
    monkeypatch.setattr(ingest_module, "_staged_episodes", real)
    report = ingest([s], REPO, root, progress=False)
    assert report.resumed_sessions == 1 and open_dataset(REPO, root).num_episodes == 2
    assert not _staging(root).exists()


def test_failure_while_assembling_leaves_no_temporary_root(tmp_path, monkeypatch):
    s = write_example_session(tmp_path / "raw" / "s", seconds=2.0, episodes=2, seed=8)
    root = tmp_path / "ds"
    _fail_after_first_episode(monkeypatch)
    with pytest.raises(OSError, match="disk full"):
        ingest([s], REPO, root, progress=False)
    _assert_no_dataset(root)


# ── interrupted multi-session ingest and resume ─────────────────────────────────────────────────────


def _write_sessions(raw: Path, seeds=(20, 21, 22)) -> list[Path]:
    return [write_example_session(raw / f"s{i}", seconds=2.0, episodes=1 + i % 2, seed=seed, session_id=f"s{i}")
            for i, seed in enumerate(seeds)]


def _count_stagings(monkeypatch) -> list[Path]:
    calls: list[Path] = []
    real = ingest_module._stage_session

    def counting(session_dir, *args, **kwargs):
        calls.append(Path(session_dir))
        return real(session_dir, *args, **kwargs)

    monkeypatch.setattr(ingest_module, "_stage_session", counting)
    return calls


def test_resume_after_a_bad_session_reuses_the_staged_ones(tmp_path, monkeypatch, expected_window):
    raw = tmp_path / "raw"
    sessions = _write_sessions(raw)
    _cut_in_half("audio.flac")(sessions[2])
    root = tmp_path / "ds"
    with pytest.raises(VibeactDataError, match="truncated") as err:
        ingest([raw], REPO, root, progress=False)
    assert str(sessions[2] / "audio.flac") in str(err.value)
    _assert_no_dataset(root)
    staging = _staging(root)
    assert sorted(p.name for p in staging.iterdir()) == ["plan.json", "session-0000", "session-0001"]
    for i in (0, 1):
        staged = json.loads((staging / f"session-{i:04d}" / "staged.json").read_text())
        assert staged["session_id"] == f"s{i}" and staged["source"] == str(sessions[i].resolve())
        assert (staging / f"session-{i:04d}" / "audio.flac").exists()

    write_example_session(sessions[2], seconds=2.0, episodes=1, seed=22, session_id="s2")  # fixed
    calls = _count_stagings(monkeypatch)
    report = ingest([raw], REPO, root, progress=False)
    assert report.resumed_sessions == 2 and report.sessions == 3
    assert calls == [sessions[2]]  # only the changed session was read again
    assert not staging.exists()

    one_go = tmp_path / "one_go"
    assert ingest([raw], REPO, one_go, progress=False).resumed_sessions == 0
    resumed, fresh = open_dataset(REPO, root), open_dataset(REPO, one_go)
    assert resumed.num_episodes == 1 + 2 + 1
    _assert_same_dataset(resumed, fresh)
    # and the last episode is the fixed session's audio
    ts = _timestamps(resumed, 3)
    audio, pad = resumed.audio_window(3, float(ts[-1]))
    want, want_pad = expected_window(sessions[2], 0, len(ts) - 1)
    np.testing.assert_array_equal(audio, want)
    np.testing.assert_array_equal(pad, want_pad)


def test_resume_restages_a_session_changed_since_it_was_staged(tmp_path, monkeypatch, expected_window):
    raw = tmp_path / "raw"
    sessions = _write_sessions(raw)
    _edit_json(sessions[2], lambda i: i["clock"].update(audio_offset_s=3.0))  # bad
    root = tmp_path / "ds"
    with pytest.raises(IngestError, match="tolerance"):
        ingest([raw], REPO, root, progress=False)
    assert (_staging(root) / "session-0001" / "staged.json").exists()

    write_example_session(sessions[0], seconds=2.0, episodes=1, seed=99, session_id="s0")  # other recording
    _edit_json(sessions[2], lambda i: i["clock"].update(audio_offset_s=0.013))  # fixed
    calls = _count_stagings(monkeypatch)
    report = ingest([raw], REPO, root, progress=False)
    assert report.resumed_sessions == 1
    assert calls == [sessions[0], sessions[2]]
    ds = open_dataset(REPO, root)
    _assert_same_dataset(ds, open_dataset(REPO, _one_go(raw, tmp_path)))
    ts = _timestamps(ds, 0)
    audio, _ = ds.audio_window(0, float(ts[-1]))
    np.testing.assert_array_equal(audio, expected_window(sessions[0], 0, len(ts) - 1)[0])


def _one_go(raw: Path, tmp_path: Path) -> Path:
    root = tmp_path / "one_go"
    ingest([raw], REPO, root, progress=False)
    return root


def test_resume_with_other_settings_is_refused(tmp_path):
    raw = tmp_path / "raw"
    sessions = _write_sessions(raw)
    _robot(_nan_in("arm.joint1.pos", 3, np.nan))(sessions[2])
    root = tmp_path / "ds"
    with pytest.raises(IngestError, match="NaN"):
        ingest([raw], REPO, root, progress=False)
    with pytest.raises(IngestError, match="other settings") as err:
        ingest([raw], REPO, root, fps=50, progress=False)
    assert str(_staging(root) / "plan.json") in str(err.value) and err.value.field == "plan.json"
    assert (_staging(root) / "session-0001" / "staged.json").exists()  # nothing was thrown away
    _assert_no_dataset(root)


def test_keyboard_interrupt_then_resume(tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    _write_sessions(raw)
    root = tmp_path / "ds"
    real = ingest_module._stage_session
    calls: list[Path] = []

    def interrupted(session_dir, *args, **kwargs):
        calls.append(Path(session_dir))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(session_dir, *args, **kwargs)

    monkeypatch.setattr(ingest_module, "_stage_session", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ingest([raw], REPO, root, progress=False)
    _assert_no_dataset(root)
    assert sorted(p.name for p in _staging(root).iterdir()) == ["plan.json", "session-0000"]
    monkeypatch.setattr(ingest_module, "_stage_session", real)

    calls_after = _count_stagings(monkeypatch)
    report = ingest([raw], REPO, root, progress=False)
    assert report.resumed_sessions == 1 and [p.name for p in calls_after] == ["s1", "s2"]
    _assert_same_dataset(open_dataset(REPO, root), open_dataset(REPO, _one_go(raw, tmp_path)))


def test_interrupt_inside_staging_leaves_no_partial_session(tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    _write_sessions(raw)
    root = tmp_path / "ds"
    real = ingest_module._episode_columns
    calls = [0]

    def interrupted(session, fps):  # runs after the session's audio was written to its temporary folder
        calls[0] += 1
        if calls[0] == 2:
            raise KeyboardInterrupt
        return real(session, fps)

    monkeypatch.setattr(ingest_module, "_episode_columns", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ingest([raw], REPO, root, progress=False)
    assert sorted(p.name for p in _staging(root).iterdir()) == ["plan.json", "session-0000"]
    monkeypatch.setattr(ingest_module, "_episode_columns", real)
    report = ingest([raw], REPO, root, progress=False)
    assert (report.resumed_sessions, report.episodes) == (1, 4)


# ── atomicity ────────────────────────────────────────────────────────────────────────────────────────


@pytest.fixture
def existing(ingested, tmp_path) -> Path:
    root = tmp_path / "existing"
    shutil.copytree(ingested.root, root)
    return root


def test_ingest_into_an_existing_root_is_refused(existing, ingested):
    before = _snapshot(existing)
    with pytest.raises(FileExistsError, match=re.escape(str(existing))):
        ingest(list(ingested.sessions), ingested.repo_id, existing, progress=False)
    assert _snapshot(existing) == before
    assert not _staging(existing).exists()
    assert not list(existing.parent.glob(f".{existing.name}.writing-*"))
    assert open_dataset(ingested.repo_id, existing).num_frames == ingested.report.frames


def test_write_dataset_into_an_existing_root_is_refused(existing, ingested):
    before = _snapshot(existing)
    consumed = []

    def episodes():
        consumed.append(True)
        yield from ()

    with pytest.raises(FileExistsError):
        write_dataset(existing, ingested.repo_id, schema.dataset_features(), episodes(), VibeactMeta())
    assert _snapshot(existing) == before and not consumed
    assert not list(existing.parent.glob(f".{existing.name}.writing-*"))


def test_write_dataset_failure_leaves_nothing(tmp_path, ingested):
    audio = tmp_path / "a.flac"
    shutil.copyfile(ingested.sessions[0] / "audio.flac", audio)
    n = 30

    def episode(action_dim: int) -> EpisodeData:
        cols = {schema.STATE_KEY: np.zeros((n, 23)), schema.VELOCITY_KEY: np.zeros((n, 23)),
                schema.ACTION_KEY: np.zeros((n, action_dim))}
        return EpisodeData("task", cols, audio, 0.1, 0.1 + (n - 1) / 100, source="test-source")

    root = tmp_path / "ds"
    with pytest.raises(VibeactDataError) as err:
        write_dataset(root, REPO, schema.dataset_features(), [episode(23), episode(22)], VibeactMeta())
    assert "episode 1" in str(err.value) and err.value.field == schema.ACTION_KEY
    assert "test-source" in str(err.value)
    del err
    assert sf.info(str(audio)).frames > 0  # the linked source survives the cleanup
    _assert_no_dataset(root)
