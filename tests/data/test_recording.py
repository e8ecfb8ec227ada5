"""Raw session checks and interpolation onto the frame clock (vibeact.data.recording)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vibeact import schema
from vibeact.data.example import write_example_session
from vibeact.data.recording import (
    EpisodeSpan,
    frame_times,
    interp_hold,
    interp_linear,
    interp_pose,
    load_session,
)
from vibeact.errors import IngestError


@pytest.fixture
def session(tmp_path) -> Path:
    return write_example_session(tmp_path / "s", seconds=2.0, episodes=2, seed=4)


def _edit_json(d: Path, edit) -> None:
    p = d / "session.json"
    info = json.loads(p.read_text())
    edit(info)
    p.write_text(json.dumps(info))


def _edit_table(path: Path, edit) -> None:
    df = pd.read_parquet(path)
    df = edit(df)
    df.to_parquet(path)


# ── a good session ─────────────────────────────────────────────────────────────────────────────────


def test_load_example_session(session):
    info = json.loads((session / "session.json").read_text())
    s = load_session(session)
    assert s.session_id == info["session_id"]
    assert s.audio_file == session / info["audio"]["file"]
    assert s.audio_offset_s == info["clock"]["audio_offset_s"] and s.audio_drift_ppm == 0.0
    assert [(e.start, e.end, e.task) for e in s.episodes] == [
        (e["start"], e["end"], info["task"]) for e in info["episodes"]
    ]
    robot = pd.read_parquet(session / "robot_states.parquet")
    np.testing.assert_array_equal(s.robot.t, robot["timestamp"].to_numpy())
    assert s.robot.columns["pos"].shape == (len(robot), schema.NUM_JOINTS)
    np.testing.assert_array_equal(s.robot.columns["target"][:, 9], robot[f"{schema.JOINTS[9]}.target"])
    assert [o.name for o in s.objects] == ["surface_rig", "cube"]
    assert s.objects[1].log.columns["pose"].shape[1] == 7
    assert s.audio_time(1.0) == pytest.approx(1.0 + info["clock"]["audio_offset_s"])


def test_per_episode_task_and_drift(session):
    def edit(info):
        info["episodes"][1]["task"] = "slide"
        info["clock"]["audio_drift_ppm"] = 250.0

    _edit_json(session, edit)
    s = load_session(session)
    assert [e.task for e in s.episodes] == [s.info["task"], "slide"]
    assert s.clock_scale == 1.0 + 250e-6
    assert s.audio_time(2.0) == pytest.approx(2.0 * (1 + 250e-6) + s.audio_offset_s, abs=1e-12)


# ── bad sessions: each error names the file, the episode (where one applies) and the field ──────────


def _json_case(edit):
    return lambda d: _edit_json(d, edit)


def _set(path: str, value):
    def edit(info):
        node = info
        *parents, last = path.split(".")
        for p in parents:
            node = node[p] if not p.isdigit() else node[int(p)]
        if last.isdigit():
            node[int(last)] = value
        elif value is _DELETE:
            del node[last]
        else:
            node[last] = value

    return _json_case(edit)


_DELETE = object()


def _robot_case(edit):
    return lambda d: _edit_table(d / "robot_states.parquet", edit)


def _mocap_case(edit):
    return lambda d: _edit_table(d / "object_poses.parquet", edit)


def _drop(col):
    return lambda df: df.drop(columns=[col])


def _put(col, row, value):
    def edit(df):
        df.loc[row, col] = value
        return df

    return edit


def _swap_times(df):
    t = df["timestamp"].to_numpy().copy()
    t[40], t[41] = t[41], t[40]
    df["timestamp"] = t
    return df


def _dup_time(df):
    t = df["timestamp"].to_numpy().copy()
    t[41] = t[40]
    df["timestamp"] = t
    return df


BAD_SESSIONS = {
    # name: (mutate, file, episode, field, words in the message)
    "format_version": (_set("format_version", 2), "session.json", None, "format_version", "unsupported"),
    "missing_session_id": (_set("session_id", _DELETE), "session.json", None, "session_id", "missing"),
    "wrong_type": (_set("clock.audio_offset_s", "0.01"), "session.json", None, "clock.audio_offset_s",
                   "wrong type"),
    "declared_rate": (_set("audio.sample_rate", 44_100), "session.json", None, "audio.sample_rate", "44100"),
    "mic_layout": (_set("audio.channels", list(reversed(schema.MICROPHONES))), "session.json", None,
                   "audio.channels", "layout"),
    "audio_missing": (_set("audio.file", "nope.flac"), "nope.flac", None, "audio.file", "missing"),
    "clock_offset": (_set("clock.audio_offset_s", 1.5), "session.json", None, "clock.audio_offset_s",
                     "tolerance"),
    "clock_drift": (_set("clock.audio_drift_ppm", 5000.0), "session.json", None, "clock.audio_drift_ppm",
                    "tolerance"),
    "robot_log_missing": (_set("robot_log.file", "missing.parquet"), "missing.parquet", None, "file", "missing"),
    "robot_log_format": (_set("robot_log.file", "session.json"), "session.json", None, "file", "format"),
    "no_episodes": (_set("episodes", []), "session.json", None, "episodes", "no episodes"),
    "empty_episode": (_set("episodes.1.end", 1.0), "session.json", 1, "episodes.end", "empty episode"),
    "negative_episode": (_set("episodes.0.end", 0.1), "session.json", 0, "episodes.end", "empty episode"),
    "overlap": (_set("episodes.1.start", 0.8), "session.json", 1, "episodes.start", "overlap"),
    "outside_robot_log": (_set("episodes.1.end", 2.5), "robot_states.parquet", 1, "timestamp", "robot log"),
    "unknown_tracking": (_set("objects.1.tracking", "vision"), "session.json", None, "objects[1].tracking",
                         "unknown"),
    "bad_fixed_pose": (_set("objects.0.pose", [0, 0, 0, 1]), "session.json", None, "objects[0].pose", "pose"),
    "non_unit_quat": (_set("objects.0.pose", [0, 0, 0, 2, 0, 0, 0]), "session.json", None, "objects[0].pose",
                      "unit"),
    "bad_object_name": (_set("objects.0.name", "surface rig"), "session.json", None, "objects[0].name", "name"),
    "duplicate_objects": (_set("objects.1", {"name": "surface_rig", "tracking": "fixed",
                                             "pose": [0, 0, 0, 1, 0, 0, 0]}), "session.json", None, "objects",
                          "duplicate"),
    "episode_missing_end": (_set("episodes.1.end", _DELETE), "session.json", 1, "episodes.end", "missing field"),
    "episode_not_an_object": (_set("episodes.0", 3), "session.json", 0, "episodes", "wrong type"),
    "episode_start_wrong_type": (_set("episodes.1.start", "1.0"), "session.json", 1, "episodes.start",
                                 "wrong type"),
    "object_missing_tracking": (_set("objects.1.tracking", _DELETE), "session.json", None,
                                "objects[1].tracking", "missing field"),
    "nan_offset": (_set("clock.audio_offset_s", float("nan")), "session.json", None, "clock.audio_offset_s",
                   "finite"),
    "inf_drift": (_set("clock.audio_drift_ppm", float("inf")), "session.json", None, "clock.audio_drift_ppm",
                  "finite"),
    "non_monotonic": (_robot_case(_swap_times), "robot_states.parquet", None, "timestamp", "non-monotonic"),
    "duplicate_time": (_robot_case(_dup_time), "robot_states.parquet", None, "timestamp", "duplicate"),
    "nan_pos": (_robot_case(_put("arm.joint3.pos", 57, np.nan)), "robot_states.parquet", None, "arm.joint3.pos",
                "row 57"),
    "inf_vel": (_robot_case(_put("hand.th_ipl.vel", 3, np.inf)), "robot_states.parquet", None, "hand.th_ipl.vel",
                "row 3"),
    "nan_time": (_robot_case(_put("timestamp", 9, np.nan)), "robot_states.parquet", None, "timestamp", "row 9"),
    "missing_column": (_robot_case(_drop("hand.rf_dip.target")), "robot_states.parquet", None,
                       "hand.rf_dip.target", "missing columns"),
    "one_row": (_robot_case(lambda df: df.iloc[:1]), "robot_states.parquet", None, "timestamp", "fewer than 2"),
    "mocap_missing_column": (_mocap_case(_drop("cube.qz")), "object_poses.parquet", None, "cube.qz", "missing"),
    "mocap_nan": (_mocap_case(_put("cube.x", 5, np.nan)), "object_poses.parquet", None, "cube.x", "NaN"),
    "outside_mocap_log": (_mocap_case(lambda df: df[df["timestamp"] < 1.5]), "object_poses.parquet", 1,
                          "timestamp", "mocap log"),
}


@pytest.mark.parametrize("case", sorted(BAD_SESSIONS))
def test_bad_session_is_refused_with_file_episode_and_field(session, case):
    mutate, file, episode, field, words = BAD_SESSIONS[case]
    mutate(session)
    with pytest.raises(IngestError) as err:
        load_session(session)
    msg = str(err.value)
    assert str(session / file) in msg, msg
    assert err.value.field == field and f"field '{field}'" in msg, msg
    assert words in msg, msg
    if episode is None:
        assert err.value.episode is None, msg
    else:
        assert err.value.episode == episode and f"episode {episode}" in msg, msg


def test_not_a_session_folder(tmp_path):
    with pytest.raises(IngestError, match="no session.json") as err:
        load_session(tmp_path)
    assert str(tmp_path / "session.json") in str(err.value)


def test_invalid_json(session):
    (session / "session.json").write_text("{not json")
    with pytest.raises(IngestError, match="invalid JSON"):
        load_session(session)


def test_clock_offset_tolerance_is_a_parameter(session):
    _edit_json(session, lambda info: info["clock"].update(audio_offset_s=0.5))
    assert load_session(session).audio_offset_s == 0.5
    with pytest.raises(IngestError, match="tolerance"):
        load_session(session, max_clock_offset_s=0.1)


def test_csv_logs_are_read(session):
    df = pd.read_parquet(session / "robot_states.parquet")
    df.to_csv(session / "robot_states.csv", index=False)
    _edit_json(session, lambda info: info["robot_log"].update(file="robot_states.csv"))
    s = load_session(session)
    np.testing.assert_allclose(s.robot.columns["pos"][:, 0], df["arm.joint1.pos"], rtol=1e-12)


# ── frame clock and interpolation ─────────────────────────────────────────────────────────────────


@pytest.mark.parametrize(
    ("start", "end", "n"),
    [(0.2, 0.9, 71), (1.0, 1.7, 71), (0.2, 0.2 + 1 / 100, 2), (0.13, 0.555, 43), (0.0, 2.0, 201)],
)
def test_frame_times(start, end, n):
    t = frame_times(EpisodeSpan(start, end, "x"), 100)
    assert len(t) == n
    np.testing.assert_allclose(t, start + np.arange(n) / 100, rtol=0, atol=1e-12)
    assert t[-1] <= end + 1e-9 and t[-1] + 1 / 100 > end + 1e-9


def test_interp_linear_is_exact_on_linear_data():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.002, 0.007, 300))
    a, b = rng.normal(size=5), rng.normal(size=5)
    values = a + b * t[:, None]
    at = np.linspace(t[0], t[-1], 777)
    np.testing.assert_allclose(interp_linear(t, values, at), a + b * at[:, None], rtol=0, atol=1e-12)
    # at the log's own rows it returns the rows
    np.testing.assert_allclose(interp_linear(t, values, t), values, rtol=0, atol=1e-12)


def test_interp_hold_takes_the_last_row_at_or_before():
    t = np.array([0.0, 0.1, 0.25, 0.4])
    v = np.array([[1.0], [2.0], [3.0], [4.0]])
    at = np.array([0.0, 0.05, 0.1, 0.2499, 0.25, 0.39, 0.4])
    np.testing.assert_array_equal(interp_hold(t, v, at)[:, 0], [1, 1, 2, 2, 3, 3, 4])


def _yaw_quats(yaw):
    return np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)


def _wrapped(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_interp_pose_slerps_along_the_shorter_arc():
    omega = 20.0  # rad/s: 0.8 rad between log rows at 25 Hz, where plain lerp of quaternions is visibly off
    t = np.arange(0, 51) / 25
    q = _yaw_quats(omega * t)
    q[1::2] *= -1  # the same rotations, every other one written with the opposite sign
    pos = np.stack([0.5 + 0.1 * t, -0.2 * t, 0.05 + 0.3 * t], axis=1)
    at = np.arange(0, 200) / 100 + 0.001  # fractions 0.025 ... 0.775 of a log interval
    at = np.concatenate([at, (t[:-1] + t[1:]) / 2])  # and the midpoints
    out = interp_pose(t, np.concatenate([pos, q], axis=1), at)
    np.testing.assert_allclose(out[:, :3], np.stack([0.5 + 0.1 * at, -0.2 * at, 0.05 + 0.3 * at], axis=1),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(out[:, 4:6], 0.0, atol=1e-12)
    yaw = 2 * np.arctan2(out[:, 6], out[:, 3])
    np.testing.assert_allclose(_wrapped(yaw - omega * at), 0.0, atol=1e-9)
