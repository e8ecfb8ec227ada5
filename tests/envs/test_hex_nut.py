"""hex_nut_fingers: env checker, determinism, snapshot, pre-grasp contacts, DR, scripted spin, reward terms, success."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from vibeact.envs import hex_nut as hn
from vibeact.envs.base import TACTILE_VARIANTS
from vibeact.envs.hex_nut import HexNutFingersEnv


@pytest.fixture(scope="module")
def env():
    e = HexNutFingersEnv(tactile="full", episode_steps=30)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("variant", ["none", "full"])
def test_check_env(variant):
    check_env(HexNutFingersEnv(tactile=variant, episode_steps=10).unwrapped, skip_render_check=True)


def test_variants_tactile_size():
    sizes = []
    for v in TACTILE_VARIANTS:
        space = HexNutFingersEnv(tactile=v, episode_steps=5).observation_space.spaces
        sizes.append(space["tactile"].shape[0] if "tactile" in space else 0)
    assert sizes == [0, 4, 8, 12, 12, 12]


def _rollout(e, seed):
    obs, _ = e.reset(seed=seed)
    rng = np.random.default_rng(2)
    out, rewards = [np.concatenate([v.ravel() for v in obs.values()])], []
    for _ in range(20):
        obs, r, _, _, _ = e.step(rng.uniform(-1, 1, e.action_dim))
        out.append(np.concatenate([v.ravel() for v in obs.values()]))
        rewards.append(r)
    return np.stack(out), np.asarray(rewards)


def test_same_seed_same_rollout(env):
    o1, r1 = _rollout(env, 4)
    o2, r2 = _rollout(env, 4)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)


def test_snapshot_restores_exactly(env):
    env.reset(seed=3)
    s1 = env.data.qpos.copy(), env.data.qvel.copy()
    env.step(np.ones(env.action_dim))
    env.reset(seed=3)
    np.testing.assert_array_equal(s1[0], env.data.qpos)
    np.testing.assert_array_equal(s1[1], env.data.qvel)


def test_pregrasp_on_ten_seeds_and_assembly_dr(env):
    held, offsets = 0, []
    for seed in range(10):
        env.reset(seed=seed)
        nut, bolt = env.object_pose("nut"), env.object_pose("bolt")
        off = env.assembly_offset
        offsets.append(off)
        # the hinge holds the nut on the bolt's axis, where the assembly was moved (±1.5 cm per axis)
        np.testing.assert_allclose(bolt[:2], np.asarray(hn.BOLT_XY) + off, atol=0.002)
        assert np.linalg.norm(nut[:2] - bolt[:2]) < 0.002
        held += bool(env.nut_touches().sum() >= 2 and not env._dropped())
    offsets = np.array(offsets)
    assert held >= 9
    assert np.abs(offsets).max() <= 0.015 + 1e-12 and np.ptp(offsets) > 0.01


def test_hinge_leaves_only_the_spin(env):
    env.reset(seed=0)
    nut0 = env.object_pose("nut")
    h = env.scene.objects["nut"]
    env.data.qvel[h.dof_adr] = [0.3, 0.3, 0.3, 2.0, 2.0, 5.0]  # shove it in every direction
    for _ in range(10):
        env.step(np.zeros(env.action_dim))
    nut = env.object_pose("nut")
    assert np.linalg.norm(nut[:3] - nut0[:3]) < 0.003
    w, x, y, _ = nut[3:]
    assert 1.0 - 2.0 * (x * x + y * y) > np.cos(np.deg2rad(3.0))  # the axis stays vertical


def test_scripted_palm_sweep_spins_nut_clockwise_and_beats_random(env):
    def run(policy) -> float:
        env.reset(seed=1)
        return sum(env.step(policy())[1] for _ in range(30))

    a = np.zeros(env.action_dim)
    a[1] = 1.0  # palm +y: the tips beside the -x flats drag the nut clockwise seen from above
    scripted = run(lambda: a)
    assert env.rotation > 0.3 and not env._dropped()
    rng = np.random.default_rng(0)
    assert scripted > run(lambda: rng.uniform(-1, 1, env.action_dim))


def _turn_nut(env, dyaw):
    nut = env.object_pose("nut")
    yaw = hn._yaw(nut[3:]) + dyaw
    nut[3:] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    env.set_object_pose("nut", nut)
    mujoco.mj_forward(env.model, env.data)


def test_reward_terms_on_constructed_states(env):
    env.reset(seed=0)
    on = int(env.nut_touches().sum())
    dq = env.q()[7:] - np.asarray(env.grasp["hand_targets"])
    _turn_nut(env, -0.03)  # 0.03 rad clockwise in one action: θ̇ = −2 rad/s
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["spin"] == pytest.approx(8.0 * 0.03 / 0.015, rel=1e-6)  # +8·(−θ̇)₊ = 16
    assert terms["contact"] == float(on)  # +1 per fingertip on the nut
    assert terms["grip"] == pytest.approx(-0.1 * float(dq @ dq))
    rev = 0.03 / (2 * np.pi)
    assert terms["ratchet"] == pytest.approx(200.0 * rev) and terms["spin_bonus"] == pytest.approx(5.0 * rev)
    assert terms["fresh_hold"] == (0.5 if on >= 2 else 0.0)
    # counter-clockwise: no spin, and the ratchet pays only new best revolutions
    _turn_nut(env, +0.03)
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["spin"] == 0.0 and terms["ratchet"] == 0.0
    _turn_nut(env, -0.03)  # back to the best: still nothing new
    assert env._reward(np.zeros(env.action_dim))[1]["ratchet"] == pytest.approx(0.0, abs=1e-9)
    _turn_nut(env, -0.03)  # past it: 0.03 rad of new best
    assert env._reward(np.zeros(env.action_dim))[1]["ratchet"] == pytest.approx(200.0 * rev, rel=1e-6)
    # the wrist ceiling: −50 per metre above start + 2 cm
    env._ceiling = float(env.data.site_xpos[env.palm_site][2]) - 0.01
    assert env._reward(np.zeros(env.action_dim))[1]["ceiling"] == pytest.approx(-0.5)


def test_success_after_one_flat(env):
    env.reset(seed=0)
    for _ in range(12):
        _turn_nut(env, -np.pi / 3 / 11)
        env._reward(np.zeros(env.action_dim))
    assert env.revolutions() >= 1 / 6 and env._success()


def test_drop_when_the_hand_lets_go(env):
    env.reset(seed=0)
    nut = env.scene.objects["nut"].geom_ids
    env.model.geom_contype[nut] = env.model.geom_conaffinity[nut] = 0  # the fingers pass through: no contact
    try:
        total = []
        for _ in range(env.config.drop_actions + 2):
            _, r, term, _, info = env.step(np.zeros(env.action_dim))
            total.append(info["reward_terms"]["drop"])
            assert not term
        assert info["dropped"] and total.count(-15.0) == 1 and sum(total) == -15.0
    finally:
        env.model.geom_contype[nut] = 1
        env.model.geom_conaffinity[nut] = 1 | hn.COLLAR_BIT
