import pytest

from vibeact import schema


def test_finger_and_microphone_order():
    assert schema.FINGERS == ("index", "middle", "ring", "thumb")
    assert schema.MICROPHONES[:3] == ("index-1", "index-2", "middle-1")
    assert schema.MICROPHONES[-1] == "thumb-2"
    assert len(schema.MICROPHONES) == 8
    # hand joints are grouped by finger in finger order, four each
    prefixes = [j.split("_")[0] for j in schema.HAND_JOINTS]
    assert prefixes == ["if"] * 4 + ["mf"] * 4 + ["rf"] * 4 + ["th"] * 4


def test_rates_and_window():
    assert pytest.approx(1000 / 15) == schema.CONTROL_HZ
    assert schema.AUDIO_WINDOW_SAMPLES == 9600


def test_tactile_layout_is_finger_major_b_m_e():
    assert schema.TACTILE_DIM == 12
    assert schema.tactile_index("index", "slip") == 0
    assert schema.tactile_index("index", "onset") == 2
    assert schema.tactile_index("thumb", "slip_magnitude") == 10
    for f in schema.FINGERS:
        for c in schema.TACTILE_COMPONENTS:
            assert schema.TACTILE_NAMES[schema.tactile_index(f, c)] == f"{f}.{c}"


def test_features():
    plain = schema.dataset_features(["cube"])
    assert plain[schema.STATE_KEY]["shape"] == (23,)
    assert plain[schema.STATE_KEY]["names"] == list(schema.JOINTS)
    assert plain[schema.object_pose_key("cube")]["names"] == list(schema.POSE_NAMES)
    assert not any(k.startswith("label.") for k in plain)
    labelled = schema.dataset_features(["cube"], labels=True, truth=True)
    assert set(schema.LABEL_KEYS) <= set(labelled) and set(schema.TRUTH_KEYS) <= set(labelled)
    assert labelled[schema.LABEL_TACTILE_KEY]["shape"] == (12,)
    assert schema.objects_of(labelled) == ("cube",)
    assert schema.AUDIO_KEY not in labelled  # audio is kept outside parquet


@pytest.mark.parametrize("bad", ["", "cube box", "a/b", "x.y"])
def test_object_names_are_checked(bad):
    with pytest.raises(ValueError):
        schema.object_pose_key(bad)


def test_raw_columns():
    assert schema.raw_joint_columns("pos")[0] == "arm.joint1.pos"
    assert schema.raw_joint_columns("target")[-1] == "hand.th_ipl.target"
    assert schema.raw_pose_columns("cube")[3] == "cube.qw"
    with pytest.raises(ValueError):
        schema.raw_joint_columns("effort")
