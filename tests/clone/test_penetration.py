"""A fingertip sunk into an object: normal motion must not read as slip (ReplayParams.slip_point)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vibeact.clone.contacts import FingertipContactReader

TOP = 0.02  # the box's top face [m]
L = 0.06  # hinge axis to the tip sphere's centre, along x [m]
R = 0.01  # tip radius [m]

# A finger on a hinge about y whose axis lies in the plane of the box's top face: turning it moves the point
# of the face under the tip straight down (omega x (L, 0, 0) is along -z), so at the object's surface the
# tip's motion is purely normal. The box slides on x (a known tangential speed).
XML = f"""
<mujoco>
  <option cone="elliptic" gravity="0 0 0"/>
  <worldbody>
    <body name="box"><joint name="slide" type="slide" axis="1 0 0"/>
      <geom name="box" type="box" size="0.1 0.1 {TOP / 2}" pos="0 0 {TOP / 2}"/></body>
    <body name="finger" pos="0 0 {TOP}"><joint name="hinge" type="hinge" axis="0 1 0"/>
      <geom name="if_tip" type="sphere" size="{R}" pos="{L} 0 {R}"/></body>
  </worldbody>
</mujoco>
"""


@pytest.fixture
def scene():
    model = mujoco.MjModel.from_xml_string(XML)
    tip = model.geom("if_tip").id
    reader = FingertipContactReader(model, {"index": [tip], "middle": [], "ring": [], "thumb": []}, [tip])
    return model, mujoco.MjData(model), reader


def _state(model, data, depth: float, omega: float, slide: float):
    """Tip sunk ``depth`` into the box, the finger turning at ``omega`` (into the box) and the box sliding at
    ``slide`` along x."""
    data.qpos[1] = np.arcsin(depth / L)  # about +y: positive turns the tip (at +x) down
    data.qvel[:] = [slide, omega]
    mujoco.mj_forward(model, data)


def _surface_slip(model, data) -> float:
    """The tip's tangential velocity relative to the box at the box's surface point under it, by mj_jac."""
    con = data.contact[0]
    n, depth = con.frame[:3], -con.dist
    # the box's face point nearest the tip: depth/2 from the midpoint back towards the tip
    toward_tip = n if con.geom[0] == model.geom("box").id else -n
    point = con.pos + 0.5 * depth * toward_tip
    jac = np.zeros((3, model.nv))
    v = []
    for body in ("finger", "box"):
        mujoco.mj_jac(model, data, jac, None, point, model.body(body).id)
        v.append(jac @ data.qvel)
    rel = v[0] - v[1]
    return float(np.linalg.norm(rel - (rel @ n) * n))


@pytest.mark.parametrize("depth", [0.002, 0.004, 0.006])
def test_a_tip_turned_straight_into_an_object_does_not_slip(scene, depth):
    model, data, reader = scene
    omega = 1.0  # rad/s: the tip point over the face moves down at omega * L = 60 mm/s
    _state(model, data, depth, omega, 0.0)
    assert data.ncon == 1 and -data.contact[0].dist == pytest.approx(depth, rel=0.02)
    at_surface = reader.read(data, surface=True)
    at_midpoint = reader.read(data)
    assert _surface_slip(model, data) < 1e-4  # the construction: pure normal motion at the surface
    assert at_surface.slip_speed[0] < 1e-4
    # MuJoCo's contact point is depth/2 below the surface: there the turning tip moves by omega * depth/2
    np.testing.assert_allclose(at_midpoint.slip_speed[0], omega * depth / 2, rtol=0.05)
    np.testing.assert_allclose(at_surface.closing_speed[0], at_midpoint.closing_speed[0])


@pytest.mark.parametrize("omega", [0.0, 1.0])
def test_a_sliding_object_slips_at_its_speed_under_a_sunk_tip(scene, omega):
    model, data, reader = scene
    _state(model, data, 0.004, omega, 0.03)  # the box slides at 30 mm/s under the tip
    rec = reader.read(data, surface=True)
    np.testing.assert_allclose(rec.slip_speed[0], 0.03, rtol=1e-3)
    np.testing.assert_allclose(rec.slip_speed[0], _surface_slip(model, data), rtol=1e-6)
    np.testing.assert_allclose(rec.tangential_velocity[0], [-0.03, 0.0, 0.0], atol=1e-4)  # tip relative to box


def test_replay_params_choose_the_slip_point(scene):
    from vibeact.clone.replay import ReplayParams

    assert ReplayParams().slip_point == "surface"
    with pytest.raises(ValueError, match="slip_point"):
        ReplayParams(slip_point="middle")
    model, data, reader = scene
    _state(model, data, 0.004, 1.0, 0.0)
    reader.log(data, 0)
    with pytest.raises(ValueError, match="surface"):
        reader.log(data, 1, surface=True)
        reader.flush()
