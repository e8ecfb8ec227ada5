"""Synthetic sessions: raw recordings ``vibeact ingest`` accepts, with truth that the clone's labels match."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import soundfile as sf

from vibeact import schema
from vibeact.cli import main
from vibeact.data.dataset import open_dataset
from vibeact.data.ingest import ingest
from vibeact.errors import IngestError, VibeactDataError
from vibeact.synth.session import synthesize, write_session

FIXED_SEED = 3
MOVING_SEED = 1
SECONDS = 20.0


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("synth_raw")
    return {
        "fixed-object": write_session(base / "fixed" / "s0", "fixed-object", SECONDS, FIXED_SEED, progress=False),
        "moving-object": write_session(base / "moving" / "s0", "moving-object", SECONDS, MOVING_SEED,
                                       progress=False),
    }


@pytest.fixture(scope="module")
def ingested(raw, tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("synth_ds")
    out = {}
    for kind, path in raw.items():
        ingest([path.parent], f"test/{kind}", base / kind, progress=False)
        out[kind] = base / kind
    return out


def _truth(session: Path) -> dict[str, np.ndarray]:
    df = pd.read_parquet(session / "truth.parquet")
    return {q: df[list(schema.raw_truth_columns(q))].to_numpy() for q in ("contact", "normal_force", "slip_speed")}


def test_raw_session_layout(raw):
    for kind, path in raw.items():
        info = json.loads((path / "session.json").read_text())
        assert info["kind"] == kind and info["truth"]["file"] == "truth.parquet"
        assert 0.0 < info["clock"]["audio_offset_s"] < 0.1 and 20 <= abs(info["clock"]["audio_drift_ppm"]) <= 50
        assert info["episodes"] and all(5.0 <= e["end"] - e["start"] <= 20.5 for e in info["episodes"])
        audio = sf.info(path / "audio.flac")
        assert audio.channels == 8 and audio.samplerate == 48_000 and audio.subtype == "PCM_24"
        # the audio clock: the file covers the robot log's end
        robot = pd.read_parquet(path / "robot_states.parquet")
        scale = 1 + info["clock"]["audio_drift_ppm"] * 1e-6
        assert audio.frames / 48_000 >= robot["timestamp"].iloc[-1] * scale + info["clock"]["audio_offset_s"]
        rate = 1 / np.median(np.diff(robot["timestamp"]))
        assert 195 < rate < 255
        synth = json.loads((path / "synth.json").read_text())
        assert {"physics", "sensors", "synth", "episodes", "stats"} <= set(synth)
        tracking = {o["name"]: o["tracking"] for o in info["objects"]}
        assert tracking == ({"surface_rig": "fixed"} if kind == "fixed-object" else
                            {"cube": "mocap", "can": "mocap", "cracker_box": "mocap"})


def test_sessions_ingest_with_truth(ingested):
    for kind, root in ingested.items():
        ds = open_dataset(f"test/{kind}", root)
        assert set(schema.TRUTH_KEYS) <= set(ds.features)
        cols = ds.columns(list(schema.TRUTH_KEYS), list(range(ds.num_episodes)))
        assert all(np.isfinite(v).all() for v in cols.values())
        assert cols[schema.TRUTH_CONTACT_KEY].max() == 1.0


def test_broken_copies_are_refused(raw, tmp_path):
    src = raw["fixed-object"]
    # one audio channel dropped
    a = tmp_path / "no_channel" / "s0"
    shutil.copytree(src, a)
    samples, rate = sf.read(a / "audio.flac", dtype="int32")
    sf.write(a / "audio.flac", samples[:, :7], rate, subtype="PCM_24")
    with pytest.raises(VibeactDataError, match="channel") as err:
        ingest([a], "test/broken", tmp_path / "ds_a", progress=False)
    assert "audio.flac" in str(err.value) and err.value.field == "audio.channels"
    assert not (tmp_path / "ds_a").exists()
    # a NaN in the state log
    b = tmp_path / "nan_state" / "s0"
    shutil.copytree(src, b)
    df = pd.read_parquet(b / "robot_states.parquet")
    df.loc[len(df) // 2, "hand.if_pip.pos"] = np.nan
    df.to_parquet(b / "robot_states.parquet", index=False)
    with pytest.raises(IngestError, match="NaN") as err:
        ingest([b], "test/broken", tmp_path / "ds_b", progress=False)
    assert "robot_states.parquet" in str(err.value) and err.value.field == "hand.if_pip.pos"


def test_same_seed_same_bytes(tmp_path):
    a = write_session(tmp_path / "a", "fixed-object", 8.0, 11, progress=False)
    b = write_session(tmp_path / "b", "fixed-object", 8.0, 11, progress=False)
    c = write_session(tmp_path / "c", "fixed-object", 8.0, 12, progress=False)
    for name in ("robot_states.parquet", "audio.flac", "truth.parquet", "session.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert (a / "audio.flac").read_bytes() != (c / "audio.flac").read_bytes()


def test_fixed_object_truth_has_contacts_onsets_and_slips(raw):
    tr = _truth(raw["fixed-object"])
    c = tr["contact"] > 0.5
    assert c.any(axis=0).sum() >= 1
    onsets = (c[1:] & ~c[:-1]).sum()
    assert onsets >= 1
    assert (tr["slip_speed"][c] > 0.005).sum() >= 10  # frames slipping faster than 5 mm/s
    assert 0.1 < tr["normal_force"][c].mean() < 20.0


def test_moving_object_truth_has_multi_finger_grasps(raw):
    tr = _truth(raw["moving-object"])
    c = tr["contact"] > 0.5
    assert (c.sum(axis=1) >= 2).sum() >= 20  # 200 ms or more with two or more fingers on the object
    synth = json.loads((raw["moving-object"] / "synth.json").read_text())
    assert synth["stats"]["events"].get("grasp", 0) >= 1


def test_recording_differs_from_command_and_world(raw):
    robot = pd.read_parquet(raw["moving-object"] / "robot_states.parquet")
    pos = robot[list(schema.raw_joint_columns("pos"))].to_numpy()
    target = robot[list(schema.raw_joint_columns("target"))].to_numpy()
    err = np.abs(pos - target)
    assert err.mean() > 1e-4 and err.max() > 1e-2  # servo tracking error
    # the mocap poses of the objects resting at the start differ from their true poses by the noise
    synth = json.loads((raw["moving-object"] / "synth.json").read_text())
    mocap = pd.read_parquet(raw["moving-object"] / "object_poses.parquet")
    rest = mocap[mocap["timestamp"] < 0.5]
    for name, true in synth["physics"]["object_poses"].items():
        logged = rest[[f"{name}.x", f"{name}.y"]].to_numpy()
        d = np.linalg.norm(logged - np.asarray(true[:2]), axis=1)
        assert 1e-5 < np.median(d) < 3e-3
    # the fixed rig's recorded pose carries a calibration error
    info = json.loads((raw["fixed-object"] / "session.json").read_text())
    synth = json.loads((raw["fixed-object"] / "synth.json").read_text())
    recorded = np.asarray(info["objects"][0]["pose"][:3])
    true = np.asarray(synth["physics"]["object_poses"]["surface_rig"][:3])
    assert 1e-5 < np.linalg.norm(recorded - true) < 5e-3


def test_clone_labels_agree_with_truth(ingested, tmp_path):
    from vibeact.clone.label import label_dataset

    ds = open_dataset("test/fixed-object", ingested["fixed-object"])
    label_dataset(ds, tmp_path / "labelled", progress=False)
    lab = open_dataset("test/fixed-object", tmp_path / "labelled")
    cols = lab.columns([schema.LABEL_CONTACT_KEY, schema.TRUTH_CONTACT_KEY], list(range(lab.num_episodes)))
    truth = cols[schema.TRUTH_CONTACT_KEY] > 0.5
    label = cols[schema.LABEL_CONTACT_KEY] > 0.5
    assert truth.sum() >= 50
    assert (label & truth).sum() / truth.sum() > 0.7  # contact frames the clone also finds
    assert (label & ~truth).sum() / max(1, label.sum()) < 0.3


def test_synthesize_and_cli(tmp_path):
    paths = synthesize("fixed-object", 0.3, 5, tmp_path / "api", session_seconds=9.0, progress=False)
    assert [p.name for p in paths] == ["fixed-object-5-000", "fixed-object-5-001"]
    assert main(["synth", "--kind", "fixed-object", "--minutes", "0.15", "--seed", "5", "--out",
                 str(tmp_path / "cli"), "--session-minutes", "0.15"]) == 0
    cli = tmp_path / "cli" / "fixed-object-5-000"
    assert json.loads((cli / "session.json").read_text())["session_id"] == "synth-fixed-object-5-000"


def test_dataset_build_configs():
    root = Path(__file__).resolve().parents[2] / "datasets"
    for name, kind in (("vibeact_synth_fixed", "fixed-object"), ("vibeact_synth_moving", "moving-object")):
        cfg = json.loads((root / name / "build.json").read_text())
        assert cfg["kind"] == kind and cfg["minutes"] <= 5 and cfg["repo_id"].endswith(name)
        assert (root / name / "README.md").read_text().count("vibeact synth") >= 1
