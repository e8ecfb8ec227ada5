"""The climbs (a held object climbs through the frozen hand): pre-grasp held on 10 seeds, DR ranges, every reward
term's sign and size on constructed states, one-shot terms, the frozen arm, return ordering."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.envs import climb
from vibeact.envs.authoring import climb_gait


@pytest.fixture(scope="module", params=["cracker_climb", "peg_climb"])
def env(request):
    e = climb.ENVS[request.param](tactile="none", episode_steps=400)
    e.reset(seed=0)
    return e


def _lift_object(e: climb.ClimbEnv, dz: float) -> None:
    pose = e.object_pose()
    pose[2] += dz
    e.set_object_pose(e.obj.name, pose)
    mujoco.mj_forward(e.model, e.data)


def test_pregrasp_holds_the_object_off_the_table_on_ten_seeds(env):
    held, wrist = 0, []
    for seed in range(10):
        env.reset(seed=seed)
        off_table = env.object_z() - env.obj.half[2] - TABLE_TOP_Z > 0.05
        held += bool(env.object_contacts().sum() >= 2 and off_table)
        wrist.append(env.wrist)
    assert held >= 9
    # Table S.3: wrist ±90° about its local z, ±4 cm xy, U(−1, 6) cm z; drawn per episode
    w = np.array(wrist)
    assert np.abs(w[:, 0]).max() <= np.pi / 2 + 1e-12 and np.ptp(w[:, 0]) > 1.0
    assert np.abs(w[:, 1:3]).max() <= 0.04 + 1e-12 and np.ptp(w[:, 1:3]) > 0.02
    assert (w[:, 3] >= -0.01 - 1e-12).all() and (w[:, 3] <= 0.06 + 1e-12).all() and np.ptp(w[:, 3]) > 0.02
    # the object's pose is drawn once, before the one pre-grasp: ±1.5 cm, ±10°
    dx, dy, yaw = env.object_offset
    assert max(abs(dx), abs(dy)) <= 0.015 and abs(yaw) <= np.deg2rad(10.0)


def _held_after_pregrasp(e: climb.ClimbEnv) -> bool:
    """The pre-grasp's held state: ≥ 2 fingertips on the object, its bottom ≥ 10 cm above the table (the lift is
    20 cm: a dragged or fallen object is below that)."""
    return bool(e.object_contacts().sum() >= 2 and e.object_z() - e.obj.half[2] - TABLE_TOP_Z >= 0.10)


@pytest.mark.slow
@pytest.mark.parametrize("mass_scale", [0.7, 1.0, 1.3])
@pytest.mark.parametrize("task", ["cracker_climb", "peg_climb"])
def test_pregrasp_holds_on_nine_of_ten_seeds_at_every_mass(task, mass_scale):
    """The scripted side grasp and lift, run afresh for each seed (its own object xy/yaw draw), holds the object
    at the nominal mass (what every env's first reset runs) and at the ends of Table S.3's mass band."""
    e = climb.ENVS[task](tactile="none")
    held = 0
    for seed in range(10):
        e.pregrasp_rng = np.random.default_rng(seed)
        e.pregrasp(mass_scale)
        held += _held_after_pregrasp(e)
    assert held >= 9


def test_climb_progress_of_one_centimetre_pays_five(env):
    env.reset(seed=1)
    env._reward(np.zeros(env.action_dim))  # settle the bookkeeping on the start state
    _lift_object(env, 0.01)
    on = env.object_contacts()
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["progress"] == pytest.approx(500.0 * 0.01, rel=1e-6)  # +5
    # the tips stayed: each touching tip descended 1 cm along the object's axis (upright at this seed? project)
    axis = climb._mat(env.object_pose()[3:])[:, 2]
    assert terms["advance"] == pytest.approx(1000.0 * 0.01 * axis[2] * on.sum(), rel=1e-3)
    assert terms["hold"] == pytest.approx(0.02 * min(int(on.sum()), 5))
    # ratchet: the same height again, or back down and up to it, pays nothing; higher pays the new part only
    assert env._reward(np.zeros(env.action_dim))[1]["progress"] == 0.0
    _lift_object(env, -0.005)
    assert env._reward(np.zeros(env.action_dim))[1]["progress"] == 0.0
    _lift_object(env, 0.007)
    assert env._reward(np.zeros(env.action_dim))[1]["progress"] == pytest.approx(500.0 * 0.002, rel=1e-4)


def test_success_and_drop_fire_once(env):
    env.reset(seed=2)
    cfg = env.config
    assert cfg.success_dz == {"cracker_climb": 0.12, "peg_climb": 0.10}[env.task]
    assert env.object_contacts().sum() >= 2
    env.z0 = env.object_z() - cfg.success_dz - 1e-9  # constructed: the object has climbed the success height
    terms = env._reward(np.zeros(env.action_dim))[1]
    assert terms["success"] == 100.0 and env._success()
    assert env._reward(np.zeros(env.action_dim))[1]["success"] == 0.0
    env.reset(seed=2)
    _lift_object(env, -0.16)  # more than 15 cm below its start
    _, r, terminated, _, info = env.step(np.zeros(env.action_dim))
    assert info["dropped"] and info["reward_terms"]["drop"] == -50.0 and not terminated
    _, r, _, _, info = env.step(np.zeros(env.action_dim))
    assert info["reward_terms"]["drop"] == 0.0 and r == 0.0


def test_arm_is_frozen(env):
    env.reset(seed=3)
    before = env.targets[: schema.NUM_ARM_JOINTS].copy()
    a = np.zeros(env.action_dim)
    a[: schema.NUM_ARM_JOINTS] = 1.0
    env.step(a)
    np.testing.assert_array_equal(env.targets[: schema.NUM_ARM_JOINTS], before)


def test_holding_beats_letting_go(env):
    def run(action: np.ndarray) -> tuple[float, bool]:
        env.reset(seed=4)
        total = sum(env.step(action)[1] for _ in range(80))
        return total, env._dropped()

    hold, hold_dropped = run(np.zeros(env.action_dim))
    release = np.zeros(env.action_dim)
    release[schema.NUM_ARM_JOINTS:] = -1.0  # open every finger
    let_go, let_go_dropped = run(release)
    assert not hold_dropped and let_go_dropped and hold > let_go


def test_scripted_finger_gait_out_earns_random_and_holding(env):
    """The closed-loop carry/return gait of ``authoring/climb_gait.py`` climbs the object on every seed and, over
    seeds 0-2 with all of Table S.3 and the paper's 400-action episode, out-earns a uniform random policy and
    holding still (docs/tasks.md: on seeds 0-9 it out-earned both on every seed on both climbs; the can falls out
    of a still hand within 400 actions on 9 of 10 seeds, so holding pays the drop there)."""
    def run(seed: int, next_action) -> tuple[float, float]:
        env.reset(seed=seed)
        z0, total, best = env.object_z(), 0.0, 0.0
        for _ in range(env.episode_steps):
            total += env.step(next_action())[1]
            best = max(best, env.object_z() - z0)
        return total, best

    returns = {"gait": 0.0, "hold": 0.0, "random": 0.0}
    for seed in range(3):
        gait = climb_gait.FingerGait(env)
        rng = np.random.default_rng(seed)
        r, climbed = run(seed, gait.act)
        returns["gait"] += r
        assert climbed > 0.01  # every episode lifts the object by more than a centimetre through the hand
        returns["hold"] += run(seed, lambda: np.zeros(env.action_dim))[0]
        returns["random"] += run(seed, lambda rng=rng: rng.uniform(-1, 1, env.action_dim))[0]
    assert returns["gait"] > returns["hold"] and returns["gait"] > returns["random"]


def test_climb_gait_command_prints_the_table_and_refuses_zero_seeds(capsys):
    assert climb_gait.main(["peg_climb", "--seeds", "1", "--steps", "5", "--baselines"]) == 0
    out = capsys.readouterr().out
    assert "success needs Δz >= 0.10 m" in out and "out-earns both on" in out
    with pytest.raises(SystemExit) as e:
        climb_gait.main(["peg_climb", "--seeds", "0"])
    assert e.value.code == 2
