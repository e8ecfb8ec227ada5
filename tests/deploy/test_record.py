"""``deploy(DeployConfig(record=RecordConfig(...)))``: the run recorded, ingested, opened, re-labelled."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import soundfile as sf

from vibeact import schema
from vibeact.clone.label import label_dataset
from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset
from vibeact.data.dataset import open_dataset
from vibeact.deploy.record import RunRecorder
from vibeact.deploy.runtime import DeployConfig, RecordConfig, deploy
from vibeact.envs.touch import TableTouchEnv
from vibeact.estimator.model import TactileEstimator

NA = schema.NUM_ARM_JOINTS
STEPS = 30


def policy(obs):
    rng = np.random.default_rng(int(obs["proprio"].sum() * 1e4) % 2**32)
    return rng.uniform(-1, 1, 16)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    base = tmp_path_factory.mktemp("deploy")
    env = TableTouchEnv(tactile="full", episode_steps=STEPS)
    cfg = DeployConfig(backend="sim", tactile_source="estimated", episodes=2, progress=False, seed=3,
                       record=RecordConfig(base / "run", "test/deploy", base / "dataset"))
    summary = deploy(cfg, policy=policy, estimator=TactileEstimator(), env=env)
    return base, summary


def test_recorded_run_passes_ingest_and_opens(recorded):
    base, summary = recorded
    assert [e.steps for e in summary.episodes] == [STEPS, STEPS] and summary.stopped is None
    assert summary.loop["steps"] == 2 * STEPS and summary.loop["latency_ms_median"] > 0
    assert 0.0 <= summary.success_rate <= 1.0
    run = base / "run"
    info = json.loads((run / schema.SESSION_FILE).read_text())
    assert len(info["episodes"]) == 2 and info["truth"]["file"] == "truth.parquet"
    assert info["objects"] == [{"name": "cube", "tracking": "mocap", "file": "object_poses.parquet"}]
    assert info["clock"]["audio_offset_s"] == pytest.approx(schema.CONTROL_DT)
    assert not (base / "run.partial").exists()
    ds = open_dataset("test/deploy", base / "dataset")
    assert ds.num_episodes == 2 and ds.objects == ("cube",)
    LeRobotDataset("test/deploy", root=base / "dataset", video_backend=VIDEO_BACKEND)  # the stock loader opens it
    # every frame has its 200 ms of audio: the synthesised fingertip audio is not silence
    audio, pad = ds.audio_window(1, 0.3)
    assert audio.shape == (8, schema.AUDIO_WINDOW_SAMPLES) and not pad.all()
    assert np.abs(audio[:, ~pad]).max() > 0
    cols = ds.columns([schema.ACTION_KEY, schema.STATE_KEY])
    assert np.isfinite(cols[schema.ACTION_KEY]).all()


def test_recorded_run_relabels(recorded, tmp_path):
    base, _ = recorded
    ds = open_dataset("test/deploy", base / "dataset")
    report = label_dataset(ds, tmp_path / "labelled", progress=False)
    assert report.episodes == 2
    labelled = open_dataset("test/deploy", report.root)
    assert labelled.has_labels and labelled.meta.content_version == "1.1"
    cols = labelled.columns([schema.LABEL_CONTACT_KEY, schema.TRUTH_CONTACT_KEY])
    label, truth = cols[schema.LABEL_CONTACT_KEY] > 0.5, cols[schema.TRUTH_CONTACT_KEY] > 0.5
    assert truth.any(), "the fixture should touch the table"
    assert (label == truth).mean() > 0.8  # the clone's replay of the recorded states sees the sim's contacts


def test_existing_run_folder_is_not_overwritten(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        RunRecorder(run, task="t")
    with pytest.raises(FileExistsError):
        deploy(DeployConfig(tactile_source="none", record=RecordConfig(run), progress=False),
               env=TableTouchEnv(episode_steps=3))
    assert [p.name for p in run.iterdir()] == ["keep.txt"]


def test_crashed_run_leaves_only_the_partial_folder_and_blocks_a_rerun(tmp_path):
    class Crash:
        n = 0

        def log_step(self, t, state, tactile, action, audio_block=None):
            Crash.n += 1
            if Crash.n == 5:
                raise KeyboardInterrupt  # the operator stops the run mid-episode

    with pytest.raises(KeyboardInterrupt), pytest.warns(RuntimeWarning, match="not resumable"):
        deploy(DeployConfig(tactile_source="none", record=RecordConfig(tmp_path / "run"), viz=True, progress=False),
               logger=Crash(), env=TableTouchEnv(episode_steps=10))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.partial"]  # never the final name
    partial = tmp_path / "run.partial"
    progress = json.loads((partial / "progress.json").read_text())
    # the 5th step was recorded before the viewer raised; the interrupted episode is listed up to there
    assert progress["finished"] is False and progress["rows_written"] == 5
    assert [(e["start"], e["end"]) for e in progress["episodes"]] == [(0.0, round(4 * schema.CONTROL_DT, 6))]
    robot = pd.concat([pd.read_parquet(p) for p in sorted((partial / "parts").glob("robot_states-*.parquet"))])
    assert len(robot) == 5  # every recorded row was flushed
    audio, sr = sf.read(partial / "audio.flac", dtype="float32")  # closed cleanly: a valid FLAC
    assert sr == 48_000 and len(audio) == 5 * 720
    with pytest.raises(FileExistsError, match=r"run\.partial.*cannot be resumed.*delete"):
        deploy(DeployConfig(tactile_source="none", record=RecordConfig(tmp_path / "run"), progress=False),
               env=TableTouchEnv(episode_steps=3))
    with pytest.raises(FileExistsError, match="cannot be resumed"):
        RunRecorder(tmp_path / "run", task="t")


def test_crash_before_the_first_step_leaves_nothing(tmp_path):
    rec = RunRecorder(tmp_path / "run", task="t")
    assert rec.close_partial() is None
    assert list(tmp_path.iterdir()) == []


def test_recorder_writes_rows_in_chunks_and_assembles_them(tmp_path):
    rec = RunRecorder(tmp_path / "run", task="t", objects=("cube",), truth=True, chunk_rows=7)
    rec.begin_episode(0.0)
    dt = schema.CONTROL_DT
    pose = np.array([0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0])
    for n in range(30):
        t = round(n * dt, 9)
        rec.audio(np.full((720, 8), 0.01, np.float32), t)
        rec.row(t, np.full(23, n), np.zeros(23), np.zeros(23), {"cube": pose}, (np.zeros(4), np.zeros(4), np.zeros(4)))
        if n == 20:  # mid-run: the rows so far are on disk, not only in memory
            parts = sorted(p.name for p in (rec.tmp / "parts").iterdir())
            assert parts[:3] == ["object_poses-00000.parquet", "object_poses-00001.parquet",
                                 "object_poses-00002.parquet"]
            assert len([p for p in parts if p.startswith("robot_states")]) == 3  # 21 rows = 3 chunks of 7
            assert len(rec._buf["robot"]) == 0
    rec.end_episode()
    assert json.loads((rec.tmp / "progress.json").read_text())["episodes"][0]["task"] == "t"
    path = rec.finish()
    assert path == tmp_path / "run" and not (tmp_path / "run.partial").exists()
    assert sorted(p.name for p in path.iterdir()) == ["audio.flac", "object_poses.parquet", "robot_states.parquet",
                                                      "session.json", "truth.parquet"]
    robot = pd.read_parquet(path / "robot_states.parquet")
    assert len(robot) == 30 and np.all(np.diff(robot[schema.RAW_TIME_COLUMN]) > 0)
    np.testing.assert_array_equal(robot[schema.raw_joint_columns("pos")[0]], np.arange(30))
    assert len(pd.read_parquet(path / "truth.parquet")) == len(pd.read_parquet(path / "object_poses.parquet")) == 30


def test_recorder_keeps_the_clocks_together_over_dropouts(tmp_path):
    rec = RunRecorder(tmp_path / "run", task="t")
    rec.begin_episode(0.0)
    dt = schema.CONTROL_DT
    for n in range(20):
        t = round(n * dt, 9)
        if 5 <= n < 8:
            rec.audio_gap(t)
        else:
            rec.audio(np.full((720, 8), 0.1, np.float32), t)
        rec.row(t, np.zeros(23), np.zeros(23), np.zeros(23))
    path = rec.finish()
    audio, sr = sf.read(path / "audio.flac", dtype="float32")
    assert sr == 48_000 and audio.shape[1] == 8
    info = json.loads((path / "session.json").read_text())
    offset = info["clock"]["audio_offset_s"]
    # block n ends at robot time n*dt: its samples end at (n*dt + offset)*sr; the dropped ones are zeros
    for n in (4, 9):
        end = round((n * dt + offset) * sr)
        assert np.allclose(audio[end - 720:end], 0.1, atol=1e-6)
    end7 = round((7 * dt + offset) * sr)
    assert np.all(audio[end7 - 3 * 720:end7] == 0)
    assert len(audio) >= round((19 * dt + offset) * sr)
