"""End to end: a recorded touch-and-slide session → ingest → clone labels as a new content version."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import soundfile as sf
from rig_geometry import Rig, plate_asset

from vibeact import schema, tactile
from vibeact.clone import label as label_mod
from vibeact.clone.label import label_dataset
from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset
from vibeact.data.dataset import open_dataset
from vibeact.data.example import example_audio
from vibeact.data.ingest import ingest

MOCAP_HZ = 200.0
SLIDE = 0.020  # m/s
# phases of each episode [s]: away, touch still, slide, away, touch still, away
PHASES = [("away", 0.3), ("touch", 0.3), ("slide", 0.4), ("away", 0.3), ("touch", 0.3), ("away", 0.2)]


def _plate_track(rig: Rig, t: np.ndarray) -> np.ndarray:
    d, s = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1]])
    tangent = np.cross(d, [0.0, 0.0, 1.0])
    tangent /= np.linalg.norm(tangent)
    touch, away = rig.plate_pose(d, s - 0.001), rig.plate_pose(d, s + 0.02)
    out = np.empty((len(t), 7))
    edges = np.cumsum([0.0] + [p[1] for p in PHASES])
    episode_len = edges[-1]
    for i, ti in enumerate(t):
        local = ti % episode_len
        k = int(np.searchsorted(edges, local, side="right") - 1)
        name = PHASES[min(k, len(PHASES) - 1)][0]
        out[i] = away if name == "away" else touch
        if name == "slide":
            out[i, :3] += tangent * SLIDE * (local - edges[k])
    return out


@pytest.fixture(scope="module")
def touch_dataset(tmp_path_factory):
    """A session of two episodes in which a plate touches, slides along and leaves the still index tip."""
    base = tmp_path_factory.mktemp("touch")
    rig = Rig(base)
    episode_len = sum(p[1] for p in PHASES)
    seconds = 2 * episode_len + 0.02
    raw = base / "raw" / "touch"
    raw.mkdir(parents=True)
    t = np.arange(int(seconds * 250) + 1) / 250
    log = {schema.RAW_TIME_COLUMN: t}
    for q in ("pos", "vel", "target"):
        values = rig.q if q != "vel" else np.zeros_like(rig.q)
        log.update({c: np.full(len(t), v) for c, v in zip(schema.raw_joint_columns(q), values, strict=True)})
    pd.DataFrame(log).to_parquet(raw / "robot_states.parquet")
    tm = np.arange(int(seconds * MOCAP_HZ) + 1) / MOCAP_HZ
    poses = _plate_track(rig, tm)
    pd.DataFrame({schema.RAW_TIME_COLUMN: tm, **dict(zip(schema.raw_pose_columns("plate"), poses.T, strict=True))}
                 ).to_parquet(raw / "plate.parquet")
    sf.write(raw / "audio.flac", example_audio(seconds + 0.1, np.random.default_rng(0), 24) << 8,
             schema.AUDIO_SAMPLE_RATE, subtype="PCM_24")
    info = {
        "format_version": 1, "session_id": "touch", "task": "touch and slide", "kind": "fixed-object",
        "audio": {"file": "audio.flac", "sample_rate": 48000, "channels": list(schema.MICROPHONES)},
        "clock": {"audio_offset_s": 0.0}, "robot_log": {"file": "robot_states.parquet"},
        "objects": [{"name": "plate", "tracking": "mocap", "file": "plate.parquet"}],
        "episodes": [{"start": 0.0, "end": episode_len - 0.01}, {"start": episode_len, "end": 2 * episode_len}],
    }
    (raw / "session.json").write_text(json.dumps(info))
    ingest([raw], "test/touch", base / "dataset", progress=False)
    return base / "dataset", {"plate": plate_asset(base, "plate")}


def _labels(root):
    ds = open_dataset("test/touch", root)
    return ds, ds.columns(list(schema.LABEL_KEYS))


def test_labels_match_the_recorded_touches(touch_dataset, tmp_path):
    root, assets = touch_dataset
    report = label_dataset(open_dataset("test/touch", root), tmp_path / "v1.1", object_assets=assets,
                           progress=False)
    assert report.content_version == "1.1" and report.episodes == 2
    labelled, cols = _labels(report.root)
    assert labelled.has_labels and labelled.meta.content_version == "1.1"
    entry = labelled.meta.history[-1]
    assert entry["op"] == "label" and len(entry["params"]["clone_model_sha256"]) == 64
    assert entry["params"]["tactile"]["slip_threshold"] == 0.005 and entry["code_version"]
    LeRobotDataset("test/touch", root=report.root, video_backend=VIDEO_BACKEND)  # stock loader still opens it

    fps = labelled.fps
    for e in range(2):
        a, b = labelled.episode_bounds[e] - labelled.episode_bounds[0, 0]
        contact = cols[schema.LABEL_CONTACT_KEY][a:b, 0] > 0.5
        t = np.arange(b - a) / fps
        # in contact during touch + slide + touch, apart from the frames at phase boundaries
        assert contact[(t > 0.32) & (t < 0.98)].all() and contact[(t > 1.32) & (t < 1.58)].all()
        assert not contact[(t < 0.28) | ((t > 1.02) & (t < 1.28)) | (t > 1.62)].any()
        onset = cols[schema.LABEL_ONSET_KEY][a:b, 0]
        starts = np.flatnonzero(np.diff(np.r_[0.0, onset]) > 0)
        assert len(starts) == 2 and onset.sum() == 2 * tactile.steps_for(3 * schema.CONTROL_DT, fps)
        slip = cols[schema.LABEL_SLIP_KEY][a:b, 0]
        sliding = (t > 0.66) & (t < 0.94)  # the track jumps at 0.6 s and 1.0 s: keep 50 ms (half the
        # replay's velocity-smoothing window) away from the jumps
        assert (slip[sliding] == 1).all() and (slip[(t > 0.32) & (t < 0.57)] == 0).all()
        np.testing.assert_allclose(cols[schema.LABEL_SLIP_SPEED_KEY][a:b, 0][sliding], SLIDE, rtol=0.1)
        z = cols[schema.LABEL_TACTILE_KEY][a:b]
        np.testing.assert_array_equal(z[:, 2], onset)
        np.testing.assert_array_equal(z[:, 0], slip)
    assert not (cols[schema.LABEL_CONTACT_KEY][:, 1:] > 0).any()
    # the audio travels unchanged
    src = open_dataset("test/touch", root)
    np.testing.assert_array_equal(src.audio_window(1, 0.5)[0], labelled.audio_window(1, 0.5)[0])
    assert [r["onsets"] for r in report.per_finger] == [4, 0, 0, 0]
    assert "contact %" in report.table()


def test_labels_are_identical_across_runs_and_workers(touch_dataset, tmp_path):
    root, assets = touch_dataset
    ds = open_dataset("test/touch", root)
    one = label_dataset(ds, tmp_path / "one", object_assets=assets, progress=False)
    two = label_dataset(ds, tmp_path / "two", object_assets=assets, workers=2, progress=False)
    again = label_dataset(ds, tmp_path / "again", object_assets=assets, progress=False)
    ref = _labels(one.root)[1]
    for other in (two, again):
        cols = _labels(other.root)[1]
        for k in schema.LABEL_KEYS:
            np.testing.assert_array_equal(ref[k], cols[k], err_msg=k)


def test_interrupted_labelling_resumes(touch_dataset, tmp_path, monkeypatch):
    root, assets = touch_dataset
    ds = open_dataset("test/touch", root)
    real = label_mod._label_one

    def flaky(episode, *args, **kwargs):
        if episode == 1:
            raise KeyboardInterrupt
        return real(episode, *args, **kwargs)

    monkeypatch.setattr(label_mod, "_label_one", flaky)
    with pytest.raises(KeyboardInterrupt):
        label_dataset(ds, tmp_path / "out", object_assets=assets, progress=False)
    assert not (tmp_path / "out").exists()
    monkeypatch.setattr(label_mod, "_label_one", real)
    report = label_dataset(ds, tmp_path / "out", object_assets=assets, progress=False)
    assert report.resumed == 1
    fresh = label_dataset(ds, tmp_path / "fresh", object_assets=assets, progress=False)
    a, b = _labels(report.root)[1], _labels(fresh.root)[1]
    for k in schema.LABEL_KEYS:
        np.testing.assert_array_equal(a[k], b[k])


def test_relabelling_makes_another_version_and_keeps_the_first(touch_dataset, tmp_path):
    root, assets = touch_dataset
    first = label_dataset(open_dataset("test/touch", root), tmp_path / "v1.1", object_assets=assets, progress=False)
    strict = tactile.TactileParams(slip_threshold=0.05)
    second = label_dataset(open_dataset("test/touch", first.root), object_assets=assets, params=strict,
                           progress=False)
    assert second.root == tmp_path / "v1.1_v1.2" and second.content_version == "1.2"
    old, new = _labels(first.root)[1], _labels(second.root)[1]
    # 20 mm/s sliding is slip at 5 mm/s but not at 50 mm/s; only the fast approach / retreat frames stay slip
    assert new[schema.LABEL_SLIP_KEY].sum() < old[schema.LABEL_SLIP_KEY].sum() - 40
    assert ((new[schema.LABEL_SLIP_KEY] > 0) <= (old[schema.LABEL_SLIP_KEY] > 0)).all()
    np.testing.assert_array_equal(old[schema.LABEL_CONTACT_KEY], new[schema.LABEL_CONTACT_KEY])
    history = open_dataset("test/touch", second.root).meta.history
    assert [h["op"] for h in history] == ["ingest", "label", "label"]
    assert history[-1]["params"]["tactile"]["slip_threshold"] == 0.05
    with pytest.raises(FileExistsError):
        label_dataset(open_dataset("test/touch", root), first.root, object_assets=assets, progress=False)


def test_provenance_is_what_the_run_used_and_a_changed_resume_is_refused(touch_dataset, tmp_path, monkeypatch):
    """Interrupted with non-default settings; a resume with any setting changed is refused before it labels
    anything; the resume with the same settings records, field by field, what the run used."""
    import hashlib

    from vibeact.clone.replay import ReplayParams
    from vibeact.clone.scene import ObjectPlacement, RigConfig, build_scene
    from vibeact.errors import VibeactDataError

    root, assets = touch_dataset
    ds = open_dataset("test/touch", root)
    replay = ReplayParams(contacts="all", smoothing_s=0.05)
    params = tactile.TactileParams(slip_threshold=0.004)
    real = label_mod._label_one

    def flaky(episode, *args, **kwargs):
        if episode == 1:
            raise KeyboardInterrupt
        return real(episode, *args, **kwargs)

    out = tmp_path / "out"
    monkeypatch.setattr(label_mod, "_label_one", flaky)
    with pytest.raises(KeyboardInterrupt):
        label_dataset(ds, out, object_assets=assets, replay=replay, params=params, progress=False)
    staging = tmp_path / ".out.label"
    staged = sorted(p.name for p in staging.iterdir())
    assert "episode-000000.npz" in staged
    monkeypatch.setattr(label_mod, "_label_one", real)

    bigger = tmp_path / "other"
    bigger.mkdir()
    (bigger / "plate.xml").write_text(assets["plate"].read_text().replace("0.006 0.006 0.003", "0.006 0.006 0.004"))
    changed = [
        dict(object_assets=assets, replay=ReplayParams(contacts="all", smoothing_s=0.1), params=params),
        dict(object_assets=assets, replay=ReplayParams(smoothing_s=0.05), params=params),
        dict(object_assets=assets, replay=replay, params=tactile.TactileParams()),
        dict(object_assets=assets, replay=replay, params=tactile.TactileParams(slip_threshold=0.004, m_max=0.06)),
        dict(object_assets={"plate": bigger / "plate.xml"}, replay=replay, params=params),
    ]
    for kw in changed:
        with pytest.raises(VibeactDataError, match="plan.json"):
            label_dataset(ds, out, progress=False, **kw)
        assert sorted(p.name for p in staging.iterdir()) == staged and not out.exists()  # nothing touched

    report = label_dataset(ds, out, object_assets=assets, replay=replay, params=params, progress=False)
    assert report.resumed == 1 and not staging.exists()
    entry = open_dataset("test/touch", report.root).meta.history[-1]
    assert entry["op"] == "label" and entry["content_version"] == "1.1"
    p = entry["params"]
    assert set(p) == {"source", "clone_model_sha256", "rig", "object_assets", "replay", "tactile", "fps", "episodes",
                      "onsets"}
    assert p["onsets"] == {"source": "clone"}  # no audio refinement was asked for
    assert p["source"] == {"repo_id": "test/touch", "root": str(root), "content_version": "1.0"}
    plate = assets["plate"].resolve()
    scene = build_scene(RigConfig(), [ObjectPlacement("plate", asset=plate)])
    assert p["clone_model_sha256"] == hashlib.sha256(scene.spec.to_xml().encode()).hexdigest()
    other = build_scene(RigConfig(), [ObjectPlacement("plate", asset=bigger / "plate.xml")])
    assert p["clone_model_sha256"] != hashlib.sha256(other.spec.to_xml().encode()).hexdigest()
    rig = RigConfig()
    sha16 = lambda path: hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]  # noqa: E731
    assert p["rig"] == {"arm_xml": str(rig.arm_xml), "arm_xml_sha256": sha16(rig.arm_xml),
                        "hand_xml": str(rig.hand_xml), "hand_xml_sha256": sha16(rig.hand_xml)}
    assert p["object_assets"] == {"plate": {"path": str(plate), "sha256": sha16(plate)}}
    assert p["replay"] == {"mode": "kinematic", "contacts": "all", "frictionloss": False,
                           "joint_velocity": "positions", "smoothing_s": 0.05, "object_smoothing_s": None,
                           "object_filter": "hand", "object_window_s": 0.3, "object_fit_tolerance": 2.0,
                           "object_fit_max_m": 0.002, "warmstart": True, "slip_point": "surface"}
    dt = 0.015
    assert p["tactile"] == pytest.approx({
        "slip_threshold": 0.004, "m_max": 0.05, "onset_pulse_s": 3 * dt, "onset_refractory_s": 2 * dt,
        "ema_slip_fast": 0.4, "ema_slip_slow": 0.05, "ema_contact": 0.2, "smoother_cap": 0.05,
        "smoother_fill_s": 5 * dt, "smoother_median_s": 5 * dt, "smoother_alpha": 0.15, "reference_hz": 1 / dt})
    assert p["fps"] == 100.0 and p["episodes"] == 2
    # and the labels are those settings' labels: a fresh run with them gives the same columns
    fresh = label_dataset(ds, tmp_path / "fresh", object_assets=assets, replay=replay, params=params, progress=False)
    a, b = _labels(report.root)[1], _labels(fresh.root)[1]
    for k in schema.LABEL_KEYS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_label_columns_of_an_episode_that_starts_in_contact():
    """Worked by hand at 100 fps: a tip in contact from frame 0 gets its onset at frames 0-4 (45 ms → 5 frames);
    slip presence only where in contact and above 5 mm/s; z is finger-major [b, m, e]."""
    n = 12
    contact = np.zeros((n, 4), dtype=np.float32)
    contact[:, 0] = 1.0  # from the first frame to the last
    contact[6:, 2] = 1.0  # from frame 6 to the last
    speed = np.zeros((n, 4), dtype=np.float32)
    speed[:, 0] = 0.01
    speed[:, 1] = 0.02  # slip speed without contact: no slip presence
    speed[-1, 2] = 0.004  # in contact, below the threshold
    raw = {schema.LABEL_CONTACT_KEY: contact, schema.LABEL_NORMAL_FORCE_KEY: contact * 2.0,
           schema.LABEL_SLIP_SPEED_KEY: speed}
    cols = label_mod.label_columns(raw, 100.0, tactile.TactileParams())
    onset, slip, z = cols[schema.LABEL_ONSET_KEY], cols[schema.LABEL_SLIP_KEY], cols[schema.LABEL_TACTILE_KEY]
    assert onset[:, 0].tolist() == [1.0] * 5 + [0.0] * 7
    assert onset[:, 2].tolist() == [0.0] * 6 + [1.0] * 5 + [0.0]
    assert not onset[:, [1, 3]].any()
    assert slip[:, 0].tolist() == [1.0] * n and not slip[:, 1:].any()
    np.testing.assert_array_equal(z[:, 0::3], slip)
    np.testing.assert_array_equal(z[:, 2::3], onset)
    np.testing.assert_allclose(z[:, 1::3], speed)
    np.testing.assert_array_equal(cols[schema.LABEL_NORMAL_FORCE_KEY], contact * 2.0)
