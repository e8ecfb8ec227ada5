"""rerun logging of an episode, the ``viz`` CLI and the live logger, read back with rerun's own reader."""

from __future__ import annotations

import math

import numpy as np

from vibeact import schema
from vibeact.cli import main
from vibeact.viz import episode as ev
from vibeact.viz import layout
from vibeact.viz.rrd import read_rrd

REPO = "vibeact-tests/viz"  # the dataset of conftest.py's fixtures


def test_decimate_audio_keeps_every_sample_or_the_peaks():
    x = np.random.default_rng(0).standard_normal((8, 1001)).astype(np.float32)
    idx, v = ev.decimate_audio(x, 1)
    assert idx.shape == (8, 1001) and np.array_equal(v, x)
    idx, v = ev.decimate_audio(x, 12)
    assert idx.shape == (8, 2 * math.ceil(1001 / 24))
    assert (np.diff(idx, axis=1) >= 0).all()  # time order
    np.testing.assert_array_equal(v, np.take_along_axis(x, idx, axis=1))  # real samples
    assert np.allclose(v.max(1), x.max(1)) and np.allclose(v.min(1), x.min(1))


def test_episode_rrd_holds_every_entity(labelled, checkpoint, tmp_path):
    from vibeact.data.dataset import open_dataset

    out = tmp_path / "episode.rrd"
    report, path = ev.visualize_episode(REPO, labelled, 0, checkpoint=checkpoint, save=out, prediction_stride=20)
    assert path == out and out.stat().st_size > 0
    ds = open_dataset(REPO, labelled)
    n = int(ds.episode_bounds[0, 1] - ds.episode_bounds[0, 0])
    a = ds.audio.episodes[0]
    samples = round(a.to_timestamp * 48_000) - round(a.from_timestamp * 48_000)
    assert report.frames == n and report.audio_samples == samples

    c = read_rrd(out)
    assert c.blueprints == 1
    points = 2 * math.ceil(samples / 24)  # default decimation 12: min and max of every 24 samples
    for mic in schema.MICROPHONES:
        assert c.temporal_rows(ev.audio_path(mic)) == points
        assert c.timelines[f"/{ev.audio_path(mic)}"] == {"timestamp"}
        assert c.temporal_rows(ev.spectrogram_path(mic)) == math.ceil(n / 10)
        assert "DepthImage:buffer" in c.components[f"/{ev.spectrogram_path(mic)}"]
    for path in ev.ENTITY_PATHS["labels"] + ev.ENTITY_PATHS["joints"] + ev.ENTITY_PATHS["contacts"] \
            + ev.ENTITY_PATHS["slip"]:
        assert c.temporal_rows(path) == n, path
        assert {"frame_index", "timestamp"} <= c.timelines[f"/{path}"]
    for path in ev.ENTITY_PATHS["predictions"]:
        assert c.temporal_rows(path) == math.ceil(n / 20), path
    # the clone scene: moving hand bodies over time, objects, static geometry, world geoms
    for body in ("hand.palm", "hand.if_ds", "link7"):
        assert c.temporal_rows(f"scene/bodies/{body}") == n
    assert all(c.has(f"scene/bodies/{o}.{o}") for o in ds.objects)
    assert c.has("scene/world/pedestal") and c.has("scene/bodies/hand.if_ds/hand.index_tip")
    assert any("Capsules3D" in k or "Boxes3D" in k for k in c.components["/scene/bodies/hand.if_ds/hand.index_tip"])


def test_slip_arrows_are_the_label_slip_speeds(labelled):
    from vibeact.data.dataset import open_dataset

    ds = open_dataset(REPO, labelled)
    cols = ds.episode_columns(0)
    _, _, _, contacts = ev.replay_kinematics(ds, 0, cols)
    speed = np.array([[max((np.linalg.norm(v) for v in c.slip[f]), default=0.0) for f in range(4)] for c in contacts])
    touching = np.array([[len(c.points[f]) > 0 for f in range(4)] for c in contacts])
    np.testing.assert_allclose(speed, cols[schema.LABEL_SLIP_SPEED_KEY], atol=1e-6)
    np.testing.assert_array_equal(touching, cols[schema.LABEL_CONTACT_KEY] > 0.5)
    assert touching.any()


def test_cli_viz_save(labelled, tmp_path, capsys):
    out = tmp_path / "cli.rrd"
    assert main(["viz", "--repo-id", REPO, "--root", str(labelled), "--episode", "0", "--save", str(out)]) == 0
    assert f"rerun {out}" in capsys.readouterr().out
    c = read_rrd(out)
    expected = {f"/{p}" for k, v in ev.ENTITY_PATHS.items() if k != "predictions" for p in v}
    assert expected <= set(c.entity_paths)
    assert not any(p.startswith("/predictions") for p in c.entity_paths)


def test_live_logger_writes_the_episode_paths(live_run, tmp_path):
    block = 720
    out = tmp_path / "live.rrd"
    live_run(out, 12, spectrogram_every=5)
    c = read_rrd(out)
    expected = {f"/{p}" for k in ("audio", "spectrogram", "joints", "contacts", "slip") for p in ev.ENTITY_PATHS[k]}
    expected |= {f"/{ev.prediction_path(q, f)}" for q in ev.PREDICTION_QUANTITIES for f in schema.FINGERS}
    expected |= {"/scene/bodies/hand.palm", "/scene/world/pedestal"}
    assert expected <= set(c.entity_paths)
    assert c.temporal_rows(ev.joint_path("state", "arm")) == 12
    assert c.temporal_rows(ev.joint_path("action", "hand")) == 12
    assert c.temporal_rows(ev.spectrogram_path("index-1")) == 3  # steps 0, 5, 10
    assert c.temporal_rows(ev.audio_path("thumb-2")) == 12 * 2 * (block // 24)
    assert c.temporal_rows("scene/bodies/hand.palm") == 12


def test_joints_are_split_into_arm_and_hand_in_schema_order():
    assert layout.joint_names("arm") == [f"arm.joint{i}" for i in range(1, 8)]
    hand = layout.joint_names("hand")
    assert len(hand) == 16 and hand[0] == "hand.if_mcp" and hand[-1] == "hand.th_ipl"
    assert layout.joint_names("arm") + hand == list(schema.JOINTS)
    # each hand joint is drawn in a shade (same hue, lighter towards the tip) of its finger's colour
    import colorsys

    hue = lambda c: colorsys.rgb_to_hsv(*(np.asarray(c) / 255.0))  # noqa: E731
    for j, (name, color) in enumerate(zip(hand, layout.joint_colors("hand"), strict=True)):
        finger = schema.FINGERS[j // 4]
        assert name.startswith(f"hand.{finger[0] if finger != 'thumb' else 't'}")
        assert abs(hue(color)[0] - hue(layout.FINGER_COLORS[finger])[0]) < 0.02, name
    values = [hue(c)[2] for c in layout.joint_colors("hand")[:4]]
    assert values == sorted(values)


def test_label_estimate_and_probability_look_different():
    styles = [layout.style_of(ev.LABELS, "slip"), layout.style_of(ev.PREDICTIONS, "slip"),
              layout.style_of(ev.PREDICTIONS, "slip_prob")]
    assert len({s.name for s in styles}) == 3
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert np.abs(np.subtract(styles[a].color, styles[b].color)).sum() > 150  # far apart in RGB
    assert styles[0].width >= 2 * styles[1].width  # the label is the thick line
    lines = layout.series_styles(ev.LABELS, ["slip_magnitude"])["labels/slip_magnitude/index"]
    assert lines["names"] == ["label [m/s]"]


def test_spectrogram_marks_name_the_band_edges_and_the_newest_frame():
    h, w = 64, 94
    pos, texts = ev.spectrogram_ticks(h, w, 500.0, 24_000.0)
    assert texts == ["24 kHz", "0.5 kHz", "now"]
    assert pos[0, 1] < pos[1, 1]  # the top band edge above the bottom one (image rows grow downwards)
    assert pos[2, 0] > 0.8 * w and pos[0, 0] < 0.2 * w  # "now" at the right: the newest frame
    assert ((pos >= 0) & (pos <= [w, h])).all()  # inside the image: they do not widen the view's bounds


def test_camera_looks_at_the_points_from_away_from_the_robot():
    pts = np.array([[0.4, 0.0, 1.0], [0.6, 0.0, 1.2]])
    cam = layout.camera_on(pts, base=(0.0, 0.0, 0.75), distance_m=0.5, height_m=0.3, azimuth_deg=0.0)
    np.testing.assert_allclose(cam.target, [0.5, 0.0, 1.1])
    np.testing.assert_allclose(cam.position, [1.0, 0.0, 1.4])  # 0.5 m further out along +x, 0.3 m up
    turned = layout.camera_on(pts, base=(0.0, 0.0, 0.75), distance_m=0.5, height_m=0.3, azimuth_deg=90.0)
    np.testing.assert_allclose(turned.position, [0.5, 0.5, 1.4], atol=1e-12)


def test_the_text_panel_states_the_scales():
    text = layout.info_markdown(title="t", facts=[("dataset", "`x/y`")], sample_rate=48_000, audio_window_s=1.0,
                                audio_decimation=12, mel=ev.mel_parameters(48_000), db_range=(-81.4, -12.6),
                                arrow_scale_s=2.0)
    assert "1 cm of arrow = 5 mm/s" in text  # 5 mm/s x 2 s = 10 mm
    assert "0.5 kHz (bottom) to 24 kHz (top)" in text and "hop 512 (10.7 ms)" in text
    assert "black -81 dB … yellow -13 dB" in text and "newest on the right" in text
    assert all(m in text for m in schema.MICROPHONES)
