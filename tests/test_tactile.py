import numpy as np
import pytest

from vibeact import schema, tactile


def _random_episode(rng, steps=300):
    contact = np.zeros((steps, 4), dtype=bool)
    for f in range(4):  # contact runs with gaps of 1..6 steps so the refractory matters
        t = int(rng.integers(0, 10))
        while t < steps:
            on = int(rng.integers(1, 25))
            contact[t:t + on, f] = True
            t += on + int(rng.integers(1, 7))
    speed = np.where(contact, rng.exponential(0.01, (steps, 4)), 0.0)
    speed[rng.random((steps, 4)) < 0.03] = 0.3  # outliers beyond the smoother's cap
    return contact, speed


@pytest.mark.parametrize("rate", [schema.CONTROL_HZ, 100.0])
@pytest.mark.parametrize("variant", tactile.VARIANTS)
def test_batch_equals_streaming(variant, rate):
    contact, speed = _random_episode(np.random.default_rng(7))
    batch = tactile.tactile_vector(variant, contact, speed, rate)
    stream = tactile.TactileStream(variant, rate)
    stepped = np.stack([stream.step(c, v) for c, v in zip(contact, speed, strict=True)])
    assert batch.shape == (len(speed), 12)
    np.testing.assert_array_equal(batch, stepped)
    stream.reset()
    np.testing.assert_array_equal(stream.step(contact[0], speed[0]), batch[0])


def _pulses(e):
    """(start, length) of each run of ones."""
    runs, t = [], 0
    while t < len(e):
        if e[t]:
            s = t
            while t < len(e) and e[t]:
                t += 1
            runs.append((s, t - s))
        else:
            t += 1
    return runs


def test_touch_lift_touch_gives_two_three_step_pulses():
    c = np.zeros((40, 4), dtype=bool)
    c[5:15, 0] = True
    c[20:30, 0] = True
    e = tactile.onset_pulses(c, schema.CONTROL_HZ)
    assert _pulses(e[:, 0]) == [(5, 3), (20, 3)]
    assert not e[:, 1:].any()
    # the same durations at 100 Hz: 45 ms → 5 steps
    assert [n for _, n in _pulses(tactile.onset_pulses(c, 100.0)[:, 0])] == [5, 5]


def test_refractory_needs_two_off_steps():
    c = np.zeros((30, 4), dtype=bool)
    c[2:8, 0] = True
    c[9:15, 0] = True  # one off step: no new pulse
    c[17:20, 0] = True  # two off steps: fires again
    assert [s for s, _ in _pulses(tactile.onset_pulses(c, schema.CONTROL_HZ)[:, 0])] == [2, 17]


def test_legacy_threshold_and_clip():
    speed = np.array([[0.004, 0.006, 0.2, 0.0]])
    z = tactile.legacy_vector(speed > 0, speed, schema.CONTROL_HZ)[0]
    assert z[0::3].tolist() == [0.0, 1.0, 1.0, 0.0]
    assert z[1::3].tolist() == [0.004, 0.006, tactile.DEFAULT_PARAMS.m_max, 0.0]
    assert z[2::3].tolist() == [1.0, 1.0, 1.0, 0.0]
    assert schema.TACTILE_NAMES[1] == "index.slip_magnitude"


def test_legacy_slip_presence_needs_contact():
    """b = 1[c and v > v_slip] (the paper's formula); m = clip(v, 0, m_max) has no contact factor."""
    speed = np.array([[0.01, 0.01, 0.004, 0.06]])
    contact = np.array([[False, True, True, False]])
    for z in (tactile.legacy_vector(contact, speed, schema.CONTROL_HZ)[0],
              tactile.TactileStream("legacy").step(contact[0], speed[0])):
        assert z[0::3].tolist() == [0.0, 1.0, 0.0, 0.0]
        assert z[1::3].tolist() == [0.01, 0.01, 0.004, 0.05]


def test_aggregation_takes_max_speed_and_sums_force():
    contact, force, speed = tactile.aggregate_contacts(
        np.array([0, 0, 3]), np.array([1.0, 2.5, 0.5]), np.array([0.002, 0.03, 0.01]))
    assert contact.tolist() == [True, False, False, True]
    assert force.tolist() == [3.5, 0.0, 0.0, 0.5]
    assert speed.tolist() == [0.03, 0.0, 0.0, 0.01]
    empty = tactile.aggregate_contacts(np.array([], dtype=int), np.array([]), np.array([]))
    assert not empty[0].any()


def test_ema_decay_is_the_same_per_second_at_both_rates():
    def contact_ema_after(rate, seconds):
        n = round(seconds * rate)
        c = np.zeros((n, 4), dtype=bool)
        c[1:] = True  # step input after the first step
        return tactile.tactile_vector("dense", c, np.zeros((n, 4)), rate)[-1, 2]

    a, b = contact_ema_after(schema.CONTROL_HZ, 0.3), contact_ema_after(100.0, 0.3)
    assert 0.5 < a < 1.0
    assert a == pytest.approx(b, abs=0.02)  # differ only by the first step's length
    assert tactile.alpha_at(0.2, schema.CONTROL_HZ) == pytest.approx(0.2)
    assert tactile.alpha_at(0.2, 100.0) < 0.2


def test_smoother_rejects_outliers_and_spikes():
    """Qualitative: each stage on a constant background (the exact values: test_tactile_reference.py)."""
    v = np.full((90, 4), 0.01)
    v[20, 0] = 0.5  # beyond the cap: invalid, filled with the recent median
    v[30, 1] = 0.04  # a valid single-step spike: the 5-step median removes it
    v[40:, 2] = 0.03  # a step: the IIR follows it
    out = tactile.smooth_slip(v, schema.CONTROL_HZ)
    assert np.allclose(out[15:, 0], 0.01)
    assert np.allclose(out[25:, 1], 0.01)
    assert out[41, 2] == pytest.approx(0.01) and out[42, 2] > 0.01  # the median delays the step by 2 steps
    assert 0.01 < out[45, 2] < 0.03 and out[-1, 2] == pytest.approx(0.03, abs=1e-3)


def test_observation_masks():
    assert not tactile.observation_mask("none").any()
    assert tactile.observation_mask("onset").tolist()[:3] == [False, False, True]
    assert tactile.observation_mask("onset+slip").sum() == 8
    assert tactile.observation_mask("full").all()
    with pytest.raises(ValueError):
        tactile.observation_mask("everything")
    with pytest.raises(ValueError):
        tactile.TactileStream("fancy")


def test_public_slip_smoother_equals_batch():
    v = np.abs(np.random.default_rng(3).normal(0.01, 0.02, (120, 4)))
    sm = tactile.SlipSmoother(schema.CONTROL_HZ)
    np.testing.assert_array_equal(np.stack([sm.step(x) for x in v]), tactile.smooth_slip(v, schema.CONTROL_HZ))
