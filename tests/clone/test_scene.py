"""The clone scene: assembly, joint maps, fingertips, contacts, servos, hash, mink."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from vibeact import schema
from vibeact.clone.scene import (
    ASSETS_DIR,
    TABLE_TOP_Z,
    ObjectPlacement,
    RigConfig,
    Scene,
    build_scene,
    object_asset,
)

OBJECTS = ("cracker_box", "can", "peg", "peg_hole", "cube", "nut", "bolt", "surface_rig")

# index/middle/ring: mcp, rot, pip, dip; thumb: cmc, axl, mcp, ipl (schema.HAND_JOINTS order)
CURLED_HAND = np.array([0.5, 0.0, 0.5, 0.4] * 3 + [0.8, 0.4, 0.3, 0.3])


@pytest.fixture(scope="module")
def scene() -> Scene:
    return build_scene(objects=[ObjectPlacement("cube", (0.45, 0.0, TABLE_TOP_Z + 0.025, 1, 0, 0, 0)),
                                ObjectPlacement("surface_rig", (0.45, 0.2, TABLE_TOP_Z, 1, 0, 0, 0))])


def _forward(scene: Scene, q: np.ndarray, poses: dict | None = None) -> mujoco.MjData:
    data = mujoco.MjData(scene.model)
    scene.set_frame(data, q, np.zeros(schema.NUM_JOINTS), poses)
    mujoco.mj_forward(scene.model, data)
    return data


def _pose_q(scene: Scene, hand: np.ndarray = CURLED_HAND) -> np.ndarray:
    q = scene.home_q.copy()
    q[schema.NUM_ARM_JOINTS:] = hand
    return q


def test_scene_compiles_with_the_paper_options(scene: Scene) -> None:
    m = scene.model
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == pytest.approx(10.0)
    assert m.opt.timestep == pytest.approx(1.0 / schema.SIM_PHYSICS_HZ)
    assert m.nu == schema.NUM_JOINTS
    assert m.nq == schema.NUM_JOINTS + 7 * len(scene.objects)


def test_actuated_joints_in_schema_order(scene: Scene) -> None:
    m = scene.model
    names = [m.joint(i).name for i in range(m.njnt)]
    arm = [names[list(m.jnt_qposadr).index(a)] for a in scene.arm_qpos_adr]
    hand = [names[list(m.jnt_qposadr).index(a)] for a in scene.hand_qpos_adr]
    assert arm == list(schema.ARM_JOINTS)
    assert hand == ["hand/" + j for j in schema.HAND_JOINTS]
    for act, adr in zip(np.concatenate([scene.arm_actuators, scene.hand_actuators]), scene.qpos_adr, strict=True):
        assert act >= 0
        assert m.jnt_qposadr[m.actuator_trnid[act, 0]] == adr
        assert m.actuator_biastype[act] == mujoco.mjtBias.mjBIAS_AFFINE  # a position servo
    assert [m.actuator(a).name for a in scene.arm_actuators] == list(schema.ARM_JOINTS)
    assert [m.actuator(a).name for a in scene.hand_actuators] == ["hand/" + j for j in schema.HAND_JOINTS]


def test_fingertip_geoms_and_sites_for_every_finger(scene: Scene) -> None:
    m = scene.model
    assert set(scene.fingertip_geoms) == set(schema.FINGERS) == set(scene.fingertip_sites)
    hand = set(scene.hand_geoms.tolist())
    for f in schema.FINGERS:
        (g,) = scene.fingertip_geoms[f]
        assert m.geom(g).name == f"hand/{f}_tip"
        assert g in hand
        assert m.site(scene.fingertip_sites[f]).name == f"hand/{f}_tip_site"
        # the site sits on the tip geom's body, inside the pad
        assert m.site_bodyid[scene.fingertip_sites[f]] == m.geom_bodyid[g]
    objects = set(itertools.chain.from_iterable(h.geom_ids.tolist() for h in scene.objects.values()))
    assert not hand & objects


def test_set_frame_round_trip(scene: Scene) -> None:
    rng = np.random.default_rng(0)
    m = scene.model
    lo, hi = m.jnt_range[[m.jnt_qposadr.tolist().index(a) for a in scene.qpos_adr]].T
    q = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3))
    qd = rng.normal(size=schema.NUM_JOINTS)
    pose = np.array([0.5, -0.1, 0.9, 2.0, 0.0, 0.0, 2.0])  # not normalised on purpose
    vel = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    data = mujoco.MjData(m)
    data.qvel[:] = 7.0
    scene.set_frame(data, q, qd, {"cube": pose}, {"cube": vel})
    np.testing.assert_array_equal(data.qpos[scene.arm_qpos_adr], q[:7])
    np.testing.assert_array_equal(data.qpos[scene.hand_qpos_adr], q[7:])
    np.testing.assert_array_equal(data.qvel[scene.dof_adr], qd)
    cube, rig = scene.objects["cube"], scene.objects["surface_rig"]
    np.testing.assert_allclose(data.qpos[cube.qpos_adr], [0.5, -0.1, 0.9, np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    np.testing.assert_array_equal(data.qvel[cube.dof_adr], vel)
    np.testing.assert_array_equal(data.qvel[rig.dof_adr], 0.0)  # a fixed object: zero velocity
    mujoco.mj_forward(m, data)
    np.testing.assert_allclose(data.xpos[cube.body_id], pose[:3])
    # the free-joint convention: linear velocity in the world frame, angular in the body frame
    v = np.zeros(6)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, cube.body_id, v, 1)  # local frame: [ang, lin]
    np.testing.assert_allclose(v[:3], vel[3:], atol=1e-12)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, cube.body_id, v, 0)  # world frame
    np.testing.assert_allclose(v[3:], vel[:3], atol=1e-12)


def test_set_frame_rejects_bad_input(scene: Scene) -> None:
    data = mujoco.MjData(scene.model)
    with pytest.raises(ValueError, match="expected \\(23,\\)"):
        scene.set_frame(data, np.zeros(22), np.zeros(22))
    with pytest.raises(KeyError, match="not in the scene"):
        scene.set_frame(data, np.zeros(23), np.zeros(23), {"mug": np.array([0, 0, 0, 1, 0, 0, 0.0])})
    with pytest.raises(ValueError, match="expected \\(7,\\)"):
        scene.set_frame(data, np.zeros(23), np.zeros(23), {"cube": np.zeros(3)})


def test_hand_pose_puts_fingertips_apart(scene: Scene) -> None:
    for hand in (np.zeros(schema.NUM_HAND_JOINTS), CURLED_HAND):
        data = _forward(scene, _pose_q(scene, hand))
        tips = np.array([data.site_xpos[scene.fingertip_sites[f]] for f in schema.FINGERS])
        gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(tips, 2)]
        assert min(gaps) > 0.02
        palm = data.xpos[scene.model.body("hand/palm").id]
        assert np.all(np.linalg.norm(tips - palm, axis=1) < 0.2)  # a hand-sized spread
    # flexing the index finger moves its tip only
    open_, curled = np.zeros(16), np.zeros(16)
    curled[[0, 2, 3]] = 0.6
    a, b = _forward(scene, _pose_q(scene, open_)), _forward(scene, _pose_q(scene, curled))
    moved = {f: np.linalg.norm(b.site_xpos[s] - a.site_xpos[s]) for f, s in scene.fingertip_sites.items()}
    assert moved["index"] > 0.03
    assert max(moved["middle"], moved["ring"], moved["thumb"]) < 1e-9


def test_open_hand_has_no_self_contact(scene: Scene) -> None:
    data = _forward(scene, _pose_q(scene, np.zeros(16)))
    hand = set(scene.hand_geoms.tolist())
    pairs = [(int(c.geom[0]), int(c.geom[1])) for c in data.contact[: data.ncon]]
    assert not [p for p in pairs if p[0] in hand and p[1] in hand]


def test_index_tip_touches_a_box_moved_under_it(scene: Scene) -> None:
    m = scene.model
    q = _pose_q(scene)
    data = _forward(scene, q)
    tip = int(scene.fingertip_geoms["index"][0])
    cube = scene.objects["cube"]
    (box,) = cube.geom_ids
    start = data.geom_xpos[tip] - np.array([0.0, 0.0, 0.1])
    data = _forward(scene, q, {"cube": np.r_[start, 1, 0, 0, 0]})
    gap = mujoco.mj_geomDistance(m, data, tip, int(box), 1.0, None)
    assert gap > 0.01
    data = _forward(scene, q, {"cube": np.r_[start + [0, 0, gap + 0.001], 1, 0, 0, 0]})
    touching = [c for c in data.contact[: data.ncon] if {int(c.geom[0]), int(c.geom[1])} == {tip, int(box)}]
    assert touching and touching[0].dist < 0
    # the other fingertips are not touching it
    others = {int(g) for f in ("middle", "ring", "thumb") for g in scene.fingertip_geoms[f]}
    assert not [c for c in data.contact[: data.ncon] if others & {int(c.geom[0]), int(c.geom[1])}]


def test_fingertips_touch_each_other() -> None:
    """Tip-tip contacts are not filtered (the labels count them); a tip never touches its own finger."""
    scene = build_scene(table=False)
    m = scene.model
    i, t = int(scene.fingertip_geoms["index"][0]), int(scene.fingertip_geoms["thumb"][0])
    assert (m.geom_contype[i] & m.geom_conaffinity[t]) or (m.geom_contype[t] & m.geom_conaffinity[i])
    own = [g for g in scene.hand_geoms if m.geom(g).name.startswith("hand/if_")]
    for g in own:
        assert not (m.geom_contype[i] & m.geom_conaffinity[g]) and not (m.geom_contype[g] & m.geom_conaffinity[i])
    floor = m.geom("floor").id
    for f in schema.FINGERS:
        g = int(scene.fingertip_geoms[f][0])
        assert m.geom_contype[floor] & m.geom_conaffinity[g]


def test_model_hash_is_stable_and_tracks_objects() -> None:
    a = build_scene(objects=[ObjectPlacement("cube")])
    b = build_scene(objects=[ObjectPlacement("cube")])
    c = build_scene(objects=[ObjectPlacement("cube"), ObjectPlacement("can")])
    assert a.model_hash() == b.model_hash()
    assert a.model_hash() != c.model_hash()
    assert len(a.model_hash()) == 64


def test_servos_hold_the_arm_against_gravity() -> None:
    scene = build_scene(table=False)
    m = scene.model
    data = mujoco.MjData(m)
    target = _pose_q(scene)
    scene.set_frame(data, scene.home_q, np.zeros(schema.NUM_JOINTS))
    scene.set_ctrl(data, target)
    for _ in range(2000):  # 2 s
        mujoco.mj_step(m, data)
    err = np.degrees(np.abs(data.qpos[scene.qpos_adr] - target))
    assert err[: schema.NUM_ARM_JOINTS].max() < 3.0, err
    assert err[schema.NUM_ARM_JOINTS:].max() < 5.0, err
    assert np.abs(data.qvel[scene.dof_adr]).max() < 0.05


@pytest.mark.parametrize("name", OBJECTS)
def test_every_object_loads_free_and_rests_on_the_table(name: str) -> None:
    path = object_asset(name)
    spec = mujoco.MjSpec.from_file(str(path))
    assert [b.name for b in spec.worldbody.bodies] == [name]
    # drop it from 1 cm above the table top (origin at the centre for free objects, bottom for fixtures)
    model = mujoco.MjModel.from_xml_path(str(path))
    mujoco.mj_forward(model, data := mujoco.MjData(model))
    bottom = min(_geom_bottom(model, data, g) for g in range(model.ngeom))
    scene = build_scene(objects=[ObjectPlacement(name, (0.45, 0.0, TABLE_TOP_Z - bottom + 0.01, 1, 0, 0, 0))])
    h = scene.objects[name]
    assert scene.model.jnt_type[h.joint_id] == mujoco.mjtJoint.mjJNT_FREE
    assert 0.02 < scene.model.body_subtreemass[h.body_id] < 3.0
    data = mujoco.MjData(scene.model)
    scene.set_frame(data, scene.home_q, np.zeros(schema.NUM_JOINTS))
    scene.set_ctrl(data, scene.home_q)
    for _ in range(300):
        mujoco.mj_step(scene.model, data)
    z = data.qpos[h.qpos_adr[2]]
    assert TABLE_TOP_Z - bottom - 0.003 < z < TABLE_TOP_Z - bottom + 0.011


def _geom_bottom(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> float:
    """Lowest z of an upright box / cylinder geom."""
    size = model.geom_size[g]
    half = size[2] if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX else size[1]
    return float(data.geom_xpos[g][2] - half)


def test_table_and_surface_rig(scene: Scene) -> None:
    m = scene.model
    data = _forward(scene, scene.home_q)
    top = m.geom("table/top").id
    assert data.geom_xpos[top][2] + m.geom_size[top][2] == pytest.approx(TABLE_TOP_Z)
    mu = {m.geom(g).name: (m.geom_friction[g][0], m.geom_priority[g]) for g in scene.objects["surface_rig"].geom_ids}
    assert mu["surface_rig/low_friction"] == (pytest.approx(0.3), 1)
    assert mu["surface_rig/mid_friction"] == (pytest.approx(0.6), 1)
    assert mu["surface_rig/high_friction"] == (pytest.approx(1.0), 1)


def test_a_users_hand_without_tip_sites(tmp_path: Path) -> None:
    """A hand model without tip sites (like Menagerie's), other tip geom names: sites are made at the tips."""
    xml = (ASSETS_DIR / "leap_right.xml").read_text()
    xml = "\n".join(line for line in xml.splitlines() if "_tip_site" not in line)
    for f in schema.FINGERS:
        xml = xml.replace(f'name="{f}_tip"', f'name="{f[:2]}_pad"')
    (tmp_path / "my_hand.xml").write_text(xml)
    rig = RigConfig(hand_xml=tmp_path / "my_hand.xml", fingertip_sites={},
                    fingertip_geoms={f: (f"{f[:2]}_pad",) for f in schema.FINGERS})
    scene = build_scene(rig, table=False)
    m = scene.model
    data = _forward(scene, scene.home_q)
    for f in schema.FINGERS:
        s, g = scene.fingertip_sites[f], int(scene.fingertip_geoms[f][0])
        assert m.geom(g).name == f"hand/{f[:2]}_pad"
        assert m.site(s).name == f"hand/{f}_tip_site"
        np.testing.assert_allclose(data.site_xpos[s], data.geom_xpos[g], atol=1e-12)


def test_bad_rig_names_are_reported() -> None:
    with pytest.raises(ValueError, match="no hand joint 'if_abd'"):
        build_scene(RigConfig(hand_joints=("if_abd", *schema.HAND_JOINTS[1:])))
    with pytest.raises(ValueError, match="no site 'tool0'"):
        build_scene(RigConfig(flange_site="tool0"))
    with pytest.raises(FileNotFoundError, match="object 'mug'"):
        build_scene(objects=[ObjectPlacement("mug")])


def test_assets_dir_is_the_package_folder() -> None:
    if "VIBEACT_ASSETS" not in os.environ:
        import vibeact

        assert Path(vibeact.__file__).resolve().parent / "assets" == ASSETS_DIR.resolve()
    assert (ASSETS_DIR / "xarm7.xml").is_file() and (ASSETS_DIR / "leap_right.xml").is_file()


def test_rig_loads_in_mink_and_reaches_the_table(scene: Scene) -> None:
    mink = pytest.importorskip("mink")
    cfg = mink.Configuration(scene.model)
    q0 = scene.model.qpos0.copy()
    q0[scene.qpos_adr] = scene.home_q
    cfg.update(q0)
    T = cfg.get_transform_frame_to_world("hand/index_tip_site", "site")
    np.testing.assert_allclose(T.translation(), cfg.data.site_xpos[scene.fingertip_sites["index"]])
    pytest.importorskip("daqp")
    task = mink.FrameTask("hand/index_tip_site", "site", position_cost=1.0, orientation_cost=0.0, lm_damping=1e-3)
    target = np.array([0.45, 0.0, TABLE_TOP_Z + 0.03])  # above the middle of the table
    task.set_target(mink.SE3.from_translation(target))
    limits = [mink.ConfigurationLimit(scene.model)]
    for _ in range(100):
        vel = mink.solve_ik(cfg, [task], 0.02, "daqp", 1e-3, limits=limits)
        cfg.integrate_inplace(vel, 0.02)
    assert np.linalg.norm(cfg.data.site_xpos[scene.fingertip_sites["index"]] - target) < 0.01
