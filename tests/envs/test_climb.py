"""Climb tasks: env checker, determinism, snapshot, pre-grasp contacts, DR ranges, rewards, success."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from vibeact.envs import climb
from vibeact.envs.base import HAND_DELTA


@pytest.fixture(scope="module")
def cracker():
    return climb.CrackerClimbEnv(tactile="full", episode_steps=20)


@pytest.mark.parametrize("variant", ["none", "full"])
@pytest.mark.parametrize("cls", [climb.CrackerClimbEnv, climb.PegClimbEnv])
def test_check_env(cls, variant):
    check_env(cls(tactile=variant, episode_steps=5), skip_render_check=True)


def test_tactile_sizes():
    sizes = [climb.CrackerClimbEnv(tactile=v, episode_steps=2).observation_space.spaces.get("tactile")
             for v in ("none", "onset", "onset+slip", "full", "dense", "dense+smoother")]
    assert [0 if s is None else s.shape[0] for s in sizes] == [0, 4, 8, 12, 12, 12]


def _rollout(env, seed):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out, rews = [obs["proprio"].copy()], []
    for _ in range(20):
        obs, r, *_ = env.step(rng.uniform(-1, 1, env.action_dim))
        out.append(obs["proprio"].copy())
        rews.append(r)
    return np.stack(out), np.array(rews)


def test_same_seed_same_rollout(cracker):
    a, ra = _rollout(cracker, 3)
    b, rb = _rollout(cracker, 3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)


def test_snapshot_restores(cracker):
    cracker.reset(seed=5)
    s1 = cracker.data.qpos.copy()
    cracker.step(np.ones(cracker.action_dim))
    cracker.reset(seed=5)
    np.testing.assert_array_equal(s1, cracker.data.qpos)


@pytest.fixture(scope="module")
def peg():
    return climb.PegClimbEnv(tactile="full", episode_steps=20)


def test_pregrasp_contacts_peg_nominal():
    e = climb.PegClimbEnv(tactile="none", randomize=False, episode_steps=2)
    e.reset(seed=0)
    assert e.on_object.tolist() == [True, True, False, False]
    assert e.contact_height() <= 0.4 and e.tilt() < np.deg2rad(5.0)


@pytest.mark.parametrize("name", ["cracker", "peg"])
def test_pregrasp_contacts(name, request):
    """2-3 fingertips lightly on the near face, LOW (room to climb), object upright and in place: with and
    without the default randomisation (pose jitter of object + backstop, then the adaptive re-close; the peg's
    is force-targeted and centres the tip pair on the face: 20 seeds)."""
    env = request.getfixturevalue(name)
    plain = type(env)(tactile="none", randomize=False, episode_steps=2)
    nominal = np.asarray(env.objects[0].pose[:2])
    for e, seeds in ((plain, [0]), (env, range(20 if name == "peg" else 10))):
        for seed in seeds:
            e.reset(seed=seed)
            on = e.on_object
            assert on[list(e.obj.fingers)].all() and on.sum() == len(e.obj.fingers), (seed, on)
            assert e.contact_height() <= 0.4 < climb.SUCCESS_HEIGHT
            assert e.tilt() < np.deg2rad(5.0) and not e._dropped()
            assert np.abs(e.object_pose()[:2] - nominal).max() < 0.5 * e.dr.object_xy + 0.004
            assert e.normal_force[list(e.obj.fingers)].max() < 5.0  # a light touch
            if e.obj.press_force is not None:  # both tips carry a share of the press
                f = e.object_forces()[list(e.obj.fingers)]
                assert f.min() > 0.25 and f.max() < 3.0, (seed, f)


def test_peg_cradle_and_force_close(peg):
    """The peg's backstop has side walls (clear of the peg); the force-targeted close follows the face sideways."""
    names = [peg.model.geom(i).name for i in range(peg.model.ngeom)]
    assert {"climb_cradle_l", "climb_cradle_r"} <= set(names)
    peg.reset(seed=4)
    assert peg.object_contacts()[:2].all()
    stop = peg.model.body("climb_backstop").id
    walls = [peg.model.geom(n).id for n in ("climb_cradle_l", "climb_cradle_r")]
    assert all(peg.model.geom_bodyid[w] == stop for w in walls)
    face = peg._face_centre_y()
    assert abs(peg.tip_positions()[:2, 1].mean() - face) < 0.002


def test_dr_in_range(cracker):
    nominal = np.asarray(cracker.objects[0].pose[:2])
    for seed in range(3):
        cracker.reset(seed=seed)
        assert np.abs(cracker.object_pose()[:2] - nominal).max() < 0.5 * cracker.dr.object_xy + 0.01


def test_rewards_and_drop(cracker):
    cracker.reset(seed=0)
    zero = np.zeros(cracker.action_dim)
    _, r, *_ , info = cracker.step(zero)
    assert not info["dropped"]
    pose = cracker.object_pose()
    pose[0] += 0.2  # pushed away
    cracker.set_object_pose(cracker.obj.name, pose)
    _, r2, *_, info2 = cracker.step(zero)
    assert info2["dropped"] and info2["reward_terms"]["drop"] == climb.W_DROP
    assert r2 < r


def test_progress_rewarded(cracker):
    cracker.reset(seed=0)
    cracker._h_prev = cracker.contact_height() - 0.01  # tips higher than before → positive progress
    up = cracker._reward(np.zeros(cracker.action_dim))[1]["progress"]
    cracker._h_prev = cracker.contact_height() + 0.01
    down = cracker._reward(np.zeros(cracker.action_dim))[1]["progress"]
    assert up > 0 > down


def _walk(env, rounds=2, lift=0.15, curl=0.25):
    """Scripted finger walk, one finger at a time: lift (knuckle back), curl pip/dip, re-place (knuckle closes
    until the tip touches), a small press. Returns the summed reward terms."""
    tot = {}

    def go(delta):
        a = np.zeros(env.action_dim)
        a[7:] = np.clip(delta / HAND_DELTA, -1, 1)
        *_, info = env.step(a)
        for k, v in info["reward_terms"].items():
            tot[k] = tot.get(k, 0.0) + v

    for _ in range(rounds):
        for f in env.obj.fingers:
            b = 4 * f
            for _ in range(4):
                d = np.zeros(16)
                d[b] = -lift / 4
                go(d)
            for _ in range(4):
                d = np.zeros(16)
                d[b + 2] = d[b + 3] = curl / 4
                go(d)
            for _ in range(20):
                if env.on_object[f]:
                    break
                d = np.zeros(16)
                d[b] = 0.02
                go(d)
            d = np.zeros(16)
            d[b] = 0.01
            go(d)
    return tot


@pytest.mark.parametrize("name", ["cracker", "peg"])
def test_finger_walk_climbs(name, request):
    import dataclasses

    env = request.getfixturevalue(name)
    env.episode_steps = 400
    dr = env.dr
    # the scripted walk drives joints to their limits, where the (clipped, paper) servo noise is one-sided and
    # biases the targets: the mechanism is shown without it
    env.dr = dataclasses.replace(dr, servo_noise=0.0)
    try:
        env.reset(seed=0)
        h0 = env.contact_height()
        tot = _walk(env, lift=0.2, curl=0.35)
        assert tot["progress"] > 0.0 and tot["drop"] == 0.0
        assert env.contact_height() > h0 + 0.02
        assert env.tilt() < np.deg2rad(5.0)
    finally:
        env.episode_steps = 20
        env.dr = dr


@pytest.mark.parametrize("name", ["cracker", "peg"])
def test_random_policy_rarely_drops(name, request):
    env = request.getfixturevalue(name)
    env.episode_steps = 150
    try:
        env.reset(seed=1)
        rng = np.random.default_rng(1)
        drops = 0
        for _ in range(150):
            *_, info = env.step(rng.uniform(-1, 1, env.action_dim))
            drops += info["dropped"]
        assert drops == 0
    finally:
        env.episode_steps = 20


def test_success_reachable(cracker):
    cracker.reset(seed=0)
    assert not cracker._success()
    pose = cracker.object_pose()
    h = cracker.contact_height()
    pose[2] -= (climb.SUCCESS_HEIGHT + 0.02 - h) * cracker.height  # lower the box under the tips
    cracker.set_object_pose(cracker.obj.name, pose)
    import mujoco
    mujoco.mj_forward(cracker.model, cracker.data)
    cracker.on_object = np.array([True, True, True, False])
    cracker._start_xy = pose[:2].copy()
    assert cracker._success()
