"""The gymnasium base: tactile observation = vibeact.tactile on the same contacts, DR ranges, snapshots, seeds."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from vibeact import schema, tactile
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.envs.base import STREAM_FORM, TACTILE_VARIANTS, RigEnv
from vibeact.envs.camera import NO_NOISE
from vibeact.envs.touch import TableTouchEnv

CUBE_POSE = (0.62, 0.2, TABLE_TOP_Z + 0.025, 1.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def env():
    return TableTouchEnv(tactile="full", episode_steps=60)


def rollout(env: RigEnv, seed: int, steps: int):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, 0.0, info)]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        assert not term
        out.append((obs, r, info))
    return out


def test_check_env(env):
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("variant", TACTILE_VARIANTS)
def test_tactile_observation_is_the_shared_representation(variant):
    env = TableTouchEnv(tactile=variant, episode_steps=80)
    steps = rollout(env, seed=3, steps=80)
    contact = np.array([i["contact"] for _, _, i in steps[1:]])
    slip = np.array([i["slip_speed"] for _, _, i in steps[1:]])
    assert contact.any(axis=0).sum() >= 1, "the fixture should touch the table"
    assert slip.max() > tactile.DEFAULT_PARAMS.slip_threshold, "and rub it (the b and m paths are exercised)"
    z = np.array([i["tactile"] for _, _, i in steps[1:]])
    expected = tactile.tactile_vector(STREAM_FORM[variant], contact, slip, schema.CONTROL_HZ)
    np.testing.assert_allclose(z, expected, atol=1e-12)
    mask = tactile.observation_mask(variant)
    if variant == "none":
        assert "tactile" not in steps[1][0]
        return
    obs = np.array([o["tactile"] for o, _, _ in steps[1:]])
    assert obs.shape == (80, mask.sum())
    scale = np.ones(12)
    speed_slots = [1] if STREAM_FORM[variant] == "legacy" else [0, 1]
    for s in speed_slots:
        scale[s::3] = 1.0 / tactile.DEFAULT_PARAMS.m_max
    np.testing.assert_allclose(obs, np.clip(expected * scale, 0, 1)[:, mask].astype(np.float32), atol=1e-6)


def test_same_seed_same_rollout(env):
    a, b = rollout(env, 11, 25), rollout(env, 11, 25)
    for (oa, ra, _), (ob, rb, _) in zip(a, b, strict=True):
        assert ra == rb
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    c = rollout(env, 12, 5)
    assert not np.array_equal(a[1][0]["point_cloud"], c[1][0]["point_cloud"])


def test_snapshot_restores_exactly(env):
    env.reset(seed=0)
    snap = env.snapshot()
    for _ in range(10):
        env.step(env.action_space.sample())
    env.restore(snap)
    np.testing.assert_array_equal(env.snapshot().state, snap.state)
    np.testing.assert_array_equal(env.targets, snap.targets)


def test_domain_randomisation_stays_in_the_papers_ranges():
    env = TableTouchEnv(episode_steps=5)  # defaults: Table S.3
    masses, frictions, cams, rots, noise = [], [], [], [], []
    for seed in range(12):
        env.reset(seed=seed)
        h = env.scene.objects["cube"]
        masses.append(env.model.body_mass[h.body_id] / 0.1)  # cube.xml: 0.1 kg, μ0 0.6
        frictions.append(env.model.geom_friction[h.geom_ids[0], 0] / 0.6)
        cams.append(env.cam.pos - np.asarray(env.camera.pos))
        nominal = np.asarray(env.camera.lookat) - np.asarray(env.camera.pos)
        axis = -env.cam.rot[:, 2]
        rots.append(np.arccos(np.clip(axis @ nominal / np.linalg.norm(nominal), -1, 1)))
        noise.append((env.cam.depth_sigma, env.cam.dropout, env.cam.lateral_sigma))
    masses, frictions, cams, rots, noise = map(np.array, (masses, frictions, cams, rots, noise))
    assert ((masses >= 0.7 - 1e-9) & (masses <= 1.3 + 1e-9)).all() and np.ptp(masses) > 0.2
    assert ((frictions >= 0.5 - 1e-9) & (frictions <= 1.5 + 1e-9)).all() and np.ptp(frictions) > 0.4
    assert (np.abs(cams) <= 0.05 + 1e-12).all() and np.abs(cams).max() > 0.03
    # ±10° about each axis: the optical axis turns by at most √2·10° (the roll does not move it)
    assert rots.max() <= np.deg2rad(10.0) * np.sqrt(2) + 1e-9 and rots.max() > np.deg2rad(4.0)
    for k, (lo, hi) in enumerate(((0.002, 0.012), (0.05, 0.30), (0.001, 0.005))):
        assert ((noise[:, k] >= lo) & (noise[:, k] <= hi)).all() and np.ptp(noise[:, k]) > 0.3 * (hi - lo)


def test_servo_noise_is_gaussian_and_clipped():
    env = TableTouchEnv(episode_steps=200)
    env.reset(seed=0)
    hand = slice(schema.NUM_ARM_JOINTS, schema.NUM_JOINTS)
    diffs = []
    for _ in range(60):
        env.step(np.zeros(env.action_dim))
        ctrl = env.data.ctrl[env._act]
        assert (ctrl >= env.q_lo - 1e-12).all() and (ctrl <= env.q_hi + 1e-12).all()
        inside = (env.targets[hand] > env.q_lo[hand] + 0.05) & (env.targets[hand] < env.q_hi[hand] - 0.05)
        diffs.append((ctrl[hand] - env.targets[hand])[inside])
        np.testing.assert_array_equal(ctrl[: schema.NUM_ARM_JOINTS], env.targets[: schema.NUM_ARM_JOINTS])
    d = np.concatenate(diffs)
    assert abs(d.std() - 0.01) < 0.001 and abs(d.mean()) < 0.001


def test_no_randomisation_is_deterministic_across_seeds():
    env = TableTouchEnv(randomize=False, episode_steps=5)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    # the subsample of the hits may differ, the points themselves do not
    np.testing.assert_array_equal(np.unique(o1["point_cloud"], axis=0), np.unique(o2["point_cloud"], axis=0))
    assert env.dr.camera == NO_NOISE and env.dr.servo_noise == 0.0


def test_point_cloud_is_inside_the_crop_and_sees_the_hand():
    env = TableTouchEnv(randomize=False, episode_steps=5)  # the nominal camera (DR may turn it 10° away)
    obs, _ = env.reset(seed=0)
    pc = obs["point_cloud"]
    lo, hi = np.asarray(env.camera.crop_min), np.asarray(env.camera.crop_max)
    assert ((pc >= lo - 1e-5) & (pc <= hi + 1e-5)).all()
    assert np.unique(pc, axis=0).shape[0] > 50


def test_bad_variant_is_refused():
    with pytest.raises(ValueError, match="tactile variant"):
        TableTouchEnv(tactile="audio")


def test_authored_grasp_loader_names_the_file_and_field(tmp_path):
    from vibeact.envs.base import load_grasp

    path = tmp_path / "task.json"
    path.write_text('{"arm_q": [0, 1, 2], "hand_q": [0.0, 0.0]}')
    assert load_grasp(path, {"arm_q": (3,)}, "touch")["hand_q"] == [0.0, 0.0]
    with pytest.raises(ValueError, match=r"task\.json: field 'hand_q' has shape \(2,\): expected \(16,\)"):
        load_grasp(path, {"arm_q": (3,), "hand_q": (16,)}, "touch")
    with pytest.raises(FileNotFoundError, match="python -m vibeact.envs.authoring touch"):
        load_grasp(tmp_path / "missing.json", {}, "touch")


def test_shared_action_penalties_every_step():
    # the paper's shared terms: -5e-4·‖a_t‖² and -5e-3·‖a_t − a_{t−1}‖², a_{−1} = 0 at the episode start
    env = TableTouchEnv(randomize=False, episode_steps=5)
    env.reset(seed=0)
    a = np.full(env.action_dim, 0.5)
    terms = env.step(a)[4]["reward_terms"]
    assert terms["action_magnitude"] == pytest.approx(-5e-4 * 16 * 0.25)
    assert terms["action_smoothness"] == pytest.approx(-5e-3 * 16 * 0.25)
    terms = env.step(a)[4]["reward_terms"]
    assert terms["action_smoothness"] == 0.0 and terms["action_magnitude"] == pytest.approx(-2e-3)
    b = -a
    _, r, _, _, info = env.step(b)
    assert info["reward_terms"]["action_smoothness"] == pytest.approx(-5e-3 * 16 * 1.0)
    assert r == pytest.approx(sum(info["reward_terms"].values()))
    env.reset(seed=1)  # the previous action starts at zero again
    assert env.step(a)[4]["reward_terms"]["action_smoothness"] == pytest.approx(-0.02)


#: Task → the nominal friction μ0 of its object (docs/tasks.md: the fingertips' 1.0 for the cube, the box, the
#: can and the nut; the peg's inflated 1.3 from its asset).
NOMINAL_FRICTION = {"cube_rotation": 1.0, "peg_in_hole": 1.3, "hex_nut_fingers": 1.0, "cracker_climb": 1.0,
                    "peg_climb": 1.0}


@pytest.mark.parametrize("task", list(NOMINAL_FRICTION))
def test_the_friction_draw_is_the_friction_of_the_finger_contacts(task):
    """Table S.3's object friction reaches the grip: after a reset with the band pinned to one scale s, every
    fingertip–object contact has sliding friction s·μ0 (MuJoCo would otherwise take the pair's larger friction,
    the fingertips' 1.0) and keeps the fingertips' torsional friction (condim 4)."""
    import dataclasses
    import importlib

    from vibeact.envs import TASKS

    module, cls = TASKS[task][1].split(":")
    env = getattr(importlib.import_module(module), cls)(tactile="none")
    name = env.objects[0].name
    geoms = set(env.scene.objects[name].geom_ids.tolist())
    tips = {int(g) for ids in env.scene.fingertip_geoms.values() for g in ids}
    lo, hi = env.dr.friction_scale  # two scales inside the task's band (peg-in-hole's is narrower)
    for seed, s in [(0, lo + 0.1 * (hi - lo)), (1, hi - 0.1 * (hi - lo))]:
        env.dr = dataclasses.replace(env.dr, friction_scale=(s, s))
        env.reset(seed=seed)
        rows = []
        for i in range(env.data.ncon):
            c = env.data.contact[i]
            g = {int(c.geom1), int(c.geom2)}
            tip = g & tips
            if tip and g & geoms:
                rows.append((float(c.friction[0]), float(c.friction[1]), int(c.dim)))
        assert len(rows) >= 2, f"{task}: the pre-grasp should leave fingertips on the {name}"
        for slide1, slide2, dim in rows:
            assert slide1 == pytest.approx(s * NOMINAL_FRICTION[task], rel=1e-9)
            assert slide2 == pytest.approx(s * NOMINAL_FRICTION[task], rel=1e-9)
            assert dim == 4
