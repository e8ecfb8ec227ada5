"""The clone's labels against known physics."""

import mujoco
import numpy as np
import pytest
from rig_geometry import unit

from vibeact import schema, tactile
from vibeact.clone.replay import object_velocities, replay_episode
from vibeact.clone.scene import TABLE_TOP_Z, ObjectPlacement, RigConfig, build_scene

FPS = 100.0


def _tangent(d):
    t = np.cross(d, [0.0, 0.0, 1.0])
    return unit(t if np.linalg.norm(t) > 0.1 else np.cross(d, [1.0, 0.0, 0.0]))


def _slide(rig, speed, frames=40):
    d, s = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1], [1, 0, 0], [-1, 0, 0]])
    t = _tangent(d)
    k = np.arange(frames)[:, None]
    base = rig.plate_pose(d, s - 0.001)
    poses = np.repeat(base[None], frames, axis=0)
    poses[:, :3] += t * speed * k / FPS
    state = np.repeat(rig.q[None], frames, axis=0)
    return replay_episode(rig.scene, state, np.zeros_like(state),
                          {"plate": poses, "plate2": np.repeat(rig.poses["plate2"][None], frames, axis=0)}, fps=FPS)


def _contact_frame(rig):
    """Plate side d (the contact normal, pointing from the tip to the plate), its press-in offset s and two
    tangents t1, t2 with (d, t1, t2) orthonormal."""
    d, s = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1], [1, 0, 0], [-1, 0, 0]])
    t1 = _tangent(d)
    return d, s, t1, unit(np.cross(d, t1))


def _move(rig, d, s, velocity, frames=30):
    """The plate pressed 1 mm into the index tip, moving at ``velocity`` (3,) [m/s] in the world."""
    k = np.arange(frames)[:, None]
    poses = np.repeat(rig.plate_pose(d, s - 0.001)[None], frames, axis=0)
    poses[:, :3] += np.asarray(velocity) * k / FPS
    state = np.repeat(rig.q[None], frames, axis=0)
    return replay_episode(rig.scene, state, np.zeros_like(state),
                          {"plate": poses, "plate2": np.repeat(rig.poses["plate2"][None], frames, axis=0)}, fps=FPS)


def test_slip_speed_is_the_norm_over_both_tangents(rig):
    """Sliding along either tangent, or diagonally, gives the sliding speed: the speed is the norm of the two
    friction rows, not one of them (a one-row speed reads at most cos 45° of a diagonal slide)."""
    d, s, t1, t2 = _contact_frame(rig)
    for name, direction in [("t1", t1), ("t2", t2), ("diagonal", unit(t1 + t2)), ("anti-diagonal", unit(t1 - t2)),
                            ("steep", unit(t1 + 3 * t2))]:
        res = _move(rig, d, s, 0.02 * direction)
        assert res.contact[:, 0].all() and not res.contact[:, 1:].any(), name
        np.testing.assert_allclose(res.slip_speed[:, 0], 0.02, rtol=0.10, err_msg=name)


def test_motion_along_the_normal_is_not_slip(rig):
    """Pressing in along the contact normal is no tangential motion: no slip; a slide with a normal component
    reads its tangential part only."""
    d, s, t1, t2 = _contact_frame(rig)
    press = _move(rig, d, s, -0.01 * d, frames=20)  # 10 mm/s into the tip: 1 → 3 mm deep
    assert press.contact[:, 0].all() and np.diff(press.penetration[:, 0]).min() > 0
    assert press.slip_speed[:, 0].max() < 0.001
    oblique = _move(rig, d, s, 0.02 * t2 - 0.01 * d, frames=20)
    np.testing.assert_allclose(oblique.slip_speed[:, 0], 0.02, rtol=0.10)


def test_sliding_at_20_mm_s_is_slip(rig):
    res = _slide(rig, 0.020)
    assert res.contact[:, 0].all() and not res.contact[:, 1:].any()
    np.testing.assert_allclose(res.slip_speed[:, 0], 0.020, rtol=0.10)
    z = tactile.legacy_vector(res.contact, res.slip_speed, FPS)
    assert (z[:, 0] == 1).all()  # b of the index finger
    assert (res.normal_force[:, 0] > 0).all() and (res.penetration[:, 0] > 0).all()


def test_sliding_at_2_mm_s_is_not_slip(rig):
    res = _slide(rig, 0.002)
    assert res.contact[:, 0].all()
    np.testing.assert_allclose(res.slip_speed[:, 0], 0.002, rtol=0.10)
    assert (tactile.legacy_vector(res.contact, res.slip_speed, FPS)[:, 0] == 0).all()


def test_touch_lift_touch_gives_two_onsets_of_three_steps(rig):
    d, s = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1], [1, 0, 0]])
    touch, away = rig.plate_pose(d, s - 0.001), rig.plate_pose(d, s + 0.02)
    plan = [touch] * 10 + [away] * 6 + [touch] * 10 + [away] * 4
    poses = np.stack(plan)
    n = len(poses)
    state = np.repeat(rig.q[None], n, axis=0)
    res = replay_episode(rig.scene, state, np.zeros_like(state),
                         {"plate": poses, "plate2": np.repeat(rig.poses["plate2"][None], n, axis=0)},
                         fps=schema.CONTROL_HZ)
    assert res.contact[:, 0].tolist() == [True] * 10 + [False] * 6 + [True] * 10 + [False] * 4
    e = tactile.legacy_vector(res.contact, res.slip_speed, schema.CONTROL_HZ)[:, 2]
    assert e.tolist() == ([1.0] * 3 + [0.0] * 13) + ([1.0] * 3 + [0.0] * 11)


def test_two_contacts_on_one_tip_take_the_larger_slip(rig):
    d1, s1 = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1]])
    t = _tangent(d1)
    e = unit(np.cross(d1, t))
    d2, s2 = rig.side_only_index("plate2", [e, -e])
    frames = 20
    k = np.arange(frames)[:, None] / FPS
    state = np.repeat(rig.q[None], frames, axis=0)
    for v1, v2 in [(0.020, 0.008), (0.004, 0.015)]:
        p1 = np.repeat(rig.plate_pose(d1, s1 - 0.001)[None], frames, axis=0)
        p2 = np.repeat(rig.plate_pose(d2, s2 - 0.001)[None], frames, axis=0)
        p1[:, :3] += t * v1 * k
        p2[:, :3] += t * v2 * k
        res = replay_episode(rig.scene, state, np.zeros_like(state), {"plate": p1, "plate2": p2}, fps=FPS)
        assert (res.contacts_per_frame >= 2).all()
        np.testing.assert_allclose(res.slip_speed[:, 0], max(v1, v2), rtol=0.10)


def test_still_contact_and_resting_object_have_no_slip(rig):
    d, s = rig.side_only_index("plate", [rig.distal, [0, 0, -1], [0, 0, 1]])
    frames = 10
    state = np.repeat(rig.q[None], frames, axis=0)
    res = replay_episode(rig.scene, state, np.zeros_like(state),
                         {"plate": np.repeat(rig.plate_pose(d, s - 0.001)[None], frames, axis=0),
                          "plate2": np.repeat(rig.poses["plate2"][None], frames, axis=0)}, fps=FPS)
    assert res.contact[:, 0].all()
    assert res.slip_speed.max() < 1e-9
    assert not tactile.legacy_vector(res.contact, res.slip_speed, FPS)[:, 0::3].any()


def test_free_object_resting_on_the_table_under_a_still_hand():
    scene = build_scene(RigConfig(), [ObjectPlacement("cube")])
    frames = 10
    cube = np.tile([0.55, 0.25, TABLE_TOP_Z + 0.0249, 1, 0, 0, 0], (frames, 1))  # resting, 0.1 mm into the top
    state = np.repeat(scene.home_q[None], frames, axis=0)
    res = replay_episode(scene, state, np.zeros_like(state), {"cube": cube}, fps=FPS)
    assert not res.contact.any() and res.slip_speed.max() == 0.0
    assert (object_velocities(cube, FPS) == 0).all()


def test_object_velocities_follow_the_track():
    t = np.arange(20)[:, None] / FPS
    yaw = 0.5 * t[:, 0]  # 0.5 rad/s about z
    poses = np.concatenate([0.03 * t * [1, 0, 0], np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1)],
                           axis=1)
    v = object_velocities(poses, FPS)
    np.testing.assert_allclose(v[:, :3], np.tile([0.03, 0, 0], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(v[:, 5], 0.5, rtol=1e-6)


def test_object_angular_velocity_equals_mujoco_subquat():
    rng = np.random.default_rng(0)
    quats = [np.array([1.0, 0, 0, 0])]
    for i in range(30):  # a wandering orientation, stored with random sign flips (q and -q are one rotation)
        dq = np.r_[1.0, rng.normal(scale=0.05, size=3)]
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, quats[-1], dq / np.linalg.norm(dq))
        quats.append(q * (-1 if i % 3 == 0 else 1))
    poses = np.c_[rng.normal(size=(31, 3)), np.array(quats)]
    v = object_velocities(poses, FPS)
    ref = np.zeros(3)
    for t in range(1, 30):
        mujoco.mju_subQuat(ref, poses[t + 1, 3:], poses[t - 1, 3:])
        np.testing.assert_allclose(v[t, 3:], ref * FPS / 2, atol=1e-9)


def test_fingertip_replay_model_keeps_labels(rig):
    from vibeact.clone.replay import ReplayParams, replay_scene

    res_all = _slide(rig, 0.02)
    rig.scene = replay_scene(rig.scene, ReplayParams())
    res_tips = _slide(rig, 0.02)
    np.testing.assert_array_equal(res_all.contact, res_tips.contact)
    np.testing.assert_allclose(res_all.slip_speed, res_tips.slip_speed, atol=1e-9)
    assert rig.scene.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS


def test_replay_needs_every_scene_object(rig):
    with pytest.raises(ValueError, match="plate2"):
        replay_episode(rig.scene, rig.q[None], rig.zero[None], {"plate": rig.poses["plate"][None]}, fps=FPS)


def test_velocities_from_positions_are_smoothed_derivatives():
    from vibeact.clone.replay import joint_velocities

    t = np.arange(300) / FPS
    q = np.tile(0.3 * np.sin(2 * np.pi * 0.2 * t)[:, None], (1, 23))
    true = 0.3 * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * t)
    noisy = q + np.random.default_rng(0).normal(0, 5e-5, q.shape)  # encoder noise
    smooth = joint_velocities(noisy, FPS, 0.1)
    raw = joint_velocities(noisy, FPS, 0.0)
    err_smooth = np.abs(smooth[10:-10] - true[10:-10, None]).mean()
    err_raw = np.abs(raw[10:-10] - true[10:-10, None]).mean()
    assert err_smooth < 0.002 and err_smooth < err_raw / 4
    # objects: mocap noise of 0.5 mm differentiated at 100 Hz is tens of mm/s unless smoothed
    poses = np.c_[0.01 * t, 0 * t, 0 * t, np.ones_like(t), 0 * t, 0 * t, 0 * t]
    poses[:, :3] += np.random.default_rng(1).normal(0, 5e-4, (len(t), 3))
    v_raw = object_velocities(poses, FPS)[10:-10, 0]
    v_smooth = object_velocities(poses, FPS, 0.1)[10:-10, 0]
    assert np.abs(v_raw - 0.01).mean() > 3 * np.abs(v_smooth - 0.01).mean()


def test_a_finger_moving_over_a_still_plate_slips_at_its_surface_speed(rig):
    """The hand's own motion (joint velocities from the recorded positions) is slip too: flexing the index
    PIP at 0.2 rad/s against a plate on the side of the tip gives the tip surface's tangential speed at the
    contact point, which the test takes from MuJoCo's Jacobian there (J·q̇ minus its normal part)."""
    j = schema.JOINTS.index("hand.if_pip")
    dof = rig.scene.dof_adr[j]
    jac = np.zeros((3, rig.model.nv))
    body = rig.model.geom_bodyid[rig.tip_geom]
    mujoco.mj_jac(rig.model, rig.data, jac, None, rig.data.geom_xpos[rig.tip_geom], body)
    lateral = unit(np.cross(jac[:, dof], rig.distal))  # perpendicular to the tip's motion and to the finger
    d, s = rig.side_only_index("plate", [-lateral, lateral])
    omega, frames = 0.2, 20
    state = np.repeat(rig.q[None], frames, axis=0)
    state[:, j] += omega * np.arange(frames) / FPS
    plate = np.repeat(rig.plate_pose(d, s - 0.001)[None], frames, axis=0)
    far = np.repeat(rig.poses["plate2"][None], frames, axis=0)
    res = replay_episode(rig.scene, state, np.zeros_like(state), {"plate": plate, "plate2": far}, fps=FPS)
    assert res.contact[:, 0].all() and not res.contact[:, 1:].any()
    for t in (0, frames // 2, frames - 1):  # first, middle and last frame
        rig.q, q0 = state[t], rig.q
        rig.forward({"plate": plate[t]})
        rig.q = q0
        cons = [c for c in rig.data.contact[:rig.data.ncon] if rig.tip_geom in (c.geom[0], c.geom[1])]
        assert len(cons) == 1
        n = cons[0].frame[:3]
        mujoco.mj_jac(rig.model, rig.data, jac, None, cons[0].pos, body)
        v = jac[:, dof] * omega
        expected = np.linalg.norm(v - np.dot(v, n) * n)
        assert expected > 0.01
        assert res.slip_speed[t, 0] == pytest.approx(expected, rel=0.05), t


def test_warm_started_solves_keep_the_labels_and_episodes_independent(rig):
    """Warm-starting each frame's constraint solve from the previous frame leaves contact and slip as they
    are (they do not come from the solver) and the normal force within the solver's tolerance; an episode
    replayed after another on the same MjData gives exactly what it gives on its own."""
    from vibeact.clone.replay import ReplayParams

    d, s, t1, _ = _contact_frame(rig)
    frames = 30
    k = np.arange(frames)[:, None]
    poses = np.repeat(rig.plate_pose(d, s - 0.001)[None], frames, axis=0)
    poses[:, :3] += (0.02 * t1 - 0.005 * d) * k / FPS  # sliding while pressing in
    state = np.repeat(rig.q[None], frames, axis=0)
    objs = {"plate": poses, "plate2": np.repeat(rig.poses["plate2"][None], frames, axis=0)}
    cold = replay_episode(rig.scene, state, np.zeros_like(state), objs, fps=FPS, params=ReplayParams(warmstart=False))
    data = mujoco.MjData(rig.model)
    warm = replay_episode(rig.scene, state, np.zeros_like(state), objs, fps=FPS, data=data)
    assert cold.contact[:, 0].all() and cold.normal_force[:, 0].min() > 0
    np.testing.assert_array_equal(warm.contact, cold.contact)
    np.testing.assert_array_equal(warm.slip_speed, cold.slip_speed)
    np.testing.assert_allclose(warm.normal_force, cold.normal_force, rtol=1e-3)
    other = dict(objs, plate=poses[::-1].copy())  # another episode first, on the same data
    replay_episode(rig.scene, state, np.zeros_like(state), other, fps=FPS, data=data)
    again = replay_episode(rig.scene, state, np.zeros_like(state), objs, fps=FPS, data=data)
    np.testing.assert_array_equal(again.normal_force, warm.normal_force)
