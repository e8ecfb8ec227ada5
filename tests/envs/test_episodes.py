"""Episode bookkeeping of the gymnasium base (through TableTouchEnv, the smallest task, and its public API):
exact episode length, tactile history reset at every episode, first step of an episode that starts in contact,
no state carried from one episode to the next. Reward values are the tasks' business and not looked at."""

from __future__ import annotations

import numpy as np
import pytest

from vibeact import schema, tactile
from vibeact.envs.base import HAND_DELTA, STREAM_FORM
from vibeact.envs.touch import TableTouchEnv

HZ = schema.CONTROL_HZ


class StartsInContact(TableTouchEnv):
    """TableTouchEnv whose pre-grasp ends with the index, middle and ring tips pressed on the table."""

    def _pregrasp(self) -> None:
        super()._pregrasp()
        targets = self.targets.copy()
        targets[schema.NUM_ARM_JOINTS:] += 4 * HAND_DELTA  # measured: + flexes the three fingers onto the table
        self.hold(targets, 20)


def run(env, seed: int, steps: int | None = None):
    """Reset with ``seed`` and step random actions (drawn from ``seed``) until truncation or ``steps``."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [(obs, None, False, False, info)]
    while steps is None or len(out) <= steps:
        obs, r, term, trunc, info = env.step(rng.uniform(-0.5, 0.5, env.action_space.shape).astype(np.float32))
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            break
    return out


def test_episodes_are_exactly_episode_steps_long_every_time():
    env = TableTouchEnv(tactile="full", episode_steps=7)
    for seed, interrupt in [(0, None), (1, 3), (2, None), (3, None)]:
        ep = run(env, seed, interrupt)
        if interrupt is not None:  # reset in the middle of an episode: the next one is full length again
            assert len(ep) == interrupt + 1 and not ep[-1][3]
            continue
        assert len(ep) == 7 + 1
        assert [t for *_, t, _ in ep[1:]] == [False] * 6 + [True]
        assert not any(term for _, _, term, _, _ in ep)
        assert [info["step"] for *_, info in ep] == list(range(8))


@pytest.mark.parametrize("variant", ["full", "dense", "dense+smoother"])
def test_tactile_history_restarts_with_every_episode(variant):
    """Each episode's tactile vectors are those of a fresh TactileStream over that episode's own contacts,
    whatever the episode before it ended in (contact, slipping, interrupted)."""
    env = StartsInContact(tactile=variant, episode_steps=25)
    form = STREAM_FORM[variant]
    for seed, steps in [(0, None), (1, 10), (2, None)]:
        ep = run(env, seed, steps)
        reset_info = ep[0][4]
        assert reset_info["contact"][:3].all() and not reset_info["contact"][3]  # starts in contact
        assert not reset_info["tactile"].any()  # the reset frame is no tactile step
        contact = np.array([i["contact"] for *_, i in ep[1:]])
        slip = np.array([i["slip_speed"] for *_, i in ep[1:]])
        z = np.array([i["tactile"] for *_, i in ep[1:]])
        assert contact[:, :3].any(axis=0).all()
        np.testing.assert_allclose(z, tactile.tactile_vector(form, contact, slip, HZ), atol=1e-12)
        if form == "legacy":
            # in contact at its first step (and before the episode nothing): the onset pulse of every touching
            # finger is on for the episode's first 3 steps
            e = z[:, 2::3]
            for f in range(3):
                if contact[:3, f].all():
                    assert e[:3, f].tolist() == [1.0, 1.0, 1.0]
            assert not e[:, 3].any() or contact[:, 3].any()


def test_nothing_carries_over_from_earlier_episodes():
    """The episode of seed 5 is the same on a fresh env and on one that ran (and cut short) other episodes."""
    used = StartsInContact(tactile="dense+smoother", episode_steps=20)
    run(used, 3)
    run(used, 4, steps=6)
    a = run(used, 5)
    b = run(StartsInContact(tactile="dense+smoother", episode_steps=20), 5)
    assert len(a) == len(b) == 21
    for (oa, ra, *_, ia), (ob, rb, *_, ib) in zip(a, b, strict=True):
        assert ra == rb
        assert oa.keys() == ob.keys()
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
        for k in ("contact", "slip_speed", "tactile", "step", "success"):
            np.testing.assert_array_equal(ia[k], ib[k], err_msg=k)
