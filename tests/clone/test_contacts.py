"""The one fingertip contact reader against a hand-built scene whose contacts are known by construction,
and against MuJoCo's own contact force and point Jacobians (``mj_contactForce``, ``mj_jac``)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vibeact import schema
from vibeact.clone.contacts import FingertipContactReader

# A palm with the index tip pressed 2 mm into a table (the palm box too: a hand geom, not a tip), middle and
# ring tips pressed 2 mm into each other, and the thumb tip 1 mm above the table inside its 5 mm margin.
XML = """
<mujoco>
  <option cone="elliptic" gravity="0 0 0"/>
  <worldbody>
    <geom name="table" type="box" size="0.2 0.2 0.02" pos="0 0 -0.02"/>
    <body name="palm">
      <freejoint/>
      <geom name="palm" type="box" size="0.01 0.01 0.01" pos="0.1 0 0.008"/>
      <geom name="if_tip" type="sphere" size="0.01" pos="0 0 0.008"/>
    </body>
    <body name="middle" pos="0 0.05 0.05"><freejoint/><geom name="mf_tip" type="sphere" size="0.01"/></body>
    <body name="ring" pos="0 0.068 0.05"><freejoint/><geom name="rf_tip" type="sphere" size="0.01"/></body>
    <body name="thumb" pos="-0.1 0 0.011">
      <freejoint/><geom name="th_tip" type="sphere" size="0.01" margin="0.005"/>
    </body>
  </worldbody>
</mujoco>
"""

PALM_V = np.array([0.03, 0.0, -0.01])  # sliding 30 mm/s along x while pressing 10 mm/s into the table
MIDDLE_V = np.array([0.02, 0.0, 0.0])  # sliding 20 mm/s along x over the resting ring tip


@pytest.fixture
def scene():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    gid = {n: model.geom(n).id for n in ("table", "palm", "if_tip", "mf_tip", "rf_tip", "th_tip")}
    tips = {"index": [gid["if_tip"]], "middle": [gid["mf_tip"]], "ring": [gid["rf_tip"]], "thumb": [gid["th_tip"]]}
    hand = [gid[n] for n in ("palm", "if_tip", "mf_tip", "rf_tip", "th_tip")]
    data.qvel[0:3] = PALM_V
    data.qvel[6:9] = MIDDLE_V
    mujoco.mj_forward(model, data)
    return model, data, FingertipContactReader(model, tips, hand), gid


def _point_velocity(model, data, body: int, point: np.ndarray) -> np.ndarray:
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, None, point, body)
    return jacp @ data.qvel


def test_records_match_the_constructed_scene(scene):
    model, data, reader, gid = scene
    assert data.ncon >= 4  # index-table, palm-table, middle-ring, thumb-table (within its margin)
    rec = reader.read(data)
    fingers = [schema.FINGERS[f] for f in rec.finger]
    # the palm box and the thumb (dist > 0) give nothing; the tip-tip contact gives one record per finger
    assert sorted(fingers) == ["index", "middle", "ring"]
    by = {schema.FINGERS[f]: k for k, f in enumerate(rec.finger)}
    i, m, r = by["index"], by["middle"], by["ring"]
    assert rec.other[i] == gid["table"] and rec.other[m] == gid["rf_tip"] and rec.other[r] == gid["mf_tip"]
    np.testing.assert_allclose(rec.depth[[i, m, r]], 0.002, atol=1e-9)
    np.testing.assert_allclose(rec.tangential_velocity[i], [0.03, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rec.slip_speed[i], 0.03, atol=1e-12)
    np.testing.assert_allclose(rec.closing_speed[i], 0.01, atol=1e-12)
    np.testing.assert_allclose(rec.tangential_velocity[m], MIDDLE_V, atol=1e-12)
    np.testing.assert_allclose(rec.tangential_velocity[r], -MIDDLE_V, atol=1e-12)
    np.testing.assert_allclose(rec.closing_speed[[m, r]], 0.0, atol=1e-12)
    np.testing.assert_allclose(rec.point[i], [0.0, 0.0, -0.001], atol=1e-9)  # midway between the surfaces


def test_records_match_mujoco_force_and_jacobians(scene):
    model, data, reader, _ = scene
    rec = reader.read(data)
    expected = []
    for c in range(data.ncon):
        con = data.contact[c]
        g1, g2 = int(con.geom[0]), int(con.geom[1])
        if con.dist > 0:
            continue
        force = np.zeros(6)
        mujoco.mj_contactForce(model, data, c, force)
        n = con.frame[:3]
        v1 = _point_velocity(model, data, model.geom_bodyid[g1], con.pos)
        v2 = _point_velocity(model, data, model.geom_bodyid[g2], con.pos)
        for tip, other, rel in ((g1, g2, v1 - v2), (g2, g1, v2 - v1)):
            f = reader.finger_of_geom[tip]
            if f < 0 or reader.is_hand_not_tip[other]:
                continue
            expected.append((f, force[0], rel - (rel @ n) * n, (v1 - v2) @ n))
    assert len(expected) == len(rec) == 3
    for k, (f, fn, vt, closing) in enumerate(expected):
        assert rec.finger[k] == f
        assert rec.normal_force[k] > 0
        np.testing.assert_allclose(rec.normal_force[k], fn, rtol=1e-9)
        np.testing.assert_allclose(rec.tangential_velocity[k], vt, atol=1e-12)
        np.testing.assert_allclose(rec.closing_speed[k], closing, atol=1e-12)


def test_per_finger_reduction_worked_by_hand(scene):
    model, data, reader, _ = scene
    rec = reader.read(data, step=1)
    per = rec.per_finger(2)
    assert not per.contact[0].any() and per.count.tolist() == [0, 3]
    assert per.contact[1].tolist() == [True, True, True, False]  # index, middle, ring, thumb
    np.testing.assert_allclose(per.slip_speed[1], [0.03, 0.02, 0.02, 0.0], atol=1e-12)
    np.testing.assert_allclose(per.closing_speed[1], [0.01, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(per.normal_force[1], [*rec.normal_force[np.argsort(rec.finger)], 0.0])
    assert per.fastest[0].tolist() == [-1] * 4 and per.fastest[1, 3] == -1
    # two contacts on one finger: summed force, largest slip, the faster one is the fastest
    both = type(rec)(**{k: np.concatenate([getattr(rec, k)] * 2) for k in rec.__dataclass_fields__})
    both.slip_speed[3:] *= 2.0
    two = both.per_finger(2)
    np.testing.assert_allclose(two.normal_force[1, :3], 2 * per.normal_force[1, :3])
    np.testing.assert_allclose(two.slip_speed[1, :3], 2 * per.slip_speed[1, :3])
    assert set(two.fastest[1, :3].tolist()) == {3, 4, 5}


def test_logged_states_decode_as_single_reads(scene):
    model, data, reader, _ = scene
    singles = []
    for step in range(3):
        data.qpos[2] -= 0.0005 * step  # the palm sinks further each state
        data.qvel[0] = 0.01 * (step + 1)
        mujoco.mj_forward(model, data)
        singles.append(reader.read(data, step))
        reader.log(data, step)
    logged = reader.flush()
    assert len(reader.flush()) == 0  # flushing empties the log
    for k in logged.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(logged, k), np.concatenate([getattr(s, k) for s in singles]))
    index = logged.finger == schema.FINGERS.index("index")
    np.testing.assert_allclose(logged.depth[index], [0.002, 0.0025, 0.0035], atol=1e-9)
    np.testing.assert_allclose(logged.slip_speed[index], [0.01, 0.02, 0.03], atol=1e-12)


def test_reader_needs_elliptic_cones():
    model = mujoco.MjModel.from_xml_string(XML.replace('cone="elliptic"', 'cone="pyramidal"'))
    with pytest.raises(ValueError, match="elliptic"):
        FingertipContactReader(model, {f: [] for f in schema.FINGERS}, [])
