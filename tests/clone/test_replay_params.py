"""ReplayParams behaviour: the hand-frame object filter (geometry and smoothing worked by hand)."""

from __future__ import annotations

import numpy as np
import pytest

from vibeact.clone.replay import (
    ReplayParams,
    compose_poses,
    filter_object_track,
    object_velocities,
    relative_poses,
    smooth_poses,
)

FPS = 100.0


def yaw_quat(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], axis=-1)


def test_relative_pose_worked_by_hand():
    # palm at (1, 0, 0) turned 90 degrees about z; object at (1, 1, 0) with the same yaw:
    # in the palm frame the world offset (0, 1, 0) is (1, 0, 0), and the relative rotation is none
    ref = np.r_[1.0, 0.0, 0.0, yaw_quat(np.pi / 2)][None]
    pose = np.r_[1.0, 1.0, 0.0, yaw_quat(np.pi / 2)][None]
    rel = relative_poses(ref, pose)
    np.testing.assert_allclose(rel[0], [1, 0, 0, 1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(compose_poses(ref, rel), pose, atol=1e-12)


def palm_track(n: int) -> np.ndarray:
    """A palm swinging 5 cm at 2 Hz along x while turning +-0.3 rad about z."""
    t = np.arange(n) / FPS
    return np.c_[0.5 + 0.05 * np.sin(4 * np.pi * t), 0 * t, 0.3 + 0 * t, yaw_quat(0.3 * np.sin(4 * np.pi * t))]


def test_a_held_object_keeps_the_palms_motion_exactly():
    # rigidly held: the palm-frame track is constant, so smoothing it changes nothing, however fast the palm
    # moves; smoothing the same track in the world frame over 0.3 s flattens the 2 Hz swing by millimetres
    n = 300
    palm = palm_track(n)
    held = compose_poses(palm, np.tile([0.03, 0.01, -0.02, *yaw_quat(0.2)], (n, 1)))
    out = filter_object_track(held, palm, FPS, 0.3)
    np.testing.assert_allclose(out, held, atol=1e-9)
    world = smooth_poses(held, FPS, 0.3)
    assert np.abs(world[:, :3] - held[:, :3]).max() > 0.003


def test_a_resting_object_is_smoothed_in_the_world_frame():
    # a still object under a moving palm: white mocap noise of sigma through a quadratic Savitzky-Golay
    # smoother of N = 31 points keeps sqrt(3 (3 N^2 - 7) / (4 N (N^2 - 4))) = 0.270 of its std at the centre
    n, sigma = 2000, 0.5e-3
    rng = np.random.default_rng(0)
    rest = np.r_[0.5, 0.1, 0.1, 1.0, 0.0, 0.0, 0.0]
    noisy = np.tile(rest, (n, 1))
    noisy[:, :3] += rng.normal(0.0, sigma, (n, 3))
    out = filter_object_track(noisy, palm_track(n), FPS, 0.31)
    core = slice(50, n - 50)
    ratio = np.std(out[core, :3] - rest[:3]) / sigma
    N = 31
    assert ratio == pytest.approx(np.sqrt(3 * (3 * N**2 - 7) / (4 * N * (N**2 - 4))), rel=0.15)
    # and its velocity noise drops below the 5 mm/s slip threshold the raw track exceeds
    raw_v = np.linalg.norm(object_velocities(noisy, FPS, 0.1)[core, :3], axis=1)
    out_v = np.linalg.norm(object_velocities(out, FPS, 0.1)[core, :3], axis=1)
    assert np.percentile(raw_v, 90) > 0.005 > np.percentile(out_v, 90)


def test_object_filter_params_are_checked():
    assert ReplayParams().object_filter in ("none", "hand")
    with pytest.raises(ValueError, match="object_filter"):
        ReplayParams(object_filter="kalman")
    with pytest.raises(ValueError, match="object_window_s"):
        ReplayParams(object_window_s=-1.0)


def test_palm_poses_equal_mujoco_forward_kinematics():
    """The whole-episode forward kinematics of the palm equals mj_kinematics frame by frame."""
    import mujoco

    from vibeact.clone.replay import palm_poses
    from vibeact.clone.scene import ObjectPlacement, RigConfig, build_scene

    scene = build_scene(RigConfig(), [ObjectPlacement("cube")])
    m = scene.model
    rng = np.random.default_rng(3)
    state = rng.uniform(-1.5, 1.5, (50, len(scene.qpos_adr)))
    fast = palm_poses(scene, state)
    data = mujoco.MjData(m)
    body = m.body(scene.rig.hand_prefix + scene.rig.hand_root_body).id
    for t in range(len(state)):
        data.qpos[scene.qpos_adr] = state[t]
        mujoco.mj_kinematics(m, data)
        np.testing.assert_allclose(fast[t, :3], data.xpos[body], atol=1e-12)
        np.testing.assert_allclose(fast[t, 3:], data.xquat[body], atol=1e-12)
