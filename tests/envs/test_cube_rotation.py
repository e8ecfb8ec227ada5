"""cube_rotation: env checker, determinism, snapshot, pre-grasp contacts, DR ranges, reward terms, success."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from vibeact import schema
from vibeact.envs import base
from vibeact.envs import cube_rotation as cr

STEPS = 20


@pytest.fixture(scope="module")
def env():
    e = cr.CubeRotationEnv(tactile="full", episode_steps=STEPS)
    yield e
    e.close()


@pytest.fixture(scope="module")
def bare():
    """No randomisation: the authored pre-grasp state as it is."""
    e = cr.CubeRotationEnv(tactile="none", randomize=False, episode_steps=STEPS)
    e.reset(seed=0)
    yield e
    e.close()


def _spin(quat: np.ndarray, yaw: float) -> np.ndarray:
    """Turn a palm-frame quaternion by ``yaw`` about the palm normal (the site's -z)."""
    s = np.zeros(4)
    mujoco.mju_axisAngle2Quat(s, np.array([0.0, 0.0, 1.0]), -yaw)
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, s, quat)
    return out


def _rotated_reward(e: cr.CubeRotationEnv, yaw: float) -> dict[str, float]:
    e.reset(seed=1)
    pose = e.cube_in_palm()
    e.set_cube_in_palm(np.concatenate([pose[:3], _spin(pose[3:], yaw)]))
    return e._reward(np.zeros(e.action_dim))[1]


@pytest.mark.parametrize("variant", ["none", "full"])
def test_check_env(variant):
    e = cr.CubeRotationEnv(tactile=variant, episode_steps=STEPS)
    check_env(e.unwrapped, skip_render_check=True)
    assert e.action_space.shape == (schema.NUM_HAND_JOINTS,)


def test_variants_tactile_size():
    sizes = {}
    for v in base.TACTILE_VARIANTS:
        space = cr.CubeRotationEnv(tactile=v, episode_steps=STEPS).observation_space
        sizes[v] = space["tactile"].shape[0] if "tactile" in space.spaces else 0
    assert [sizes[v] for v in ("none", "onset", "onset+slip", "full", "dense", "dense+smoother")] == [0, 4, 8, 12,
                                                                                                      12, 12]


def test_registered():
    import vibeact.envs  # noqa: F401

    e = gym.make("vibeact/CubeRotation-v0", tactile="full", episode_steps=STEPS)
    assert isinstance(e.unwrapped, cr.CubeRotationEnv)
    e.close()


def test_same_seed_same_rollout(env):
    def rollout():
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(3)
        out = [obs]
        rewards = []
        for _ in range(STEPS):
            obs, r, _, _, _ = env.step(rng.uniform(-1, 1, env.action_dim))
            out.append(obs)
            rewards.append(r)
        return out, rewards

    (o1, r1), (o2, r2) = rollout(), rollout()
    assert r1 == r2
    for a, b in zip(o1, o2, strict=True):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])


def test_snapshot_restores_exactly(env):
    env.reset(seed=11)
    s1 = (env.data.qpos.copy(), env.data.qvel.copy(), env.targets.copy())
    for _ in range(5):
        env.step(env.action_space.sample())
    env.reset(seed=11)
    s2 = (env.data.qpos.copy(), env.data.qvel.copy(), env.targets.copy())
    for a, b in zip(s1, s2, strict=True):
        np.testing.assert_array_equal(a, b)


def test_pregrasp_contact_state(bare, env):
    # authored state: cube resting on the palm, all four fingertips on its side faces, palm up
    assert bare.tips_on_cube().all()
    np.testing.assert_allclose(bare.palm_normal(), [0.0, 0.0, 1.0], atol=1e-3)
    np.testing.assert_allclose(bare.palm_frame()[0], cr.PALM_POS, atol=2e-3)
    pose = bare.cube_in_palm()
    assert abs(-pose[2] - cr.CUBE_HALF) < 2e-3  # resting on the palm surface
    assert not bare._dropped()
    # holding still keeps it in hand
    for _ in range(STEPS):
        _, _, _, _, info = bare.step(np.zeros(bare.action_dim))
    assert not info["dropped"] and bare.tips_on_cube().sum() >= 3
    # randomised episodes (the pre-grasp's held state, 10 seeds): resting in the palm, ≥ 2 fingertips on it
    held = 0
    for seed in range(10):
        env.reset(seed=seed)
        resting = abs(-env.cube_in_palm()[2] - cr.CUBE_HALF) < 3e-3
        held += bool(env.tips_on_cube().sum() >= 2 and not env._dropped() and resting)
    assert held >= 9


def test_dr_in_range(env):
    # Table S.3: friction U(0.5, 1.5)·μ0, mass U(0.7, 1.3)·m0, cube COM U(−5, 5) mm per axis
    h = env.scene.objects[cr.CUBE]
    coms, frictions, masses = [], [], []
    for seed in range(6):
        env.reset(seed=seed)
        coms.append(env.model.body_ipos[h.body_id] - env._cube_ipos)
        frictions.append(env.model.geom_friction[h.geom_ids[0], 0] / 1.0)  # docs/tasks.md: μ0 = 1.0
        masses.append(env.model.body_mass[h.body_id] / 0.1)  # cube.xml: 0.1 kg
        assert env.tips_on_cube().sum() >= 2 and not env._dropped()
    coms, frictions, masses = np.array(coms), np.array(frictions), np.array(masses)
    assert np.abs(coms).max() <= 0.005 + 1e-12 and coms.std() > 0.001
    assert ((frictions >= 0.5 - 1e-9) & (frictions <= 1.5 + 1e-9)).all() and np.ptp(frictions) > 0.2
    assert ((masses >= 0.7 - 1e-9) & (masses <= 1.3 + 1e-9)).all() and np.ptp(masses) > 0.1


def test_rotation_reward_is_the_papers_rate():
    # 1.25 · θ̇ with θ̇ = Δθ / 15 ms: a 0.02 rad turn in one action gives 1.25 · 0.02 / 0.015 = 5/3
    e = cr.CubeRotationEnv(tactile="none", randomize=False, episode_steps=STEPS)
    plus, minus = _rotated_reward(e, 0.02), _rotated_reward(e, -0.02)
    assert plus["rotation"] == pytest.approx(5.0 / 3.0, rel=1e-3)
    assert minus["rotation"] == pytest.approx(-5.0 / 3.0, rel=1e-3)
    assert plus["fallen"] == 0.0
    # the same turn about an axis in the palm plane pays (almost) nothing
    e.reset(seed=1)
    pose = e.cube_in_palm()
    tilt, out = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(tilt, np.array([1.0, 0.0, 0.0]), 0.02)
    mujoco.mju_mulQuat(out, tilt, pose[3:])
    e.set_cube_in_palm(np.concatenate([pose[:3], out]))
    assert abs(e._reward(np.zeros(e.action_dim))[1]["rotation"]) < 1e-6


def test_fallen_penalty_once():
    e = cr.CubeRotationEnv(tactile="none", randomize=False, episode_steps=STEPS)
    e.reset(seed=0)
    assert not e._dropped()
    e.set_object_pose(cr.CUBE, (0.45, 0.25, cr.TABLE_TOP_Z + cr.CUBE_HALF, 1.0, 0.0, 0.0, 0.0))
    _, r, terminated, _, info = e.step(np.zeros(e.action_dim))
    assert info["dropped"] and not info["success"] and not terminated  # fixed-length episodes
    assert info["reward_terms"]["fallen"] == -10.0 and r == pytest.approx(-10.0)
    for _ in range(3):
        _, r, terminated, _, info = e.step(np.zeros(e.action_dim))
        assert info["dropped"] and info["reward_terms"]["fallen"] == 0.0 and info["reward_terms"]["rotation"] == 0.0
        assert not terminated


def test_config_changes_the_reward():
    import dataclasses

    cfg = dataclasses.replace(cr.CubeRotationEnv.default_config(), rotation=2.5, fallen=-1.0)
    e = cr.CubeRotationEnv(tactile="none", randomize=False, episode_steps=STEPS, config=cfg)
    assert _rotated_reward(e, 0.02)["rotation"] == pytest.approx(2.5 * 0.02 / 0.015, rel=1e-3)
    with pytest.raises(TypeError, match="CubeRotationConfig"):
        cr.CubeRotationEnv(config=base.TaskConfig())


def test_success_reachable():
    e = cr.CubeRotationEnv(tactile="none", randomize=False, episode_steps=STEPS)
    e.reset(seed=0)
    assert not e._success()
    for _ in range(int(np.ceil(e.config.success_angle / 0.02)) + 1):
        pose = e.cube_in_palm()
        e.set_cube_in_palm(np.concatenate([pose[:3], _spin(pose[3:], 0.02)]))
        e._reward(np.zeros(e.action_dim))
    assert e.angle >= np.pi / 2
    assert e._success()


def test_scripted_finger_turn_beats_holding_and_random():
    """A scripted policy (index/middle/ring ab/adduction turned together, 0.5 of full scale: the tips push the
    cube's sides the same way round) turns the cube the rewarded way and out-earns holding still and a uniform
    random policy, with all of Table S.3 on (seeds 0-2, one 60-action episode each; on seeds 0-9 the turn earned
    16-18, holding 0.1-1.3, random -34-13)."""
    steps = 60
    env = cr.CubeRotationEnv(tactile="full", episode_steps=steps)

    def run(seed: int, policy) -> tuple[float, float]:
        env.reset(seed=seed)
        total = 0.0
        for _ in range(steps):
            _, r, _, truncated, _ = env.step(policy())
            total += r
        assert truncated  # exactly one episode, nothing stepped past its end
        return total, env.angle

    turn = np.zeros(16)
    turn[[1, 5, 9]] = -0.5  # the *_rot joints of index, middle, ring
    for seed in range(3):
        rng = np.random.default_rng(seed)
        turned, angle = run(seed, lambda: turn)
        held, _ = run(seed, lambda: np.zeros(16))
        random, _ = run(seed, lambda rng=rng: rng.uniform(-1, 1, 16))
        assert angle > 0.1
        assert turned > held and turned > random
    env.close()
