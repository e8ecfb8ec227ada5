"""peg_in_hole (sideways insertion of a held cylinder): pre-grasp, ramp, reward terms, drop, return ordering."""

from __future__ import annotations

import numpy as np
import pytest

from vibeact import schema
from vibeact.envs import peg_in_hole as pih
from vibeact.envs.peg_in_hole import PegInHoleEnv


@pytest.fixture(scope="module")
def env():
    e = PegInHoleEnv(tactile="none", episode_steps=400)
    e.reset(seed=0)
    return e


def _place_hole_at_depth(e: PegInHoleEnv, depth: float) -> None:
    """Move the fixture along the held peg's axis so that its tip is ``depth`` past the mouth, centred."""
    axis = e.peg_axis()
    e.set_hole(e.peg_tip() - depth * axis, axis)


def test_pregrasp_holds_the_peg_on_ten_seeds(env):
    held = 0
    for seed in range(10):
        env.reset(seed=seed)
        dist, angle = env.peg_in_palm()
        tips = env.peg_touches()
        held += bool(tips.sum() >= 2 and tips[schema.FINGERS.index("thumb")] and dist < 0.01 and not env._dropped())
        # the bore faces the tip, MOUTH_GAP ahead on its axis
        mouth, r = env.hole_frame()
        np.testing.assert_allclose(mouth - env.peg_tip(), pih.MOUTH_GAP * env.peg_axis(), atol=1e-9)
        # sideways: the axis within 25° of horizontal (the grasp settles tilted ~17°, as the paper's "lift+tilt")
        assert abs(env.peg_axis()[2]) < np.sin(np.deg2rad(25.0))
    assert held >= 9


def test_friction_band_is_narrowed():
    e = PegInHoleEnv(tactile="none", episode_steps=5)
    h = e.scene.objects[pih.PEG]
    ratios = []
    for seed in range(8):
        e.reset(seed=seed)
        ratios.append(e.model.geom_friction[h.geom_ids[0], 0] / 1.3)  # cylinder_peg.xml: μ0 = 1.3
    ratios = np.array(ratios)
    assert ((ratios >= 0.8 - 1e-9) & (ratios <= 1.2 + 1e-9)).all() and np.ptp(ratios) > 0.1


def test_slow_start_ramp(env):
    # 3 mm per action ramping linearly to 5 mm over 1.2 s = 80 actions, then 5 mm
    for t, cap in ((0, 0.003), (40, 0.004), (80, 0.005), (300, 0.005)):
        env.t = t
        assert env.ramp() == pytest.approx(cap)
    env.reset(seed=0)
    start = env.palm_command
    a = np.zeros(env.action_dim)
    a[0] = 1.0
    env.step(a)
    np.testing.assert_allclose(env.palm_command - start, [0.003, 0.0, 0.0], atol=1e-12)
    a[0] = 0.5
    env.step(a)  # t = 1: cap 3.025 mm, half of it
    np.testing.assert_allclose(env.palm_command - start, [0.003 + 0.5 * (0.003 + 0.002 / 80), 0, 0], atol=1e-12)


def test_reward_terms_on_constructed_states(env):
    env.reset(seed=0)
    cfg = env.config
    # tip 12 mm in (bore 25 mm deep): depth 2 · 12/25 = 0.96; distance to the goal at 20 mm: −10 · 0.008 = −0.08
    _place_hole_at_depth(env, 0.012)
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["depth"] == pytest.approx(0.96, abs=1e-9)
    assert terms["distance"] == pytest.approx(-0.08, abs=1e-9)
    assert terms["success"] == 0.0 and not env._success()
    # past 80 % of the depth: +500 once
    _place_hole_at_depth(env, 0.021)
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["success"] == cfg.success == 500.0 and env._success()
    assert terms["depth"] == pytest.approx(2 * 0.021 / 0.025) and terms["distance"] == pytest.approx(-0.01)
    assert env._reward(np.zeros(env.action_dim))[1]["success"] == 0.0  # one-shot
    # outside the bore's cross-section the depth is zero
    axis = env.peg_axis()
    env.set_hole(env.peg_tip() - 0.01 * axis + [0.0, 0.0, 0.02], axis)
    assert env.insertion_depth() == 0.0


def test_drop_penalty_once(env):
    env.reset(seed=0)
    env.set_object_pose(pih.PEG, (0.3, 0.3, 0.80, 1, 0, 0, 0))
    _, r, terminated, _, info = env.step(np.zeros(env.action_dim))
    assert info["dropped"] and not info["success"] and not terminated
    assert info["reward_terms"]["drop"] == -200.0 and r == pytest.approx(-200.0)
    _, r, _, _, info = env.step(np.zeros(env.action_dim))
    assert info["dropped"] and info["reward_terms"]["drop"] == 0.0 and r == 0.0


def test_scripted_insertion_succeeds_and_beats_random(env):
    def run(policy) -> tuple[float, bool]:
        env.reset(seed=3)
        total = 0.0
        for _ in range(100):
            total += env.step(policy())[1]
        return total, env._success()

    def scripted() -> np.ndarray:
        a = np.zeros(env.action_dim)
        a[:3] = 0.3 * env.hole_frame()[1][:, 1]  # slowly along the bore's axis
        return a

    rng = np.random.default_rng(0)
    inserted, ok = run(scripted)
    flailing, _ = run(lambda: rng.uniform(-1, 1, env.action_dim))
    assert ok and inserted > 500.0 > flailing
