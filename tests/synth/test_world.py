"""The synthetic rig's world: perturbed physics, true contact extraction, device logs, audio clock, truth log."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import soundfile as sf

from vibeact import schema
from vibeact.clone.scene import ObjectPlacement, build_scene
from vibeact.synth.behaviours import (
    F_INDEX,
    OPEN_HAND,
    HandIK,
    Keyframe,
    Move,
    Operator,
    SurfaceGeometry,
    _touch_keyframe,
    hand_posture,
    palm_quat,
)
from vibeact.synth.session import AudioClockWriter, truth_log
from vibeact.synth.world import (
    FREE_OBJECTS,
    RIG_NAME,
    PhysicsParams,
    RigRecorder,
    SensorParams,
    StepTruth,
    World,
    quat_angle,
)

UP = np.array([0.0, 0.0, 1.0])


def test_params_are_seeded_and_serialisable():
    for kind in ("fixed-object", "moving-object"):
        a = PhysicsParams.sample(np.random.default_rng(5), kind)
        b = PhysicsParams.sample(np.random.default_rng(5), kind)
        c = PhysicsParams.sample(np.random.default_rng(6), kind)
        assert a == b and a != c
        json.dumps(a.to_json())
        json.dumps(SensorParams.sample(np.random.default_rng(5), kind).to_json())
        assert all(0.7 <= s <= 1.3 for s in a.friction_scale.values())
        assert all(0.8 <= s <= 1.2 for s in a.mass_scale.values())
    s = SensorParams.sample(np.random.default_rng(1), "fixed-object")
    assert 200 <= s.robot_hz <= 250 and 0.0 < s.audio_offset_s < 0.1 and 20 <= abs(s.audio_drift_ppm) <= 50
    assert 0 < np.linalg.norm(s.calibration_error[RIG_NAME][:3]) < 5e-3


def test_world_differs_from_the_clone():
    p = PhysicsParams.sample(np.random.default_rng(2), "moving-object")
    world = World(p)
    clone = build_scene(objects=[ObjectPlacement(n) for n in FREE_OBJECTS]).model
    m = world.model
    for name, s in p.friction_scale.items():
        g = m.geom(name).id
        assert m.geom_friction[g, 0] == pytest.approx(clone.geom_friction[clone.geom(name).id, 0] * s)
    for name, s in p.mass_scale.items():
        assert m.body_mass[m.body(name).id] == pytest.approx(clone.body_mass[clone.body(name).id] * s)
    act = np.concatenate([world.scene.arm_actuators, world.scene.hand_actuators])
    np.testing.assert_allclose(m.actuator_gainprm[act, 0], clone.actuator_gainprm[act, 0] * p.kp_scale)
    assert m.opt.timestep == 0.001
    assert world.arm_lag >= 1 and world.hand_lag >= 1


def test_fixed_rig_is_static():
    p = PhysicsParams.sample(np.random.default_rng(3), "fixed-object")
    world = World(p)
    assert world.model.nq == schema.NUM_JOINTS  # the rig has no joint in the world
    world.reset(np.r_[world.scene.home_q[:7], OPEN_HAND], seed=0)
    truth = StepTruth.zeros(15)
    for _ in range(20):
        truth.clear()
        world.run(world.joint_positions(), truth)
    body = world.fixed_body[RIG_NAME]
    np.testing.assert_allclose(world.data.xpos[body], p.object_poses[RIG_NAME][:3], atol=1e-12)


@pytest.fixture(scope="module")
def slide():
    """The index fingertip touches the mid surface, presses at 2 N and slides 20 mm at 20 mm/s."""
    p = PhysicsParams.sample(np.random.default_rng(4), "fixed-object")
    world = World(p)
    q0 = np.r_[world.scene.home_q[:7], OPEN_HAND]
    world.reset(q0, seed=1)
    ik = HandIK()
    ik.reset(q0)
    pos, quat = ik.palm_pose()
    op = Operator(world, ik, np.random.default_rng(0), Keyframe(pos, quat, {}, OPEN_HAND.copy()))
    geo = SurfaceGeometry.of(world)
    hand = hand_posture({F_INDEX: (0.7, 0.55, 0.35)})
    touch = _touch_keyframe(ik, (F_INDEX,), hand, palm_quat(0.0, 0.3), geo.point(1, np.array([0.0, -0.01])))
    above = touch.shifted(0.02 * UP)
    contact = touch.shifted(-0.0005 * UP)
    far = contact.shifted(0.02 * geo.axes[1])
    moves = [op.to(above.free(), 0.2), Move(above.free(), above, 0.15), Move(above, contact, 0.4, "linear"),
             Move(contact, contact, 0.8, "linear", force=2.0), Move(contact, far, 1.0, "linear", "slide", force=2.0),
             Move(far, far.shifted(0.03 * UP), 0.5)]
    op.start(iter(moves), 0.0)
    n = int(sum(mv.duration for mv in moves) / schema.CONTROL_DT) + 2
    truth = StepTruth.zeros(15 * n)
    for i in range(n):
        world.run(op.command(i * schema.CONTROL_DT), truth, offset=15 * i)
        op.observe(truth, slice(15 * i, 15 * i + 15))
    times = np.cumsum([0.0] + [mv.duration for mv in moves])
    return truth, times


def test_truth_of_a_touch_and_slide(slide):
    truth, times = slide
    c = truth.contact[:, F_INDEX]
    assert not truth.contact[: int(times[2] * 1000)].any()  # nothing touched on the way
    assert not truth.contact[:, [1, 2, 3]].any()  # only the index tip
    onset = np.flatnonzero(c[1:] & ~c[:-1]) + 1
    assert len(onset) >= 1 and truth.approach_speed[onset[0], F_INDEX] > 0.0
    press = slice(int((times[3] + 0.4) * 1000), int(times[4] * 1000))
    assert c[press].all()
    assert truth.normal_force[press, F_INDEX].mean() == pytest.approx(2.0, rel=0.35)
    glide = slice(int((times[4] + 0.3) * 1000), int((times[5] - 0.1) * 1000))
    assert c[glide].mean() > 0.95
    assert np.median(truth.slip_speed[glide, F_INDEX]) == pytest.approx(0.02, rel=0.35)
    assert truth.slip_speed[press, F_INDEX].mean() < 0.005
    assert (truth.texture_freq[glide, F_INDEX] == 800.0).all()  # the mid surface's texture
    assert not c[-100:].any()  # released


def test_recorder_adds_device_errors():
    p = PhysicsParams.sample(np.random.default_rng(7), "moving-object")
    s = SensorParams.sample(np.random.default_rng(7), "moving-object")
    world = World(p)
    q0 = np.r_[world.scene.home_q[:7], OPEN_HAND]
    world.reset(q0, seed=2)
    rec = RigRecorder(s, FREE_OBJECTS, 11, world, 2.0)
    truth = StepTruth.zeros(15)
    for _ in range(100):
        truth.clear()
        world.run(q0, truth, recorder=rec)
    robot = rec.robot_log()
    t = robot[schema.RAW_TIME_COLUMN]
    assert (np.diff(t) > 0).all() and len(t) == pytest.approx(1.5 * s.robot_hz, abs=3)
    pos = np.stack([robot[c] for c in schema.raw_joint_columns("pos")], axis=1)
    target = np.stack([robot[c] for c in schema.raw_joint_columns("target")], axis=1)
    np.testing.assert_array_equal(target, np.repeat(q0[None], len(t), axis=0))
    assert np.abs(pos - target).max() > 1e-3  # servo tracking error (sag, gains, lag, noise)
    hand = pos[:, schema.NUM_ARM_JOINTS:]
    tick = 2 * np.pi / 4096
    np.testing.assert_allclose(hand / tick, np.round(hand / tick), atol=1e-6)  # encoder ticks
    mocap = rec.mocap_log()
    times, true = rec.true_poses()
    keep = np.isin(times, mocap[schema.RAW_TIME_COLUMN])
    for i, name in enumerate(FREE_OBJECTS):
        logged = np.stack([mocap[c] for c in schema.raw_pose_columns(name)], axis=1)
        err = np.linalg.norm(logged[:, :3] - true[keep, i, :3], axis=1)
        assert 1e-4 < np.sqrt(np.mean(err**2)) < 2e-3  # about 0.5 mm
        ang = quat_angle(logged[:, 3:], true[keep, i, 3:])
        assert np.radians(0.05) < np.sqrt(np.mean(ang**2)) < np.radians(1.5)  # about 0.3 degrees


def test_truth_log_windows():
    n = 200
    contact = np.zeros((n, 4), dtype=bool)
    contact[44:80, 0] = True  # steps at times 45 ... 80 ms
    force = np.zeros((n, 4))
    force[:, 1] = np.arange(n) + 1.0  # force = step time in ms
    slip = np.zeros((n, 4))
    cols = truth_log(contact, force, slip)
    t = cols[schema.RAW_TIME_COLUMN]
    np.testing.assert_allclose(t[:3], [0.005, 0.015, 0.025])
    c = cols["index.contact"]
    # row k (stamp k/100 - 5 ms) holds the contact of the 10 ms centred on k/100
    assert c[np.searchsorted(t, 0.04, side="right") - 1] == 0.0  # 35-45 ms: 1 of 10 steps
    assert c[np.searchsorted(t, 0.05, side="right") - 1] == 1.0
    assert c[np.searchsorted(t, 0.08, side="right") - 1] == 1.0  # 75-85 ms: 6 of 10
    assert c[np.searchsorted(t, 0.09, side="right") - 1] == 0.0
    # forces are means over the 10 ms centred on the stamp: interpolating at k/100 gives the value there
    f = np.interp(0.1, t, cols["middle.normal_force"])
    assert f == pytest.approx(100.0, abs=0.6)


@pytest.mark.parametrize("drift", [40.0, -50.0])
def test_audio_clock_resampling(tmp_path, drift):
    sr, offset = 48_000, 0.0213
    preroll = int(np.ceil(offset * 1000 + 3)) * 48
    path = tmp_path / "a.flac"
    w = AudioClockWriter(path, offset, drift, preroll)
    f0 = 440.0
    n = 2 * sr
    t = (np.arange(n) - preroll) / sr  # world time of each pushed sample
    x = 0.5 * np.sin(2 * np.pi * f0 * t)[:, None] * np.ones((1, 8))
    for i in range(0, n, 7200):
        w.push(x[i:i + 7200])
    w.close()
    y, rate = sf.read(path, dtype="float64")
    assert rate == sr and y.shape[1] == 8 and sf.info(path).subtype == "PCM_24"
    j = np.arange(len(y))
    robot = (j / sr - offset) / (1 + drift * 1e-6)  # the robot (world) time of each audio sample
    np.testing.assert_allclose(y[:, 3], 0.5 * np.sin(2 * np.pi * f0 * robot), atol=2e-5)
    assert len(y) / sr > (n - preroll) / sr * (1 + drift * 1e-6) + offset - 0.01


def test_ik_reaches_a_fingertip_target():
    ik = HandIK()
    q0 = np.r_[ik.arm_home, OPEN_HAND]
    ik.reset(q0)
    pos, quat = ik.palm_pose()
    hand = hand_posture({F_INDEX: (0.6, 0.5, 0.3)})
    tip = ik.tip_in_palm(hand)[F_INDEX]
    goal = pos + 0.05 * UP + np.array([0.03, 0.0, 0.0])
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    k = Keyframe(goal - R.reshape(3, 3) @ tip, quat, {F_INDEX: goal}, hand)
    for _ in range(200):
        ik.step(k)
    site = ik.config.get_transform_frame_to_world(ik.tip_tasks[F_INDEX].frame_name, "site").translation()
    assert np.linalg.norm(site - goal) < 1e-3
